"""Equivalence of two sets of archived full-size runs (e.g. one time step against another).

    python benchmarks/archive_equivalence.py --reference R1.csv.gz,R2.csv.gz --variant V1.csv.gz,V2.csv.gz
        [--values 500,1000] [--max-strain 0.8] [--out OUT.json]

Archives are ``analysis/sweep_figure.py --archive`` files (frames of finished runs, a ``value``
and a ``seed`` column). Per swept value present in both sets, each run's stress_zz
[epsilon/sigma^3] and grain coordination number [1] are put on a strain grid (0.02 apart, up to
the shortest run's end and ``--max-strain``), and the mean curves compared with the equivalence
benchmark's rule (``benchmarks/equivalence.py``: RMS difference of the means within two standard
errors of the reference's seed-to-seed spread). Each seed is its own packing in both sets, so
the bound is the packing-to-packing spread. Prints a table and writes JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent))
from equivalence import compare  # noqa: E402

STRESS = "stress_zz [epsilon/sigma^3]"
OBSERVABLES = {"stress_zz [epsilon/sigma^3]": STRESS, "coordination_number [1]": "coordination_number"}


def load(paths: str) -> pd.DataFrame:
    files = [Path(p) for p in paths.split(",") if p]
    missing = [str(f) for f in files if not f.is_file()]
    if missing or not files:
        raise SystemExit(f"archive_equivalence.py: no such archive: {', '.join(missing) or paths!r}")
    return pd.concat([pd.read_csv(f) for f in files], ignore_index=True)


def on_grid(df: pd.DataFrame, column: str, grid: np.ndarray) -> np.ndarray:
    """(n_seeds, n_points) of ``column`` interpolated on ``grid`` [strain], one row per seed."""
    rows = []
    for _s, run in df.groupby("seed"):
        run = run.sort_values("strain")
        rows.append(np.interp(grid, run["strain"], run[column], right=np.nan))
    return np.array(rows)


def equivalence(ref: pd.DataFrame, var: pd.DataFrame, values=None, max_strain: float = 0.8) -> dict:
    out = {}
    common = sorted(set(ref["value"]) & set(var["value"]))
    for v in (common if values is None else values):
        r, w = ref[ref["value"] == v], var[var["value"] == v]
        if r.empty or w.empty:
            raise SystemExit(f"archive_equivalence.py: value {v} is not in both sets (common: {common})")
        if r["seed"].nunique() < 2:
            raise SystemExit(f"archive_equivalence.py: value {v}: the reference has {r['seed'].nunique()} seed(s); "
                             "its spread needs at least 2")
        end = min(max_strain, r.groupby("seed")["strain"].max().min(), w.groupby("seed")["strain"].max().min())
        grid = np.round(np.arange(0.0, end + 1e-9, 0.02), 4)
        res = {"strain_grid_end": float(end), "seeds_reference": sorted(int(s) for s in r["seed"].unique()),
               "seeds_variant": sorted(int(s) for s in w["seed"].unique())}
        for name, col in OBSERVABLES.items():
            c = compare(on_grid(r, col, grid), on_grid(w, col, grid))
            res[name] = {k: c[k] for k in ("rms_difference_of_means", "seed_noise_rms_std", "bound_2se", "ratio",
                                          "equivalent", "max_abs_difference")}
        res["equivalent"] = all(res[n]["equivalent"] for n in OBSERVABLES)
        out[f"{v:g}"] = res
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--reference", required=True, help="comma-separated archives (.csv.gz) of the reference")
    ap.add_argument("--variant", required=True, help="comma-separated archives (.csv.gz) of the variant")
    ap.add_argument("--values", default=None, help="swept values to compare (default: every one in both)")
    ap.add_argument("--max-strain", type=float, default=0.8)
    ap.add_argument("--out", default=None, help="JSON file")
    a = ap.parse_args(argv)
    try:
        values = None if a.values is None else [float(x) for x in a.values.split(",")]
    except ValueError:
        ap.error(f"--values {a.values!r}: give numbers joined by commas")
    res = equivalence(load(a.reference), load(a.variant), values, a.max_strain)
    for v, r in res.items():
        for name in OBSERVABLES:
            q = r[name]
            print(f"value {v}: {name}: RMS difference {q['rms_difference_of_means']:.4g}, bound {q['bound_2se']:.4g} "
                  f"(ratio {q['ratio']:.2f}) -> {'equivalent' if q['equivalent'] else 'NOT equivalent'}")
    if a.out:
        Path(a.out).write_text(json.dumps({"command": "python benchmarks/archive_equivalence.py " + " ".join(
            sys.argv[1:] if argv is None else argv), "results": res}, indent=1) + "\n")
        print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
