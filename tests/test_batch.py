"""Several models' runs as one batch of the sweep engine (riceomm.compare.batch)."""

import json

import numpy as np
import pandas as pd

from riceomm.compare.batch import ModelBatches, PlanningRunner, planned_tasks, prefetch
from riceomm.compare.evaluate import evaluate
from riceomm.effects import Model
from riceomm.engine import EngineSettings
from riceomm.measurements import load_paper_measurements
from riceomm.sweeps.runner import TaskRunner


def _fast_runs(monkeypatch, calls):
    """Stand-ins for the ball compression and the pull-off test that record each execution."""
    import riceomm.sweeps.tasks as T
    from riceomm.virtual import registry

    def ball(cfg, run_dir, **kw):
        calls.append(("ball", cfg.model.key(), cfg.seed))
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "run.json").write_text(json.dumps({"config": cfg.to_dict()}))
        x = np.linspace(0, 0.5, 21)
        df = pd.DataFrame({"run": cfg.name, "strain": x, "stress_zz [epsilon/sigma^3]": cfg.model.K * x ** 3,
                           "kinetic_temperature [epsilon/k_B]": 0.0257, "coordination_number": 6.0})
        df.to_csv(run_dir / "frames.csv", index=False)
        return df

    def pull_off(params, out, engine, log, model=None, **kw):
        calls.append(("adhesion", model.key(), params["seed"]))
        f = 0.02 * params["preload"] * (1 + model.K / 100) * (1 + 0.01 * (params["seed"] % 7))
        return [{"observable": "pull_off_force", "value": f, "unit": "epsilon/sigma"}]

    monkeypatch.setattr(T, "run_compression", ball)
    monkeypatch.setitem(registry.VIRTUAL_TESTS, "adhesion", pull_off)


class BatchCounter(TaskRunner):
    """A TaskRunner (in this process) that records the size of every batch it is given."""

    def __init__(self, folder):
        super().__init__(folder, workers=0, log=lambda *a: None)
        self.batches = []

    def run(self, tasks, name="tasks"):
        self.batches.append(len(tasks))
        return super().run(tasks, name)


def test_prefetch_runs_several_models_in_one_batch_and_their_evaluations_only_score(tmp_path, monkeypatch):
    calls = []
    _fast_runs(monkeypatch, calls)
    meas = load_paper_measurements()
    targets, seeds, eng = ["modulus", "ball", "adhesion"], [1, 2], EngineSettings()
    models = [Model(), Model(K=110.0), Model()]  # the repeated model is planned once
    runner = BatchCounter(tmp_path / "batched")
    n = prefetch(models, meas, targets, seeds, tmp_path / "batched", eng, runner, log=lambda *a: None)
    per_model = len(seeds) * (1 + 3)  # the quick scale: one ball run and pull-offs after 40, 80, 120 mN per seed
    assert n == 2 * per_model and runner.batches == [2 * per_model] and len(calls) == 2 * per_model
    assert [c[0] for c in calls] == ["ball"] * 4 + ["adhesion"] * 12  # the long runs first
    batched = [evaluate(m, meas, targets, seeds, tmp_path / "batched", eng, log=lambda *a: None, runner=runner)
               for m in models[:2]]
    assert len(calls) == 2 * per_model  # the evaluations ran nothing more
    # and score what evaluations without the prefetch score
    alone = [evaluate(m, meas, targets, seeds, tmp_path / "alone", eng, log=lambda *a: None,
                      runner=TaskRunner(tmp_path / "alone", workers=0, log=lambda *a: None)) for m in models[:2]]
    assert len(calls) == 4 * per_model
    for a, b in zip(batched, alone):
        pd.testing.assert_frame_equal(a.residuals, b.residuals)
    assert batched[0].residuals["simulated"].ne(batched[1].residuals["simulated"]).any()  # two models, two results


def test_a_model_is_batched_once(tmp_path, monkeypatch):
    """ModelBatches: a model whose runs went in a batch is not planned or checked again; a new one is."""
    calls = []
    _fast_runs(monkeypatch, calls)
    runner = BatchCounter(tmp_path)
    b = ModelBatches(load_paper_measurements(), ["ball", "adhesion"], [1], tmp_path, EngineSettings(), runner,
                     log=lambda *a: None)
    assert b.run([Model(), Model(K=110.0), Model()]) == 2 * 4 and runner.batches == [8]
    assert b.run([Model()]) == 0 and runner.batches == [8]  # nothing planned, nothing submitted
    assert b.run([Model(), Model(K=120.0)]) == 4 and runner.batches == [8, 4] and len(calls) == 12


def test_planning_records_the_runs_without_running_them(tmp_path, monkeypatch):
    calls = []
    _fast_runs(monkeypatch, calls)
    tasks, notes = planned_tasks(Model(), load_paper_measurements(), ["modulus", "ball", "adhesion", "ball_curve"], [1],
                                 tmp_path, EngineSettings())
    assert calls == [] and [t["kind"] for t in tasks] == ["compression", "adhesion", "adhesion", "adhesion"]
    # a target its evaluation will refuse is named, not dropped (the paper has no ball curve to score)
    assert len(notes) == 1 and "ball_curve" in notes[0] and "rice_ball_stress" in notes[0]
    runner = PlanningRunner()
    try:
        runner.run(tasks[:1])
    except Exception as exc:  # noqa: BLE001
        assert type(exc).__name__ == "Planned"
    assert runner.tasks == tasks[:1]


def test_calibrate_runs_each_design_round_as_one_batch(tmp_path, monkeypatch):
    """A calibration of one strength on the pull-off targets: the 4d+2 design points and the start
    are simulated as one batch (not one model after another), each model's runs once."""
    from riceomm.diagnose.calibrate import calibrate_effects
    from riceomm.sweeps import runner as R
    calls, batches = [], []
    _fast_runs(monkeypatch, calls)
    real = R.TaskRunner.run

    def counting(self, tasks, name="tasks"):
        batches.append(len(tasks))
        return real(self, tasks, name)

    monkeypatch.setattr(R.TaskRunner, "run", counting)
    meas = load_paper_measurements()
    meas = meas[meas["observable"] == "grain_adhesion_force"]
    calibrate_effects(Model(), meas, ["ContactDamping"], ["adhesion"], [1], tmp_path, EngineSettings(),
                      log=lambda *a: None)
    per_model = 3  # pull-offs after 40, 80, 120 mN at W/R 1.4, one seed
    models = {c[1] for c in calls}
    assert len(calls) == per_model * len(models)  # every model's runs once
    assert max(batches) >= per_model * (4 + 2)  # a round's design as one batch (the start is already done)
    assert len(list((tmp_path / "models").glob("model-*/residuals.csv"))) == len(models)  # each model's scores kept


def test_an_effect_that_adds_nothing_at_a_water_ratio_shares_the_base_models_runs_there(tmp_path, monkeypatch):
    """MoistureHardness vanishes at its w_ref (Delta K = 0): at W/R 1.4 its ball, pull-off and moulding
    runs are the base model's (the same run ids, nothing simulated twice), the evaluation says so,
    and it still counts as simulated by every target; moved off its w_ref it gets runs of its own."""
    meas, seeds, eng = load_paper_measurements(), [1, 2], EngineSettings()
    targets = ["ball", "adhesion", "molding"]
    moist = Model(effects=[{"type": "MoistureHardness"}])
    base_ids = {t["run_id"] for t in planned_tasks(Model(), meas, targets, seeds, tmp_path, eng)[0]}
    moist_ids = {t["run_id"] for t in planned_tasks(moist, meas, targets, seeds, tmp_path, eng)[0]}
    assert len(base_ids) == 2 * (1 + 3 + 5) and moist_ids == base_ids  # ball, 3 preloads, 5 fill masses
    off = Model(effects=[{"type": "MoistureHardness", "w_ref": 1.2}])
    off_ids = {t["run_id"] for t in planned_tasks(off, meas, targets, seeds, tmp_path, eng)[0]}
    assert len(off_ids) == len(base_ids) and not off_ids & base_ids

    calls = []
    _fast_runs(monkeypatch, calls)
    lines = []
    runner = TaskRunner(tmp_path / "sims", workers=0, log=lambda *a: None)
    e0 = evaluate(Model(), meas, ["modulus", "ball", "adhesion"], seeds, tmp_path / "sims", eng, runner=runner,
                  log=lambda *a: None)
    n_base = len(calls)
    e1 = evaluate(moist, meas, ["modulus", "ball", "adhesion"], seeds, tmp_path / "sims", eng, runner=runner,
                  log=lines.append)
    assert len(calls) == n_base == 2 * 4  # nothing new simulated for the moisture model
    assert e1.summary["vanishing_effects"] == [{"water_ratio": 1.4, "effects": ["MoistureHardness"],
                                                "runs_of_model": Model().key()}]
    assert any("MoistureHardness add(s) nothing" in s for s in lines)
    assert all(v == moist.names() for v in e1.summary["effects_simulated"].values())
    assert "vanishing_effects" in e0.summary and e0.summary["vanishing_effects"] == []
    # the modulus rows at W/R 1.2 and 1.6 feel it; at 1.4 (the anchor) the two models agree
    m0 = e0.simulated.set_index(["observable", "water_ratio"])["value"]
    m1 = e1.simulated.set_index(["observable", "water_ratio"])["value"]
    assert m1[("grain_apparent_modulus", 1.2)] > m0[("grain_apparent_modulus", 1.2)]
    adh = e0.simulated["observable"] == "grain_adhesion_force"
    np.testing.assert_array_equal(e1.simulated[adh]["value"], e0.simulated[adh]["value"])


def test_a_measurement_reported_in_two_tables_is_scored_once(tmp_path, monkeypatch):
    """Tables 3 and 4 both report the moulded ball at 20 g, 10 mm/s, W/R 1.4 (0.379 +- 0.021, n 5): one
    measurement, one residual row (it counted twice before), and the summary names both tables. A
    user's row with the same numbers in its own dataset is another measurement and stays."""
    from riceomm.compare.core import distinct_measurements
    from riceomm.virtual import registry

    meas = load_paper_measurements()
    kept, repeats = distinct_measurements(meas)
    assert len(meas) - len(kept) == len(repeats) == 5
    assert {"observable": "rice_ball_void_fraction", "condition": "W/R 1.4, 20 g, 10 mm/s",
            "sources": ["Table 3", "Table 4"], "scored": "once"} in repeats
    user = meas[meas["source"] == "Table 3"].head(1).assign(dataset="mine")
    both, again = distinct_measurements(pd.concat([meas, user], ignore_index=True))
    assert len(both) == len(kept) + 1 and again == repeats

    def molding(params, out, engine, log, model=None, **kw):
        return [{"observable": "void_fraction", "value": 0.2 + 0.001 * (params["seed"] % 5), "unit": "1"},
                {"observable": "coordination_number", "value": 9.0, "unit": "1"}]

    monkeypatch.setitem(registry.VIRTUAL_TESTS, "molding", molding)
    lines = []
    runner = TaskRunner(tmp_path / "sims", workers=0, log=lambda *a: None)
    e = evaluate(Model(), meas, ["molding"], [1, 2], tmp_path / "sims", EngineSettings(), runner=runner,
                 log=lines.append)
    void = e.residuals[e.residuals["observable"] == "rice_ball_void_fraction"]
    assert len(void) == 5 and void["fill_mass_g"].tolist() == [20.0, 22.0, 24.0, 26.0, 28.0]
    assert e.summary["repeated_measurements"] == [{"observable": "rice_ball_void_fraction",
                                                   "condition": "W/R 1.4, 20 g, 10 mm/s",
                                                   "sources": ["Table 3", "Table 4"], "scored": "once"}]
    assert any("reported in Table 3, Table 4; scored once" in s for s in lines)
