"""Turn finished protocol runs into the paper's Figs. 8-11 (one panel each) and a summary table.

Usage: python analysis/paper_figures.py [RUNS_DIR] [--scale quick]
Reads RUNS_DIR/sim{1..4}[-SCALE]/frames_all.csv (written by `python -m riceomm protocol simN`),
writes RUNS_DIR/paper_figures[-SCALE].png and RUNS_DIR/paper_summary[-SCALE].csv with, per run,
the stress at strains 0.2/0.4 and the maximum strain reached (reduced units).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

STRESS = "stress_zz [epsilon/sigma^3]"
PANELS = {"sim1": "Fig. 8: K", "sim2": "Fig. 9: epsilon", "sim3": "Fig. 10: free volume", "sim4": "Fig. 11: rate"}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="?", default="runs")
    ap.add_argument("--scale", default="full")
    a = ap.parse_args(argv)
    root = Path(a.runs)
    suffix = "" if a.scale == "full" else f"-{a.scale}"
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.5), dpi=110)
    rows = []
    for ax, (sim, title) in zip(axes.ravel(), PANELS.items()):
        path = root / f"{sim}{suffix}" / "frames_all.csv"
        ax.set_title(title, fontsize=9)
        if not path.exists():
            ax.text(0.5, 0.5, f"{path} not found", ha="center", transform=ax.transAxes, fontsize=8)
            continue
        df = pd.read_csv(path)
        for run, d in df.groupby("run", sort=False):
            ax.plot(d["strain"], d[STRESS], lw=1.1, label=run)
            at = lambda s: float(np.interp(s, d["strain"], d[STRESS])) if d["strain"].max() >= s else np.nan
            rows.append({"protocol": sim, "run": run, "stress_at_0.2 [epsilon/sigma^3]": at(0.2),
                         "stress_at_0.4 [epsilon/sigma^3]": at(0.4), "max_strain": d["strain"].max()})
        ax.set_xlabel("strain")
        ax.set_ylabel(r"$\sigma_{zz}$ [$\epsilon/\sigma^3$]")
        ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(root / f"paper_figures{suffix}.png")
    pd.DataFrame(rows).to_csv(root / f"paper_summary{suffix}.csv", index=False)
    print(f"wrote {root / f'paper_figures{suffix}.png'} and {root / f'paper_summary{suffix}.csv'}")


if __name__ == "__main__":
    main()
