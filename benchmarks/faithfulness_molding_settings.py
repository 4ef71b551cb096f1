"""Is another setting of the quick moulding test equivalent to the validated one? Levels and sensitivities.

    python benchmarks/faithfulness_molding_settings.py [--other dt=0.004] [--reference ''] [--masses 20,24,28]
        [--seeds 3] [--effects all] [--no-drift] [--speed 10] [--workers 2]
        [--work runs/faithfulness-molding-settings] [--json benchmarks/results/faithfulness-molding-settings.json]

The loop's ``molding`` target at the quick scale (8 grains stacked to 16, 10 mm/s through tau = 0.1 s,
W/R 1.4, moulding stress 3.5 kPa through the anchored stress unit) was shown faithful to the 27-grain
test for its void fraction at dt 0.001 (``faithfulness_molding.py``). A cheaper setting (``--other``,
the moulding test's parameter names: e.g. its own time step ``dt`` [tau]) may replace it only if
the loop would learn the same from it: the void fraction of the base model, and the shift that each
model the diagnosis simulates gives it (the base with K and epsilon raised 10 % - the drift check -
and every candidate effect at strength 1, the score test's step), the same within the noise. Every
run goes through ``compare``'s own ``simulate_molding`` with the same seeds for every model and
setting (common random numbers; the packing is made at the engine's dt in both settings, so the
runs of one seed start from one packing, shared through one folder: the settings' runs are told
apart by the tag of their condition folders).

Per fill mass [g] and model: the mean void fraction [1] and its seed sd in each setting, z against
the seed spreads alone and z_loop against the loop's noise for the row (the measured mean's
standard error, Table 3's sd / sqrt(n), beside the seed spreads); for every model but the base its
shift of the void fraction (model - base, seed by seed) in each setting, z of the shifts'
difference, and the shift over the measured se (how much the row tells the score test). The
coordination number is reported too (not scored at the quick scale). Also the time of one run [s]
in each setting, on its worker.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from riceomm.compare.batch import Planned, PlanningRunner
from riceomm.compare.calibration import calibrate
from riceomm.compare.simulate import of_setting, simulate_molding
from riceomm.diagnose.loop import DRIFT_STEP, candidate_names
from riceomm.effects import Model
from riceomm.engine import EngineSettings
from riceomm.measurements.dataset import load_paper_measurements
from riceomm.sweeps.catalog import Catalog
from riceomm.sweeps.runner import TaskRunner

sys.path.insert(0, str(Path(__file__).resolve().parent))
from faithfulness_molding import compare_settings, numbers, parse_settings, write_json  # noqa: E402

NAME = "faithfulness_molding_settings.py"
OBSERVABLES = ("rice_ball_void_fraction", "rice_ball_coordination_number")  # compare's moulding rows


def models_to_compare(effects: list[str], drift: bool) -> dict:
    """name -> Model: the base, the drift check's two (K, epsilon x (1 + DRIFT_STEP)), each effect at strength 1."""
    base = Model()
    out = {"base": base}
    if drift:
        out.update({f"{p} x {1 + DRIFT_STEP:g}": base.replace(**{p: getattr(base, p) * (1 + DRIFT_STEP)})
                    for p in ("K", "epsilon")})
    out.update({e: base.with_effects({"type": e, "strength": 1.0}) for e in effects})
    return out


def run_seconds(runs: pd.DataFrame, params: dict) -> float:
    """Mean time [s] of one run of a setting on its worker (catalog start -> finish); its runs are those
    whose condition folder carries the setting's tag (:func:`riceomm.compare.simulate.of_setting`)."""
    mine = runs[runs["out_dir"].map(lambda d: of_setting(Path(d).parent.name, params or None))]
    return float((mine["finished_at"] - mine["started_at"]).mean())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--other", default="dt=0.004", help="the other setting: moulding test parameters KEY=VALUE,...")
    ap.add_argument("--reference", default="", help="the reference setting (default: the test's defaults)")
    ap.add_argument("--masses", default="20,24,28", help="fill masses [g] (paper: 20-28)")
    ap.add_argument("--speed", type=float, default=10.0, help="lid speed [mm/s] (the quick scale's 10)")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--effects", default="all", help="candidate effects compared at strength 1 ('none': no effect)")
    ap.add_argument("--no-drift", action="store_true", help="leave out the K and epsilon steps of the drift check")
    ap.add_argument("--workers", type=int, default=None, help="Dask workers (default one per core; 0: in this process)")
    ap.add_argument("--work", default="runs/faithfulness-molding-settings", help="runs (reused when intact on a rerun)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    if a.seeds < 2:
        raise SystemExit(f"{NAME}: --seeds must be >= 2 (the noise is the seed spread)")
    if a.speed <= 0:
        raise SystemExit(f"{NAME}: --speed {a.speed}: must be > 0")
    masses = numbers(a.masses, "--masses", NAME)
    other = parse_settings(a.other, "molding", NAME, "--other")
    reference = parse_settings(a.reference, "molding", NAME, "--reference") if a.reference.strip() else {}
    try:
        effects = [] if a.effects == "none" else candidate_names(a.effects)
    except ValueError as exc:
        raise SystemExit(f"{NAME}: --effects: {exc}") from None
    settings = {"reference": reference, "other": other}
    t0 = time.perf_counter()
    engine = EngineSettings(threads=1 if a.workers != 0 else None)  # one thread per worker: no oversubscription
    models = models_to_compare(effects, not a.no_drift)
    scale = calibrate(models["base"], engine=engine)  # one stress unit for every model: the shifts are the models'
    cond = pd.DataFrame([{"water_ratio": 1.4, "fill_mass_g": m, "speed_mm_s": a.speed} for m in masses])
    seeds = list(range(1, a.seeds + 1))
    work = Path(a.work)
    runner = TaskRunner(work / "simulations", workers=a.workers, log=lambda *x: None)
    out = {"command": f"python benchmarks/{NAME} " + " ".join(sys.argv[1:] if argv is None else argv),
           "settings": settings, "masses [g]": masses, "speed [mm/s]": a.speed, "water_ratio": 1.4, "seeds": seeds,
           "engine dt [tau]": engine.dt, "stress_unit [kPa per epsilon/sigma^3]": scale.stress_kpa,
           "models": {k: m.to_dict() for k, m in models.items()}}
    # every run of every model and setting as one batch (no worker idle between models)
    planned = []
    for s, params in settings.items():
        for model in models.values():
            cap = PlanningRunner()
            try:
                simulate_molding(model, scale, cond, seeds, work, engine, lambda *x: None, runner=cap,
                                 test_params=params)
            except Planned:
                planned += cap.tasks
    runner.run(planned, "moulding runs")
    values = {obs: {} for obs in OBSERVABLES}
    for s, params in settings.items():
        for m, model in models.items():
            rows, _ = simulate_molding(model, scale, cond, seeds, work, engine, lambda *x: None,
                                       runner=runner, test_params=params)
            got = pd.DataFrame(rows)
            for obs in OBSERVABLES:
                values[obs][(m, s)] = got[got["observable"] == obs]
    runs = Catalog(work / "simulations").table()
    out["run_s"] = {s: run_seconds(runs, params) for s, params in settings.items()}
    meas = load_paper_measurements()
    se = {}
    for obs in OBSERVABLES:
        m = meas[(meas["observable"] == obs) & np.isclose(meas["water_ratio"], 1.4)
                 & np.isclose(meas["speed_mm_s"], a.speed)]
        se[obs] = {float(r.fill_mass_g): float(r.sd / np.sqrt(r.n)) for r in m.itertuples()}
    out["measured_se [1]"] = se
    tables = {obs: compare_settings(values[obs], list(settings), list(models), se[obs], "fill_mass_g",
                                    "fill_mass [g]", "1") for obs in OBSERVABLES}
    for obs, t in tables.items():
        out[obs] = {"rows": t.to_dict(orient="records"), "max_abs_z": float(t["z"].abs().max()),
                    "max_abs_z_loop": float(t["z_loop"].abs().max())}
        if "z_shift" in t:
            out[obs]["max_abs_z_shift"] = float(t["z_shift"].abs().max())
    out["wall_s"] = time.perf_counter() - t0
    with pd.option_context("display.width", 220):
        for obs, t in tables.items():
            print(f"{obs}{'' if obs == 'rice_ball_void_fraction' else ' (not scored at the quick scale)'}:")
            print(t.round(4).to_string(index=False))
    print(f"settings: reference {reference or 'the defaults'}, other {other}; one run {out['run_s']['reference']:.1f} s "
          f"vs {out['run_s']['other']:.1f} s on its worker ({a.workers if a.workers is not None else 'one per core'} "
          f"workers); {out['wall_s']:.0f} s in all")
    write_json(a.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
