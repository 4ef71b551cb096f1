"""Stress-strain, coordination number and wall-clock progress of full-size paper runs side by side.

    python benchmarks/plot_paper_runs.py OUT.png RUN_DIR [RUN_DIR ...]

Each RUN_DIR is a ``run_compression`` folder (e.g. from ``python -m riceomm bench --paper-run``);
the legend gives its time step. Also prints, per run, the stress at a few strains (JSON).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    argv = sys.argv[1:] if argv is None else argv
    if len(argv) < 2:
        print(__doc__, file=sys.stderr)
        return 2
    out, dirs = Path(argv[0]), [Path(d) for d in argv[1:]]
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    summary = {}
    for d in dirs:
        df = pd.read_csv(d / "frames.csv")
        cfg = json.loads((d / "run.json").read_text())["config"]
        dt = cfg["engine"].get("dt", 0.001)
        label = f"{d.name} (dt {dt} tau)"
        ax[0].plot(df["strain"], df["stress_zz [epsilon/sigma^3]"], label=label)
        ax[1].plot(df["strain"], df["coordination_number"], label=label)
        summary[d.name] = {"dt_tau": dt, "stress_zz [epsilon/sigma^3] at strain": {
            f"{e:.1f}": float(np.interp(e, df["strain"], df["stress_zz [epsilon/sigma^3]"]))
            for e in (0.2, 0.4, 0.5, 0.6, 0.7, 0.8)},
            "coordination_number at 0.8": float(np.interp(0.8, df["strain"], df["coordination_number"]))}
    ax[0].set_ylabel("stress_zz [epsilon/sigma^3]")
    ax[1].set_ylabel("coordination number")
    for a in ax:
        a.set_xlabel("engineering strain")
        a.legend(fontsize=8)
    fig.suptitle("Simulation 1, K = 100, full size (27 grains, stacked to 54 at strain ~0.72), one seed each")
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
