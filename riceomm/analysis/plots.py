"""Figures: stress-strain curves of a sweep, in the manner of the paper's Figs. 8-11."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

STRESS = "stress_zz [epsilon/sigma^3]"


def plot_stress_strain(frames, path, title: str = "", legend_title: str = "", label_of=None):
    """Stress (compressive positive) vs engineering strain, one line per run.

    frames : pandas.DataFrame with columns ``run``, ``strain`` and ``stress_zz [epsilon/sigma^3]``.
    """
    fig, ax = plt.subplots(figsize=(6, 4.2), dpi=120)
    for run, df in frames.groupby("run", sort=False):
        ax.plot(df["strain"], df[STRESS], lw=1.4, label=label_of(run) if label_of else run)
    ax.set_xlabel("strain (engineering, compressive positive)")
    ax.set_ylabel(r"stress $\sigma_{zz}$ [$\epsilon/\sigma^3$]")
    ax.set_xlim(0, float(frames["strain"].max()) * 1.02)  # the axis fits the curves
    ax.axhline(0, color="0.6", lw=0.6)
    ax.set_title(title, fontsize=10)
    ax.legend(title=legend_title, fontsize=8, title_fontsize=8)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
