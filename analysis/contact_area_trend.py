"""The paper's Fig. 5 trend on moulded balls: contact area per grain pair and per grain vs fill mass
and water ratio, from a moulding sweep (``python -m riceomm sweep results DIR --format csv``).

    python analysis/contact_area_trend.py RESULTS.csv --out benchmarks/results/contact-area-2026-12-17/trend

Writes OUT_summary.csv (mean +- sd over seeds per condition), OUT_trend.csv (least-squares slope of
each run's value on fill mass [g] and on water ratio [1], both in one fit, with its sd and p-value)
and OUT.png. The areas are also given in sigma^2 (``*_sigma2``): the mm^2 values carry the grain's
size, which Table 1 makes grow with the water ratio.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from riceomm.model.grain import GrainSpec
from riceomm.physical import sigma_mm_for

OBSERVABLES = {"contact_area_per_pair": "mm^2", "contact_area_per_grain": "mm^2",
               "contact_area_per_pair_sigma2": "sigma^2", "contact_area_per_grain_sigma2": "sigma^2",
               "coordination_number": "1", "void_fraction": "1"}


def in_sigma2(df: pd.DataFrame) -> pd.DataFrame:
    """The contact-area rows again in sigma^2 (each run's mm^2 / sigma_mm^2 of its grain: water ratio
    and beads per grain), as ``*_sigma2`` observables: what is left once the grain's size is divided out."""
    rows = df[df["observable"].isin(["contact_area_per_pair", "contact_area_per_grain"])].copy()
    n_beads = rows["n_beads"] if "n_beads" in rows else pd.Series(125, index=rows.index)
    sig = [sigma_mm_for(GrainSpec(water_ratio=float(w), n_beads=int(n))) for w, n in zip(rows["water_ratio"], n_beads)]
    rows["value"] = rows["value"] / np.square(sig)
    rows["observable"] = rows["observable"] + "_sigma2"
    rows["unit"] = "sigma^2"
    return pd.concat([df, rows], ignore_index=True)


def trend(df: pd.DataFrame) -> pd.DataFrame:
    """Per observable: value ~ c + a fill_mass_g + b water_ratio over the runs; slopes, sd, p."""
    rows = []
    for obs, unit in OBSERVABLES.items():
        d = df[df["observable"] == obs]
        X = np.column_stack([np.ones(len(d)), d["fill_mass_g"], d["water_ratio"]])
        y = d["value"].to_numpy(float)
        coef, *_ = np.linalg.lstsq(X, y, rcond=None)
        dof = len(y) - 3
        s2 = float(((y - X @ coef) ** 2).sum() / dof)
        sd = np.sqrt(np.diag(s2 * np.linalg.inv(X.T @ X)))
        for k, var, u in ((1, "fill_mass_g", "g"), (2, "water_ratio", "1")):
            t = coef[k] / sd[k]
            rows.append({"observable": obs, "variable": var, "slope": coef[k], "slope_sd": sd[k],
                         "slope_unit": f"{unit}/{u}", "p_value": float(2 * stats.t.sf(abs(t), dof)),
                         "n_runs": len(y)})
    return pd.DataFrame(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", help="CSV of `python -m riceomm sweep results DIR --format csv`")
    ap.add_argument("--out", required=True, help="output prefix")
    a = ap.parse_args(argv)
    if not Path(a.results).is_file():
        raise SystemExit(f"{a.results}: no such file")
    df = pd.read_csv(a.results)
    missing = {"observable", "value", "fill_mass_g", "water_ratio", "seed"} - set(df.columns)
    if missing:
        raise SystemExit(f"{a.results}: no column(s) {sorted(missing)} (a moulding sweep over fill mass and water ratio?)")
    df = in_sigma2(df)
    df = df[df["observable"].isin(OBSERVABLES)]
    summary = (df.groupby(["observable", "water_ratio", "fill_mass_g"])["value"].agg(["mean", "std", "count"])
               .reset_index().rename(columns={"mean": "mean", "std": "sd", "count": "n_seeds"}))
    summary["unit"] = summary["observable"].map(OBSERVABLES)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    summary.to_csv(f"{out}_summary.csv", index=False)
    tr = trend(df)
    tr.to_csv(f"{out}_trend.csv", index=False)
    print(tr.to_string(index=False))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for ax, obs in zip(axes, ("contact_area_per_pair", "contact_area_per_grain")):
        s = summary[summary["observable"] == obs]
        for wr, g in s.groupby("water_ratio"):
            ax.errorbar(g["fill_mass_g"], g["mean"], yerr=g["sd"], marker="o", capsize=3, label=f"W/R {wr:g}")
        ax.set_xlabel("fill mass [g]")
        ax.set_ylabel(f"{obs.replace('_', ' ')} [mm²]")
        ax.legend(fontsize=8, title="mean ± sd over seeds", title_fontsize=7)
    fig.suptitle("Contact area after moulding (cf. the paper's Fig. 5): quick scale, 8 grains", fontsize=10)
    fig.tight_layout()
    fig.savefig(f"{out}.png", dpi=120)
    print(f"wrote {out}_summary.csv, {out}_trend.csv, {out}.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
