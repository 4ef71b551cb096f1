"""The comparison's uncertainty bookkeeping is honest: model-vs-itself z-scores are N(0, 1)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from riceomm.analysis import free_volume_fraction
from riceomm.compare import compare, standardized_residual, summarize
from riceomm.compare.core import measured_table
from riceomm.measurements import load_paper_measurements
from riceomm.model.grain import GrainSpec, build_grain
from riceomm.model.packing import loose_assembly


def test_z_is_standard_normal_for_same_distribution():
    rng = np.random.default_rng(2024)
    n_cond = 4000
    a = rng.normal(3.0, 0.7, size=(n_cond, 5))
    b = rng.normal(3.0, 0.7, size=(n_cond, 5))
    z = standardized_residual(a.mean(1), a.std(1, ddof=1), 5, b.mean(1), b.std(1, ddof=1), 5)
    # sampling error of the mean ~ 1/sqrt(4000) = 0.016, of the variance ~ sqrt(2/4000) = 0.022
    assert abs(z.mean()) < 0.06
    assert abs(z.var() - 1) < 0.1
    assert stats.kstest(z, "norm").pvalue > 0.001
    # a real offset of 3 standard errors is seen
    z_off = standardized_residual(a.mean(1), a.std(1, ddof=1), 5, b.mean(1) + 3 * 0.7 * np.sqrt(2 / 5),
                                  b.std(1, ddof=1), 5)
    assert 2.0 < np.median(z_off) < 3.5


def _model_output(seeds, conditions, grain):
    """Free-volume fraction of randomly oriented grains (the model's packing geometry) per condition."""
    rows = []
    for c, shrink in enumerate(conditions):
        for s in seeds:
            asm = loose_assembly(grain, (2, 2, 2), seed=1000 * c + s)
            x = asm.positions.reshape(asm.n_grains, asm.n_beads, 3)
            cen = x.mean(axis=1, keepdims=True)
            pos = (x + cen * (shrink - 1)).reshape(-1, 3)
            rows.append({"observable": "test_free_volume", "fill_mass_g": float(c),
                         "value": free_volume_fraction(pos, asm.box * shrink, spacing=0.35)})
    return pd.DataFrame(rows)


def test_model_against_its_own_output_is_consistent():
    grain = build_grain(GrainSpec(n_beads=30))
    conditions = np.linspace(0.55, 0.9, 24)
    meas_runs = _model_output(range(5), conditions, grain)
    sim = _model_output(range(5, 10), conditions, grain)
    meas = (meas_runs.groupby(["observable", "fill_mass_g"])["value"].agg(["mean", "std", "count"]).reset_index()
            .rename(columns={"std": "sd", "count": "n"}))
    meas["unit"] = "1"
    res = compare(meas, sim)
    assert len(res) == len(conditions)
    summ = summarize(res)
    lo, hi = summ["chi2_per_dof_99pct_range"]
    assert lo < summ["chi2_per_dof"] < hi, summ
    # and a biased model is caught
    biased = sim.assign(value=sim["value"] + 0.02)
    assert summarize(compare(meas, biased))["chi2_per_dof"] > hi


def test_measured_table_folds_ranges_and_missing_sd():
    m = measured_table(load_paper_measurements())
    infl = m[m["observable"] == "rice_ball_inflection_strain"]
    assert len(infl) == 1
    assert infl["mean"].iloc[0] == pytest.approx(0.25) and infl["sd_used"].iloc[0] == pytest.approx(0.025)
    cn = m[(m["observable"] == "rice_ball_coordination_number") & (m["fill_mass_g"] == 20) &
           (m["speed_mm_s"] == 0.1) & (m["table"].astype(str).str.contains("5"))]
    assert cn["sd_used"].iloc[0] == pytest.approx(0.5)  # printed "6" with no sd: half the last digit


def test_compare_cli_writes_the_report(tmp_path, capsys):
    """End to end on the cheapest target: grain moduli per water ratio vs the paper's values."""
    import json

    from riceomm.cli import main

    code = main(["compare", "--targets", "modulus", "--out", str(tmp_path), "--platform", "CPU"])
    assert code == 0
    res = pd.read_csv(tmp_path / "residuals.csv")
    for col in ("observable", "condition", "measured", "sd", "simulated", "sim_sd", "z", "flag"):
        assert col in res.columns
    assert set(res["water_ratio"]) == {1.2, 1.4, 1.6}
    anchor = res[res["water_ratio"] == 1.4]
    assert anchor["role"].iloc[0] == "calibration"
    assert anchor["simulated"].iloc[0] == pytest.approx(70.0, rel=1e-9)  # the stress unit is fitted there
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["dof"] == 2 and "grain_apparent_modulus" in summary["per_observable"]
    assert (tmp_path / "report.md").read_text().startswith("# riceomm: model vs measurements")
    assert (tmp_path / "sim_vs_measured.png").exists()


def test_a_dropped_replicate_is_reported(tmp_path, monkeypatch):
    """A ball replicate without an inflection point is left out of the statistics and listed as dropped
    (the compression run itself is replaced by a straight, inflection-free curve)."""
    import json

    import riceomm.sweeps.tasks as T
    from riceomm.cli import main

    def straight_run(cfg, run_dir, **kw):
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "run.json").write_text(json.dumps({"config": cfg.to_dict()}))
        x = np.linspace(0, 0.5, 21)
        df = pd.DataFrame({"run": cfg.name, "strain": x, "stress_zz [epsilon/sigma^3]": 2 * x,
                           "kinetic_temperature [epsilon/k_B]": 0.0257, "coordination_number": 6.0})
        df.to_csv(run_dir / "frames.csv", index=False)
        return df

    monkeypatch.setattr(T, "run_compression", straight_run)  # the sweep engine runs them here (--workers 0)
    assert main(["compare", "--targets", "modulus,ball", "--seeds", "2", "--workers", "0", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert [(d["observable"], d["seed"]) for d in summary["dropped_replicates"]] == \
        [("rice_ball_inflection_strain", 1), ("rice_ball_inflection_strain", 2)]
    report = (tmp_path / "report.md").read_text()
    assert "Dropped replicates" in report
    assert "## Fitted, not predicted" in report and "W/R 1.4" in report.split("## Fitted, not predicted")[1]
    assert "<NA>" not in report and "| nan |" not in report
    assert summary["effects_simulated"]["ball"] == ["GrainHardness", "GrainCore", "LJAdhesion"]
    from riceomm.sweeps import Catalog  # the runs went through the sweep engine and its catalog
    table = Catalog(tmp_path).table()
    assert sorted(table["seed"]) == [1, 2] and set(table["sweep"]) == {"compare:ball"}
    assert (table["status"] == "done").all()


def test_each_condition_has_its_own_replicate_seeds_shared_by_every_model(tmp_path):
    """Replicate n of a pull-off test gets one seed per preload (independent errors across conditions,
    as the per-row noise model assumes) and the same seed for every model (common random numbers)."""
    from riceomm.compare.batch import Planned, PlanningRunner
    from riceomm.compare.simulate import condition_seed, simulate_adhesion
    from riceomm.effects import Model
    from riceomm.engine import EngineSettings
    from riceomm.physical import PhysicalScale

    cond = pd.DataFrame({"water_ratio": [1.4, 1.4, 1.4], "preload_mN": [40.0, 80.0, 120.0]})
    seeds = {}
    for model in (Model(), Model(K=200.0)):
        cap = PlanningRunner()
        with pytest.raises(Planned):
            simulate_adhesion(model, PhysicalScale(sigma_mm=0.68, stress_kpa=0.14), cond, [1, 2], tmp_path, EngineSettings(), print, runner=cap)
        seeds[model.key()] = [t["test_params"]["seed"] for t in cap.tasks]
    a, b = seeds.values()
    assert a == b and len(set(a)) == 6
    assert condition_seed(1, "x") == condition_seed(1, "x") != condition_seed(2, "x")
    assert all(1 <= s < 2 ** 31 - 1 for s in a)


def test_a_scale_that_differs_in_its_last_bits_keys_the_same_runs(tmp_path):
    """The preload comes through the calibrated stress unit (a simulation): a unit 1 ulp away must give
    the same run ids (cached runs are reused), a unit 1e-6 away other ones."""
    from riceomm.compare.batch import Planned, PlanningRunner
    from riceomm.compare.simulate import simulate_adhesion
    from riceomm.effects import Model
    from riceomm.engine import EngineSettings
    from riceomm.physical import PhysicalScale

    cond = pd.DataFrame({"water_ratio": [1.4], "preload_mN": [80.0]})
    ids = []
    for unit in (0.14, np.nextafter(0.14, 1.0), 0.14 * (1 + 1e-6)):
        cap = PlanningRunner()
        with pytest.raises(Planned):
            simulate_adhesion(Model(), PhysicalScale(sigma_mm=0.68, stress_kpa=unit), cond, [1], tmp_path,
                              EngineSettings(), print, runner=cap)
        ids.append(cap.tasks[0]["run_id"])
    assert ids[0] == ids[1] != ids[2]


def test_another_setting_of_the_pull_off_test_is_another_run_in_another_folder_with_the_same_seeds(tmp_path):
    """benchmarks/faithfulness_adhesion.py runs the loop's pull-off with other test parameters: each
    setting keys its own runs and folders (no collision with the loop's), with the same replicate seeds
    (common random numbers); the conditions' own parameters cannot be overridden."""
    from riceomm.compare.batch import Planned, PlanningRunner
    from riceomm.compare.simulate import simulate_adhesion
    from riceomm.effects import Model
    from riceomm.engine import EngineSettings
    from riceomm.physical import PhysicalScale

    cond = pd.DataFrame({"water_ratio": [1.4], "preload_mN": [80.0]})
    scale = PhysicalScale(sigma_mm=0.68, stress_kpa=0.14)
    got = []
    for params in (None, {"hold_time": 10.0}, {"hold_time": 10.0, "force_hold": True}):
        cap = PlanningRunner()
        with pytest.raises(Planned):
            simulate_adhesion(Model(), scale, cond, [1, 2], tmp_path, EngineSettings(), print, runner=cap,
                              test_params=params)
        got.append(cap.tasks)
    ids = [{t["run_id"] for t in ts} for ts in got]
    dirs = [{t["out_dir"] for t in ts} for ts in got]
    assert all(len(i) == 2 for i in ids) and not (ids[0] & ids[1]) and not (ids[1] & ids[2])
    assert not (dirs[0] & dirs[1]) and not (dirs[1] & dirs[2])
    assert [t["test_params"]["seed"] for t in got[0]] == [t["test_params"]["seed"] for t in got[2]]
    assert got[2][0]["test_params"]["hold_time"] == 10.0 and got[2][0]["test_params"]["force_hold"] is True
    with pytest.raises(ValueError, match="preload"):
        simulate_adhesion(Model(), scale, cond, [1], tmp_path, EngineSettings(), print, runner=PlanningRunner(),
                          test_params={"preload": 5.0})
    for bad, msg in (({"hold_tme": 10.0}, r"unknown parameter\(s\) \['hold_tme'\]"),
                     ({"hold_time": -1.0}, "hold_time=-1.0 is outside")):
        with pytest.raises(ValueError, match=msg):  # before any run is planned
            simulate_adhesion(Model(), scale, cond, [1], tmp_path, EngineSettings(), print, runner=PlanningRunner(),
                              test_params=bad)


def test_another_setting_of_the_moulding_test_is_another_run_with_the_same_seeds(tmp_path):
    """benchmarks/faithfulness_molding_settings.py runs the loop's moulding with another time step: its
    runs and folders are its own, the replicate seeds and the packing folder the same; the conditions'
    and the physical scale's parameters cannot be overridden, unknown names are refused up front."""
    from riceomm.compare.batch import Planned, PlanningRunner
    from riceomm.compare.simulate import QUICK_MOLDING_SETTING, simulate_molding
    from riceomm.effects import Model
    from riceomm.engine import EngineSettings
    from riceomm.physical import PhysicalScale

    cond = pd.DataFrame({"water_ratio": [1.4], "fill_mass_g": [24.0], "speed_mm_s": [10.0]})
    scale = PhysicalScale(sigma_mm=0.68, stress_kpa=0.14)
    got = []
    for params, quick in (({}, True), ({"dt": 0.004}, True), (None, True), (None, False),
                          (dict(QUICK_MOLDING_SETTING), True)):
        cap = PlanningRunner()
        with pytest.raises(Planned):
            simulate_molding(Model(), scale, cond, [1, 2], tmp_path, EngineSettings(), print, runner=cap,
                             test_params=params, quick=quick)
        got.append(cap.tasks)
    assert not ({t["run_id"] for t in got[0]} & {t["run_id"] for t in got[1]})
    assert not ({t["out_dir"] for t in got[0]} & {t["out_dir"] for t in got[1]})
    assert [t["test_params"]["seed"] for t in got[0]] == [t["test_params"]["seed"] for t in got[1]]
    assert got[1][0]["test_params"]["dt"] == 0.004 and "dt" not in got[0][0]["test_params"]
    # no test_params: the loop's setting - QUICK_MOLDING_SETTING at the quick scale, the defaults at full size
    assert [t["run_id"] for t in got[2]] == [t["run_id"] for t in got[4]]
    assert "dt" not in got[3][0]["test_params"] and got[3][0]["kwargs"]["system"] == "paper27"
    for bad, msg in (({"tau_s": 1.0}, "come from the conditions"), ({"fill_mass_g": 20.0}, "come from the conditions"),
                     ({"d_t": 0.004}, r"unknown parameter\(s\) \['d_t'\]"), ({"dt": -1.0}, "dt=-1.0 is outside")):
        with pytest.raises(ValueError, match=msg):
            simulate_molding(Model(), scale, cond, [1], tmp_path, EngineSettings(), print, runner=PlanningRunner(),
                             test_params=bad)


def test_quick_moulding_scores_the_void_fraction_and_names_the_coordination_number_unscored(tmp_path):
    """benchmarks/faithfulness_molding.py: the quick 8-grain packing's coordination number is 15-25 %
    below the paper-size one (z -2.4 and -13), so the quick scale leaves it out - and says so."""
    from riceomm.compare.evaluate import QUICK_UNFAITHFUL, evaluate, quick_rows
    from riceomm.effects import Model
    from riceomm.engine import EngineSettings

    paper = load_paper_measurements()
    cond = (paper["water_ratio"] == 1.4) & (paper["speed_mm_s"] == 10.0) & (paper["fill_mass_g"] == 24.0)
    meas = paper[cond & paper["observable"].isin(["rice_ball_void_fraction", "rice_ball_coordination_number"])]
    assert set(meas["observable"]) == {"rice_ball_void_fraction", "rice_ball_coordination_number"}
    assert set(meas.loc[quick_rows(meas), "observable"]) == {"rice_ball_void_fraction"}
    e = evaluate(Model(), meas, ["molding"], [1], tmp_path, EngineSettings(), quick=True, log=lambda *a: None)
    assert set(e.residuals["observable"]) == {"rice_ball_void_fraction"}
    left = [r for r in e.summary["not_simulated"] if r["observable"] in QUICK_UNFAITHFUL]
    assert left and all("not scored" in r["why"] and "faithfulness_molding" in r["why"] for r in left)


def test_a_failed_run_stops_the_comparison_with_its_reason_not_as_a_blow_up():
    """A run the sweep engine gave up (no worker) is a RunFailedError carrying that reason."""
    from riceomm.compare.simulate import _run
    from riceomm.engine import RunFailedError, SimulationBlewUpError

    class GaveUp:
        def run(self, tasks, what):
            return [{"status": "failed", "error": "no Dask worker for 600 s (resumable: run again)"} for _ in tasks]

    with pytest.raises(RunFailedError, match=r"molding: run m20 seed 1 failed: no Dask worker for 600 s") as e:
        _run(GaveUp(), [{"label": "m20", "seed": 1}], "molding")
    assert not isinstance(e.value, SimulationBlewUpError)
