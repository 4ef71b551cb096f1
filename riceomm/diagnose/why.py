"""Where the model fails and against what: the null distribution of the misfit by simulation, and the
standardized residuals against every controlled variable (the clue a scientist reads).

Null distribution (``null_chi2``): the model is taken as the truth. For every row the measurement is
drawn from N(ybar, s_m^2/n_m), and the model's n_y replicates from N(ybar, s_y^2) (their sd then
estimated from those n_y draws, as the comparison does), and the z-scores are computed with the
very function the comparison uses (riceomm.compare.core.standardized_residual); B such sets give
the distribution of sum z^2 that the alarm compares with. It carries what the textbook chi^2 does
not: replicate sds estimated from few seeds, and rounding-only measurement sds.

Trends (``residual_trends``): for each observable and controlled variable (water ratio [1], fill
mass [g], speed [mm/s], preload [mN]) with at least three distinct values, the least-squares slope
of z on the variable, its t statistic and two-sided p-value; a significant slope says the missing
physics depends on that condition.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from ..compare.core import CONDITION_COLUMNS, standardized_residual

UNITS = {"water_ratio": "1", "fill_mass_g": "g", "speed_mm_s": "mm/s", "preload_mN": "mN"}


def null_chi2(residuals: pd.DataFrame, draws: int = 4000, seed: int = 0) -> np.ndarray:
    """``draws`` values of sum z^2 over the test rows with the model as the truth (see module doc)."""
    r = residuals[(residuals.get("role", "test") == "test")].dropna(subset=["z"])
    if r.empty:
        return np.zeros(draws)
    rng = np.random.default_rng(seed)
    ybar = r["simulated"].to_numpy(float)
    sm, nm = r["sd"].to_numpy(float), r["n"].to_numpy(float)
    sy, ny = r["sim_sd"].to_numpy(float), r["n_sim"].to_numpy(float).astype(int)
    meas = ybar + rng.normal(size=(draws, len(r))) * sm / np.sqrt(nm)  # (draws, rows)
    sim_mean, sim_sd = np.empty((draws, len(r))), np.zeros((draws, len(r)))
    for i, (mu, s, n) in enumerate(zip(ybar, sy, ny)):  # every draw of a row at once
        x = mu + s * rng.normal(size=(draws, max(n, 1)))
        sim_mean[:, i] = x.mean(axis=1)
        if n > 1:
            sim_sd[:, i] = x.std(axis=1, ddof=1)
    z = standardized_residual(meas, sm, nm, sim_mean, sim_sd, ny)
    return np.nansum(z ** 2, axis=1)


def alarm_from_null(residuals: pd.DataFrame, alpha: float = 0.01, draws: int = 4000, seed: int = 0) -> dict:
    """The alarm against the simulated null: observed sum z^2, the null's 1 - alpha quantile, p-value."""
    r = residuals[(residuals.get("role", "test") == "test")].dropna(subset=["z"])
    chi2 = float((r["z"] ** 2).sum())
    null = null_chi2(residuals, draws, seed)
    p = float((1 + np.sum(null >= chi2)) / (1 + len(null)))
    return {"chi2": chi2, "dof": int(len(r)), "null_quantile": float(np.quantile(null, 1 - alpha)),
            "p_value_simulated": p, "alarm": bool(p < alpha), "draws": draws,
            "null": "simulated: the model as the truth, measurement and replicate noise drawn, z as compare computes "
                    "it (riceomm/diagnose/why.py)"}


def residual_trends(residuals: pd.DataFrame) -> pd.DataFrame:
    """Slope of z against each controlled variable, per observable (rows with >= 3 distinct values)."""
    r = residuals[(residuals.get("role", "test") == "test")].dropna(subset=["z"])
    rows = []
    for obs, g in r.groupby("observable"):
        for c in CONDITION_COLUMNS:
            x = g[c].astype(float)
            ok = x.notna()
            if x[ok].nunique() < 3:
                continue
            xs, zs = x[ok].to_numpy(), g.loc[ok, "z"].to_numpy(float)
            fit = stats.linregress(xs, zs)
            n = len(xs)
            t = fit.slope / fit.stderr if fit.stderr and np.isfinite(fit.stderr) and fit.stderr > 0 else np.nan
            rows.append({"observable": obs, "variable": c, "unit": UNITS[c], "n_rows": n,
                         "slope_z_per_unit": fit.slope, "t": t,
                         "p_value": float(2 * stats.t.sf(abs(t), n - 2)) if np.isfinite(t) and n > 2 else np.nan,
                         "mean_z": float(zs.mean())})
    return pd.DataFrame(rows, columns=["observable", "variable", "unit", "n_rows", "slope_z_per_unit", "t",
                                       "p_value", "mean_z"])


def plot_residuals(residuals: pd.DataFrame, path) -> Path | None:
    """z against every controlled variable that varies, one panel per variable, a colour per observable."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r = residuals[(residuals.get("role", "test") == "test")].dropna(subset=["z"])
    cols = [c for c in CONDITION_COLUMNS if r[c].astype(float).nunique() >= 2]
    if not cols:
        return None
    fig, axes = plt.subplots(1, len(cols), figsize=(3.6 * len(cols), 3.4), squeeze=False)
    for ax, c in zip(axes[0], cols):
        for obs, g in r.groupby("observable"):
            ok = g[c].notna()
            if ok.any():
                ax.plot(g.loc[ok, c].astype(float), g.loc[ok, "z"], "o", ms=4, label=obs)
        ax.axhspan(-2, 2, color="grey", alpha=0.15, lw=0)
        ax.axhline(0, color="grey", lw=0.8)
        ax.set_xlabel(f"{c} [{UNITS[c]}]")
        ax.set_ylabel("standardized residual z")
    axes[0][0].legend(fontsize=6)
    fig.suptitle("Where the model fails: z = (simulated - measured) / se against each condition (band: |z| < 2)",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
