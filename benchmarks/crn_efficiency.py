"""How much the common random numbers of a diagnosis cancel noise, per candidate and observable.

``python benchmarks/crn_efficiency.py DIAGNOSE_DIR [--json OUT.json]``

Reads ``DIAGNOSE_DIR/base/simulated.csv`` and every ``candidate-*/simulated.csv`` (one row per
observable, condition and replicate seed; seed 0 rows are seed-free and skipped). For each candidate
and observable, over the rows of one condition and seed in both: ``r``, the correlation of the
base's and the candidate's deviations from their condition means (same seed: the same packing and
thermal noise), and ``var_ratio`` = var(candidate - base) / (var(base) + var(candidate)), the share of
the noise the sensitivity J keeps (1: common random numbers cancel nothing, as independent seeds;
0: all of it cancels). Fewer seeds for the candidates than for the base keep the ranking only where
var_ratio is small: J's variance grows as var_ratio / seeds.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

CONDITIONS = ["water_ratio", "preload_mN", "fill_mass_g", "speed_mm_s"]


def replicate_rows(path: Path) -> pd.DataFrame:
    df = pd.read_csv(path)
    missing = {"observable", "value", "seed"} - set(df.columns)
    if missing:
        raise ValueError(f"{path}: columns {sorted(missing)} missing")
    df = df[df["seed"] > 0].copy()
    for c in CONDITIONS:
        df[c] = df[c].fillna(-1.0) if c in df else -1.0
    return df


def crn_table(base: pd.DataFrame, cand: pd.DataFrame) -> list[dict]:
    """Per observable: rows paired, r, var_ratio, within-condition sd of the base and of the difference."""
    keys = ["observable", *CONDITIONS]
    m = base.merge(cand, on=keys + ["seed"], suffixes=("_b", "_c"))
    out = []
    for obs, g in m.groupby("observable"):
        by = [g[c] for c in CONDITIONS]
        db = g["value_b"] - g.groupby(by)["value_b"].transform("mean")
        dc = g["value_c"] - g.groupby(by)["value_c"].transform("mean")
        diff = g["value_c"] - g["value_b"]
        dd = diff - diff.groupby(by).transform("mean")
        noise = db.var() + dc.var()
        row = {"observable": obs, "pairs": len(g), "sd_base_within": float(db.std()),
               "sd_diff_within": float(dd.std())}
        if len(g) < 3 or not noise > 0:
            row.update(r=None, var_ratio=None, note="no replicate spread")
        elif dc.std() == 0 or db.std() == 0:
            row.update(r=None, var_ratio=float(dd.var() / noise), note="one side without spread")
        else:
            row.update(r=float(np.corrcoef(db, dc)[0, 1]), var_ratio=float(dd.var() / noise))
        out.append(row)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path, help="a diagnose output folder (base/ and candidate-*/ inside)")
    ap.add_argument("--json", type=Path, default=None, help="write the table here too")
    args = ap.parse_args(argv)
    base_csv = args.folder / "base" / "simulated.csv"
    if not base_csv.is_file():
        ap.error(f"{base_csv} not found: not a diagnose output folder")
    cands = sorted(p for p in args.folder.glob("candidate-*/simulated.csv"))
    if not cands:
        ap.error(f"{args.folder}: no candidate-*/simulated.csv")
    try:
        base = replicate_rows(base_csv)
        rows = [{"candidate": p.parent.name.removeprefix("candidate-"), **r}
                for p in cands for r in crn_table(base, replicate_rows(p))]
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    df = pd.DataFrame(rows)
    print(df.to_string(index=False, float_format=lambda x: f"{x:.3g}", na_rep="-"))
    if args.json:
        args.json.write_text(json.dumps({"command": "python benchmarks/crn_efficiency.py " + " ".join(argv or sys.argv[1:]),
                                         "folder": str(args.folder), "rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
