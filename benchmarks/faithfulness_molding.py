"""Is the quick moulding test faithful? Its void fraction and coordination number against the full size.

    python benchmarks/faithfulness_molding.py [--masses 20,28] [--speed 10] [--seeds 3] [--workers 2]
        [--work runs/faithfulness-molding] [--json benchmarks/results/faithfulness-molding.json]

The loop's ``molding`` target runs at quick scale on the ``quick8`` system (8 grains, stacked to
16 along z so that the moulded cell stays above twice the cut-off), at the paper's speed mapped
through tau = 0.1 s, dt 0.001, the base model; the full setting is the paper's 27-grain packing
(``paper27``), the same protocol. Both go through ``compare``'s own ``simulate_molding`` (same
moulding stress 3.5 kPa through the anchored stress unit, same seeds), so the only difference is
the system. Per fill mass [g] the script reports, for each size, the mean and seed sd of the
observables the loop scores (``rice_ball_void_fraction``, ``rice_ball_coordination_number``,
dimensionless) and z = (quick - full) / se with se from both seed spreads: the noise the loop
assumes for these rows. |z| < 2: the quick test predicts the full one within that noise. Also
the moulding strain [1] and the wall time per run [s] of each size.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from riceomm.compare.calibration import calibrate
from riceomm.compare.simulate import check_test_params, simulate_molding
from riceomm.effects import Model
from riceomm.engine import EngineSettings
from riceomm.sweeps.runner import TaskRunner

OBSERVABLES = ("rice_ball_void_fraction", "rice_ball_coordination_number")


def numbers(text: str, name: str, script: str = "faithfulness_molding.py") -> list[float]:
    """Option ``name``'s comma-separated positive numbers; a bad one exits naming ``script``, the option and the text."""
    try:
        vals = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise SystemExit(f"{script}: {name} {text!r}: give numbers joined by commas") from None
    if not vals or any(v <= 0 for v in vals):
        raise SystemExit(f"{script}: {name} {text!r}: every value must be > 0")
    return vals


def seed_se(a, b) -> float:
    """Standard error of mean(a) - mean(b) from both replicate spreads (unpaired; a, b 1-d, n >= 2 each)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.sqrt(a.var(ddof=1) / len(a) + b.var(ddof=1) / len(b)))


def seed_z(a, b) -> float:
    """(mean a - mean b) / :func:`seed_se` (NaN where both spreads are 0)."""
    se = seed_se(a, b)
    return float((np.mean(a) - np.mean(b)) / se) if se > 0 else float("nan")


def write_json(path, out: dict) -> None:
    """Write a benchmark's result document (when ``--json`` names a file) and say so."""
    if path:
        Path(path).write_text(json.dumps(out, indent=1, default=float) + "\n")
        print(f"wrote {path}")


def parse_settings(text: str, kind: str, script: str, option: str = "--full") -> dict:
    """'key=value,...' -> {key: float or bool}: parameters of virtual test ``kind`` that ``simulate_KIND``
    takes as ``test_params`` (:func:`riceomm.compare.simulate.check_test_params`); a bad item exits
    naming ``script``, ``option`` and the item."""
    out = {}
    for item in (x.strip() for x in text.split(",") if x.strip()):
        key, sep, value = item.partition("=")
        value = value.strip().lower()
        if not sep:
            raise SystemExit(f"{script}: {option} {item!r}: give KEY=VALUE (a number, true or false)")
        if value in ("true", "false"):
            out[key.strip()] = value == "true"
            continue
        try:
            out[key.strip()] = float(value)
        except ValueError:
            raise SystemExit(f"{script}: {option} {item!r}: give KEY=VALUE (a number, true or false)") from None
    if not out:
        raise SystemExit(f"{script}: {option} {text!r}: no setting given")
    try:
        check_test_params(kind, out)
    except ValueError as exc:
        raise SystemExit(f"{script}: {option}: {exc}") from None
    return out


def compare_settings(values: dict, settings: list[str], models: list[str], measured_se: dict,
                     condition: str, label: str, unit: str) -> pd.DataFrame:
    """values[(model, setting)]: DataFrame of ``condition``, seed, value [``unit``]; measured_se:
    condition value -> standard error [unit] of the measured mean. One row per model, setting (other
    than the first, the reference) and condition (column ``label``): both means and sds; z against
    the seed spreads alone and z_loop against the loop's noise for the row (the seed spreads and the
    measurement's se); for the models other than "base" their shifts (model - base, seed by seed) and
    the z of the shifts' difference (the sensitivity the loop's score test reads)."""
    ref = settings[0]

    def at(model, setting, c):  # the values at condition c, indexed by seed
        f = values[(model, setting)]
        return f[f[condition] == c].set_index("seed")["value"].sort_index()

    rows = []
    for m in models:
        for s in settings[1:]:
            for c in sorted(values[(m, ref)][condition].unique()):
                q, f = at(m, ref, c), at(m, s, c)
                row = {"model": m, "setting": s, label: c, f"{ref}_mean [{unit}]": q.mean(),
                       f"{ref}_sd [{unit}]": q.std(ddof=1), f"other_mean [{unit}]": f.mean(),
                       f"other_sd [{unit}]": f.std(ddof=1), "n": len(q), "z": seed_z(q.values, f.values)}
                se_loop = np.sqrt(seed_se(q, f) ** 2 + measured_se.get(c, np.nan) ** 2)
                row["z_loop"] = float((q.mean() - f.mean()) / se_loop)
                if m != "base":
                    dq, df = (q - at("base", ref, c)).dropna(), (f - at("base", s, c)).dropna()
                    row.update({f"shift_{ref} [{unit}]": dq.mean(), f"shift_other [{unit}]": df.mean(),
                                "z_shift": seed_z(dq.values, df.values),
                                "shift_over_se_loop": float(dq.mean() / measured_se.get(c, np.nan))})
                rows.append(row)
    return pd.DataFrame(rows)


def compare_sizes(quick: pd.DataFrame, full: pd.DataFrame) -> pd.DataFrame:
    """One row per fill mass and observable: mean, sd, n of each size and z (quick - full) / se."""
    rows = []
    for (m, obs), q in quick.groupby(["fill_mass_g", "observable"]):
        f = full[(full["fill_mass_g"] == m) & (full["observable"] == obs)]
        rows.append({"fill_mass [g]": m, "observable": obs, "quick_mean": q["value"].mean(),
                     "quick_sd": q["value"].std(ddof=1), "full_mean": f["value"].mean(),
                     "full_sd": f["value"].std(ddof=1), "n_quick": len(q), "n_full": len(f),
                     "z": seed_z(q["value"], f["value"])})
    return pd.DataFrame(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--masses", default="20,28", help="fill masses [g] (paper: 20-28)")
    ap.add_argument("--speed", default="10", help="lid speed [mm/s] (the quick scale's 10)")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--workers", type=int, default=None, help="Dask workers (default one per core; 0: in this process)")
    ap.add_argument("--work", default="runs/faithfulness-molding", help="runs (reused when intact on a rerun)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    if a.seeds < 2:
        raise SystemExit("faithfulness_molding.py: --seeds must be >= 2 (the noise is the seed spread)")
    masses, speeds = numbers(a.masses, "--masses"), numbers(a.speed, "--speed")
    t0 = time.perf_counter()
    engine = EngineSettings(threads=1 if a.workers != 0 else None)  # one thread per worker: no oversubscription
    model = Model()
    scale = calibrate(model, engine=engine)
    cond = pd.DataFrame([{"water_ratio": 1.4, "fill_mass_g": m, "speed_mm_s": v} for m in masses for v in speeds])
    seeds = list(range(1, a.seeds + 1))
    work = Path(a.work)
    runner = TaskRunner(work / "simulations", workers=a.workers, log=lambda *x: None)
    out = {"command": "python benchmarks/faithfulness_molding.py " + " ".join(sys.argv[1:] if argv is None else argv),
           "speed [mm/s]": speeds, "masses [g]": masses, "seeds": seeds, "dt [tau]": engine.dt,
           "stress_unit [kPa per epsilon/sigma^3]": scale.stress_kpa}
    got = {}
    for name, quick in (("quick", True), ("full", False)):
        t = time.perf_counter()
        rows, _ = simulate_molding(model, scale, cond, seeds, work / name, engine, lambda *x: None, quick=quick,
                                   runner=runner)
        got[name] = pd.DataFrame(rows)
        out[f"{name}_wall_s"] = time.perf_counter() - t
        out[f"{name}_runs"] = len(cond) * len(seeds)
    table = compare_sizes(got["quick"], got["full"])
    out["rows"] = table.to_dict(orient="records")
    out["wall_s"] = time.perf_counter() - t0
    print(table.round(4).to_string(index=False))
    print(f"quick {out['quick_wall_s']:.0f} s for {out['quick_runs']} runs, full {out['full_wall_s']:.0f} s for "
          f"{out['full_runs']} runs (walls, {a.workers if a.workers is not None else 'one per core'} workers)")
    write_json(a.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
