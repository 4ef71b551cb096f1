"""Figures of the comparison: simulated vs measured, residual map, stress-strain with the measured range."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402


def plot_sim_vs_measured(res: pd.DataFrame, path) -> Path:
    """One panel per observable: simulated mean +- sd against measured mean +- sd, with y = x."""
    obs = list(res["observable"].unique())
    n = len(obs)
    cols = min(3, n)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.8 * rows), dpi=110, squeeze=False)
    for ax, o in zip(axes.ravel(), obs):
        d = res[res["observable"] == o]
        fitted = (d["role"] == "calibration").to_numpy() if "role" in d else np.zeros(len(d), bool)
        if fitted.any():  # the calibration anchor is a fit, not a test: marked apart
            ax.errorbar(d["measured"][fitted], d["simulated"][fitted], xerr=d["sd"][fitted], yerr=d["sim_sd"][fitted],
                        fmt="*", ms=9, color="tab:green", label="fitted (calibration anchor)")
        d = d[~fitted]
        bad = d["flag"].to_numpy()
        ax.errorbar(d["measured"][~bad], d["simulated"][~bad], xerr=d["sd"][~bad], yerr=d["sim_sd"][~bad],
                    fmt="o", ms=4, color="tab:blue", label="|z| <= 2")
        ax.errorbar(d["measured"][bad], d["simulated"][bad], xerr=d["sd"][bad], yerr=d["sim_sd"][bad],
                    fmt="s", ms=4, color="tab:red", label="|z| > 2")
        a = res[res["observable"] == o]
        lo = np.nanmin(np.r_[a["measured"] - a["sd"], a["simulated"] - a["sim_sd"]])
        hi = np.nanmax(np.r_[a["measured"] + a["sd"], a["simulated"] + a["sim_sd"]])
        pad = 0.05 * (hi - lo if hi > lo else 1.0)
        ax.plot([lo - pad, hi + pad], [lo - pad, hi + pad], color="0.5", lw=0.8)
        unit = a["unit"].iloc[0]
        ax.set_xlabel(f"measured [{unit}]")
        ax.set_ylabel(f"simulated [{unit}]")
        ax.set_title(o, fontsize=9)
        ax.legend(fontsize=7)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def plot_residual_map(res: pd.DataFrame, observable: str, path) -> Path | None:
    """z over the paper's condition grid, fill mass x molding speed (Table 3's layout)."""
    d = res[(res["observable"] == observable) & res["fill_mass_g"].notna() & res["speed_mm_s"].notna()]
    if d.empty:
        return None
    grid = d.pivot_table(index="fill_mass_g", columns="speed_mm_s", values="z", aggfunc="mean")
    fig, ax = plt.subplots(figsize=(5.5, 4.2), dpi=110)
    lim = max(3.0, float(np.nanmax(np.abs(grid.to_numpy()))))
    im = ax.imshow(grid.to_numpy(), cmap="RdBu_r", vmin=-lim, vmax=lim, origin="lower", aspect="auto")
    ax.set_xticks(range(grid.shape[1]), [f"{v:g}" for v in grid.columns])
    ax.set_yticks(range(grid.shape[0]), [f"{v:g}" for v in grid.index])
    for (i, j), z in np.ndenumerate(grid.to_numpy()):
        if np.isfinite(z):
            ax.text(j, i, f"{z:+.1f}", ha="center", va="center", fontsize=8)
    ax.set_xlabel("molding speed [mm/s]")
    ax.set_ylabel("fill mass [g]")
    ax.set_title(f"{observable}: z = (sim - meas)/se", fontsize=9)
    fig.colorbar(im, ax=ax, label="z")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def plot_curve_with_range(frames: pd.DataFrame, strain_range, path, stress_col="stress [kPa]",
                          inflections=None) -> Path:
    """Stress-strain curves with the measured inflection-strain range shaded."""
    fig, ax = plt.subplots(figsize=(6, 4.2), dpi=110)
    ax.axvspan(*strain_range, color="tab:orange", alpha=0.2, label="measured inflection strain (range)")
    for run, df in frames.groupby("run", sort=False):
        ax.plot(df["strain"], df[stress_col], lw=1.2, label=f"simulated, {run}")
    if inflections is not None:
        for k, s in enumerate(inflections):
            ax.axvline(s, color="k", lw=0.6, ls=":", label="simulated inflection points" if k == 0 else None)
    ax.set_xlim(0, float(frames["strain"].max()) * 1.02 if len(frames) else 1.0)
    ax.set_xlabel("engineering strain [1]")
    ax.set_ylabel(stress_col)
    ax.set_title("Rice-ball compression: simulated curves and the measured inflection strain", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def plot_measured_curves(res: pd.DataFrame, path) -> Path | None:
    """Every measured curve of a residual table: the measured mean +- its standard error (sd/sqrt(n))
    and the simulated mean +- its standard error (sim_sd/sqrt(n_sim)) against the engineering
    strain, one panel per curve, with the curve's whitened chi^2. None when there is no curve."""
    if "curve" not in res or not (res["curve"] != "").any():
        return None
    curves = [c for c in res["curve"].unique() if c]
    cols = min(3, len(curves))
    rows = int(np.ceil(len(curves) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.4 * rows), dpi=110, squeeze=False)
    for ax, name in zip(axes.ravel(), curves):
        d = res[res["curve"] == name].sort_values("strain")
        unit = d["unit"].iloc[0]
        ax.errorbar(d["strain"], d["measured"], yerr=d["sd"] / np.sqrt(d["n"]), fmt="o", ms=4, capsize=2,
                    label="measured (mean +- se)")
        se = np.where(d["n_sim"] > 1, d["sim_sd"] / np.sqrt(d["n_sim"].clip(lower=1)), 0.0)
        ax.plot(d["strain"], d["simulated"], "-", color="tab:red", label="simulated mean")
        ax.fill_between(d["strain"], d["simulated"] - se, d["simulated"] + se, color="tab:red", alpha=0.2, lw=0)
        ax.set_title(f"{name}\nchi^2 {(d['zw'] ** 2).sum():.1f} over {len(d)} points", fontsize=8)
        ax.set_xlabel("engineering strain [1]")
        ax.set_ylabel(f"stress [{unit}]")
        ax.legend(fontsize=6)
    for ax in axes.ravel()[len(curves):]:
        ax.set_visible(False)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)
