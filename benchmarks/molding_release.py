"""How much does the moulding test's void fraction depend on its release? Lid speed, limit, version 1.

    python benchmarks/molding_release.py [--speeds 10,1] [--masses 20,28] [--seeds 3]
        [--variants default,version1,long,fast-lid] [--workers 2]
        [--work runs/molding-release] [--json benchmarks/results/molding-release.json]

The paper takes its balls out of the ring 5 minutes after moulding and measures them free (Eq. 1),
so the model's release is a means to a load-free packing, not a condition of the experiment. This
benchmark runs the quick moulding (``compare``'s own ``simulate_molding``: 8 grains stacked to 16,
W/R 1.4, moulding stress 3.5 kPa through the anchored stress unit, the base model) with the same
seeds in every variant of the release, so a seed's runs are one trajectory up to the release:

* ``default``: the test's defaults (``RELEASE_RATE`` = 0.05 /tau at most, growth in proportion to
  stress / moulding stress, at most ``release_time`` = 10 tau, until 5 % of the moulding stress);
* ``version1``: method version 1, the lid lifted at the moulding speed (``release_rate`` = the
  moulding rate; left out where that is the default's, 10 mm/s at tau_s = 0.1 s);
* ``long``: ``release_time`` 40 tau (what the 10 tau limit cuts off);
* ``fast-lid``: ``release_rate`` 4 x the default (what the lid's speed does to a creeping packing);
* ``lid-x16``: 16 x the default (where the cell outruns the packing).

Per speed [mm/s], fill mass [g] and variant: the void fraction [1] after the release (mean and seed
sd), the fraction of runs whose release met its tolerance, the release's duration [tau], the stress
left at its end over the moulding stress, and the run's time [s] on its worker; per variant but the
default, the void fraction's difference from the default seed by seed, z against its seed spread,
and the difference over the measured se of the row (Table 3's sd / sqrt(n): the loop's yardstick).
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
from riceomm.compare.simulate import simulate_molding
from riceomm.effects import Model
from riceomm.engine import EngineSettings
from riceomm.measurements.dataset import load_paper_measurements
from riceomm.sweeps.catalog import Catalog
from riceomm.sweeps.runner import TaskRunner
from riceomm.virtual.molding import DEFAULT_TAU_S, RELEASE_RATE, compression_rate

sys.path.insert(0, str(Path(__file__).resolve().parent))
from faithfulness_molding import numbers, write_json  # noqa: E402

NAME = "molding_release.py"
VARIANTS = ("default", "version1", "long", "fast-lid", "lid-x16")
READ = ("void_fraction", "released", "release_duration", "release_end_stress", "final_strain")


def variant_params(name: str, speed_mm_s: float, tau_s: float = DEFAULT_TAU_S) -> dict | None:
    """The moulding test's parameters of release variant ``name`` at ``speed_mm_s``; None where the
    variant is the default (version 1 at the release speed)."""
    lid = RELEASE_RATE
    if name == "default":
        return {}
    if name == "version1":
        rate = compression_rate(speed_mm_s, tau_s)
        return None if np.isclose(rate, lid) else {"release_rate": rate}
    if name == "long":
        return {"release_time": 40.0}
    if name == "fast-lid":
        return {"release_rate": 4 * lid}
    if name == "lid-x16":
        return {"release_rate": 16 * lid}
    raise ValueError(f"unknown variant {name!r} (known: {', '.join(VARIANTS)})")


def summarize(runs: pd.DataFrame, measured_se: dict) -> pd.DataFrame:
    """One row per speed, mass and variant from ``runs`` (one row per run: speed, mass, variant, seed,
    the READ observables, molding_stress, run_s)."""
    rows = []
    for (v, m, name), g in runs.groupby(["speed [mm/s]", "fill_mass [g]", "variant"], sort=False):
        g = g.sort_values("seed")
        row = {"speed [mm/s]": v, "fill_mass [g]": m, "variant": name, "n": len(g),
               "void_fraction [1]": g["void_fraction"].mean(), "void_sd [1]": g["void_fraction"].std(ddof=1),
               "released [fraction]": g["released"].mean(), "release_duration [tau]": g["release_duration"].mean(),
               "end_stress / molding_stress": (g["release_end_stress"] / g["molding_stress"]).mean(),
               "run [s]": g["run_s"].mean()}
        base = runs[(runs["speed [mm/s]"] == v) & (runs["fill_mass [g]"] == m) & (runs["variant"] == "default")]
        if name != "default" and len(base):
            d = g.set_index("seed")["void_fraction"] - base.set_index("seed")["void_fraction"]
            d = d.dropna()
            row["minus_default [1]"] = d.mean()
            row["z"] = d.mean() / (d.std(ddof=1) / np.sqrt(len(d))) if len(d) > 1 and d.std(ddof=1) > 0 else np.nan
            se = measured_se.get((float(v), float(m)), np.nan)
            row["over_measured_se"] = d.mean() / se
        rows.append(row)
    return pd.DataFrame(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speeds", default="10,1", help="lid speeds [mm/s] of the moulding (paper: 0.1-10)")
    ap.add_argument("--masses", default="20,28", help="fill masses [g] (paper: 20-28)")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--variants", default=",".join(VARIANTS[:4]), help=f"of {', '.join(VARIANTS)}")
    ap.add_argument("--workers", type=int, default=None, help="Dask workers (default one per core; 0: in this process)")
    ap.add_argument("--work", default="runs/molding-release", help="runs (reused when intact on a rerun)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    if a.seeds < 2:
        raise SystemExit(f"{NAME}: --seeds must be >= 2 (the noise is the seed spread)")
    speeds, masses = numbers(a.speeds, "--speeds", NAME), numbers(a.masses, "--masses", NAME)
    variants = [x.strip() for x in a.variants.split(",") if x.strip()]
    bad = [x for x in variants if x not in VARIANTS]
    if bad or not variants:
        raise SystemExit(f"{NAME}: --variants {a.variants!r}: unknown {bad}; known: {', '.join(VARIANTS)}")
    if "default" not in variants:
        variants.insert(0, "default")  # the differences are taken against it
    t0 = time.perf_counter()
    engine = EngineSettings(threads=1 if a.workers != 0 else None)  # one thread per worker
    model = Model()
    scale = calibrate(model, engine=engine)
    seeds = list(range(1, a.seeds + 1))
    work = Path(a.work)
    planned, owner = [], []
    for speed in speeds:
        cond = pd.DataFrame([{"water_ratio": 1.4, "fill_mass_g": m, "speed_mm_s": speed} for m in masses])
        for name in variants:
            params = variant_params(name, speed, scale.tau_s)
            if params is None:
                continue
            cap = PlanningRunner()
            try:
                simulate_molding(model, scale, cond, seeds, work, engine, lambda *x: None, runner=cap,
                                 test_params=params)
            except Planned:
                planned += cap.tasks
                owner += [(speed, name)] * len(cap.tasks)
    results = TaskRunner(work / "simulations", workers=a.workers, log=lambda *x: None).run(planned, "moulding runs")
    times = Catalog(work / "simulations").table().set_index("run_id")
    times = times["finished_at"] - times["started_at"]  # s on its worker
    rows = []
    for t, r, (speed, name) in zip(planned, results, owner):
        if r["status"] != "done":
            raise SystemExit(f"{NAME}: run {t['label']} ({name}) seed {t['seed']} failed: {r['error']}")
        got = {x["observable"]: x["value"] for x in r["summary"]}
        seed = int(Path(t["out_dir"]).name.split("-")[0].removeprefix("seed"))
        rows.append({"speed [mm/s]": speed, "fill_mass [g]": t["test_params"]["fill_mass_g"], "variant": name,
                     "seed": seed, **{k: got[k] for k in READ}, "molding_stress": t["test_params"]["molding_stress"],
                     "run_s": float(times.get(t["run_id"], np.nan))})
    runs = pd.DataFrame(rows)
    meas = load_paper_measurements()
    m = meas[(meas["observable"] == "rice_ball_void_fraction") & np.isclose(meas["water_ratio"], 1.4)]
    se = {(float(x.speed_mm_s), float(x.fill_mass_g)): float(x.sd / np.sqrt(x.n)) for x in m.itertuples()}
    table = summarize(runs, se)
    out = {"command": f"python benchmarks/{NAME} " + " ".join(sys.argv[1:] if argv is None else argv),
           "variants": {s: {n: variant_params(n, s, scale.tau_s) for n in variants} for s in speeds},
           "release_rate [1/tau]": RELEASE_RATE, "seeds": seeds, "engine dt [tau]": engine.dt,
           "stress_unit [kPa per epsilon/sigma^3]": scale.stress_kpa, "runs": runs.to_dict(orient="records"),
           "rows": table.to_dict(orient="records")}
    out["wall_s"] = time.perf_counter() - t0
    with pd.option_context("display.width", 250, "display.max_columns", 30):
        print(table.round(4).to_string(index=False))
    print(f"{len(runs)} runs, {out['wall_s']:.0f} s in all")
    write_json(a.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
