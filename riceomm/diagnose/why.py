"""Where the model fails and against what: the null distribution of the misfit by simulation, and the
standardized residuals against every controlled variable (the clue a scientist reads).

Null distribution (``null_draws``): the model is taken as the truth. For every row the measurement is
drawn from N(ybar, s_m^2/n_m), and the model's n_y replicates from N(ybar, s_y^2) (their sd then
estimated from those n_y draws, as the comparison does), and the z-scores are computed with the
very function the comparison uses (riceomm.compare.core.standardized_residual); B such sets give
the distribution of sum z^2 that the alarm compares with. It carries what the textbook chi^2 does
not: replicate sds estimated from few seeds, and rounding-only measurement sds. A curve is drawn
whole: n_y replicate curves from its fitted covariance (and the specimens, where the measurement
gave them), the covariance estimated again from the draws as the comparison estimates it, and the
whitened residual's squares summed.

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
from scipy.linalg import solve_triangular

from ..compare.core import CONDITION_COLUMNS, residual_variance, standardized_residual
from ..compare.noise import CurveBlock, kernel_covariance, pooled_covariances

UNITS = {"water_ratio": "1", "fill_mass_g": "g", "speed_mm_s": "mm/s", "preload_mN": "mN", "strain": "1"}
#: Draws of a curve's null (each re-estimates its covariance: slower than a single row's).
CURVE_DRAWS = 1000


def scored_rows(residuals: pd.DataFrame) -> pd.DataFrame:
    """The rows that score the model: role 'test' (all rows without a role column), z known."""
    r = residuals[residuals["role"] == "test"] if "role" in residuals else residuals
    return r.dropna(subset=["z"])


def _curve_draws(blocks: list, draws: int, rng, vectors: list) -> list:
    """Curves with the model as the truth, drawn together (curves that share a relative scatter are
    estimated together, as the comparison estimates them): per block, whitened residuals (draws, p)
    and its raw vectors (``vectors[i]``: a list of (p,)) whitened by the same draw's estimate."""
    def chol(c):
        return np.linalg.cholesky(c + 1e-12 * max(np.trace(c), 1e-300) * np.eye(len(c)))

    ly = [chol(b.cov_sim) if b.n_sim > 1 else None for b in blocks]
    lm = [chol(b.cov_meas) for b in blocks]
    out = [(np.empty((draws, len(b.strain))), [np.empty((draws, len(b.strain))) for _ in v])
           for b, v in zip(blocks, vectors)]

    def estimate(xs, members, pooled, level):
        if pooled and len(members) >= 2:
            return pooled_covariances([xs[i] for i in members], blocks[members[0]].strain,
                                      [level[i] for i in members])[0]
        return [kernel_covariance(xs[i], blocks[i].strain)[0] for i in members]

    # the truth's curve (the model's mean; the pooled estimate is relative, so the level matters)
    mu = [b.level for b in blocks]
    for d in range(draws):
        ys = [m + rng.normal(size=(b.n_sim, len(b.strain))) @ l.T if l is not None else None
              for b, l, m in zip(blocks, ly, mu)]
        xs = [m + rng.normal(size=(int(round(b.n_meas)), len(b.strain))) @ l.T if b.specimens else None
              for b, l, m in zip(blocks, lm, mu)]
        level = [y.mean(axis=0) if y is not None else m for y, m in zip(ys, mu)]  # the model's curve, as compared
        cov_y = [b.cov_sim for b in blocks]
        cov_m = [b.cov_meas for b in blocks]
        sim_members = [i for i, y in enumerate(ys) if y is not None]
        meas_members = [i for i, x in enumerate(xs) if x is not None]
        for i, c in zip(sim_members, estimate(ys, sim_members, all(blocks[i].pool_sim >= 0 for i in sim_members), level)):
            cov_y[i] = c
        for i, c in zip(meas_members, estimate(xs, meas_members,
                                               all(blocks[i].pool_meas >= 0 for i in meas_members), level)):
            cov_m[i] = c
        for i, b in enumerate(blocks):
            ybar = ys[i].mean(axis=0) if ys[i] is not None else mu[i]
            mbar = xs[i].mean(axis=0) if xs[i] is not None else mu[i] + lm[i] @ rng.normal(size=len(b.strain))
            c = CurveBlock(b.keys, b.strain, cov_y[i], b.n_sim, cov_m[i], b.n_meas, b.specimens).cholesky()
            out[i][0][d] = solve_triangular(c, ybar - mbar, lower=True)
            for o, v in zip(out[i][1], vectors[i]):  # a vector the moved model lacks a point of: NaN whole
                o[d] = solve_triangular(c, v, lower=True) if np.all(np.isfinite(v)) else np.nan
    return out


def null_draws(residuals: pd.DataFrame, draws: int = 4000, seed: int = 0, noise=None, vectors=None) -> dict:
    """The model as the truth (see module doc), ``draws`` times over the test rows of ``residuals``:
    ``chi2`` (draws,) the figure of merit (sum zw^2); ``w`` (draws, rows) the whitened residuals the
    score test uses; ``v`` {name: (draws, rows)}: each raw vector of ``vectors`` {name: (rows,) in the
    rows' units} whitened by the same draw's noise estimate. ``noise``: the comparison's noise model
    (its curves drawn whole; curve draws are capped at :data:`CURVE_DRAWS` and repeated)."""
    r = scored_rows(residuals).reset_index(drop=True)
    vectors = {k: np.asarray(v, dtype=float) for k, v in (vectors or {}).items()}
    rng = np.random.default_rng(seed)
    chi2, w = np.zeros(draws), np.full((draws, len(r)), np.nan)
    v = {k: np.full((draws, len(r)), np.nan) for k in vectors}
    where = {k: i for i, k in enumerate(r["row"])}
    in_curve = np.zeros(len(r), dtype=bool)
    groups = {}  # curves drawn together: one observable at one strain grid
    for block in (noise.curves if noise is not None else []):
        idx = [where.get(k) for k in block.keys]
        if any(i is None for i in idx) or not np.all(np.isfinite(block.cov)):
            continue
        groups.setdefault((block.observable, tuple(np.round(block.strain, 9))), []).append((block, idx))
    for members in groups.values():
        drawn = _curve_draws([b for b, _ in members], min(draws, CURVE_DRAWS), rng,
                             [[x[idx] for x in vectors.values()] for _, idx in members])
        for (_, idx), (bw, bv) in zip(members, drawn):
            w[:, idx] = np.resize(bw, (draws, len(idx)))
            for k, x in zip(vectors, bv):
                v[k][:, idx] = np.resize(x, (draws, len(idx)))
            chi2 += (w[:, idx] ** 2).sum(axis=1)
            in_curve[idx] = True
    single = np.flatnonzero(~in_curve)
    if len(single):
        q = r.iloc[single]
        ybar = q["simulated"].to_numpy(float)
        sm, nm = q["sd"].to_numpy(float), q["n"].to_numpy(float)
        sy, ny = q["sim_sd"].to_numpy(float), q["n_sim"].to_numpy(float).astype(int)
        meas = ybar + rng.normal(size=(draws, len(q))) * sm / np.sqrt(nm)  # (draws, rows)
        sim_mean, sim_sd = np.empty((draws, len(q))), np.zeros((draws, len(q)))
        for i, (mu, s, n) in enumerate(zip(ybar, sy, ny)):  # every draw of a row at once
            x = mu + s * rng.normal(size=(draws, max(n, 1)))
            sim_mean[:, i] = x.mean(axis=1)
            if n > 1:
                sim_sd[:, i] = x.std(axis=1, ddof=1)
        z = standardized_residual(meas, sm, nm, sim_mean, sim_sd, ny)
        chi2 += np.nansum(z ** 2, axis=1)
        se = np.sqrt(sm ** 2 / nm + np.where(ny > 1, sim_sd ** 2 / np.maximum(ny, 1), 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            w[:, single] = (sim_mean - meas) / se
            for k, x in vectors.items():
                v[k][:, single] = x[single] / se
    return {"chi2": chi2, "w": w, "v": v, "rows": r}


def _null_score(jw: np.ndarray, w: np.ndarray):
    """Per null draw, the score g = J_w . w and information H = J_w . J_w (draws,) over the finite rows."""
    ok = np.isfinite(jw) & np.isfinite(w)
    return np.where(ok, jw * w, 0.0).sum(axis=1), np.where(ok, jw ** 2, 0.0).sum(axis=1)


def max_score_null(null: dict, names=None, two_sided: bool = False) -> np.ndarray:
    """(draws,) the largest LM statistic over the vectors ``names`` of ``null['v']`` (default all; their
    raw sensitivities whitened per draw) under the null: the max-statistic (Westfall-Young) reference
    that corrects the ranking for the number of candidates and for the noise estimated from few
    replicates. One-sided (a candidate's strength is >= 0) unless ``two_sided`` (misfit shapes)."""
    best = np.zeros(len(null["chi2"]))
    for name in (null["v"] if names is None else names):
        g, h = _null_score(null["v"][name], null["w"])
        with np.errstate(divide="ignore", invalid="ignore"):
            lm = np.where(((g < 0) | two_sided) & (h > 0), g * g / h, 0.0)
        best = np.maximum(best, lm)
    return best


def min_p_null(observed: dict, null_stats: dict) -> dict:
    """Several tests of one data set combined by their smallest p-value, calibrated on the same null
    draws (so correlated tests are not over-corrected, as Bonferroni would). ``observed`` {test:
    statistic}, ``null_stats`` {test: (draws,) its null values}, larger = more misfit. Returns
    {"p": {test: p}, "p_min": the smallest, "p_joint": P(min p <= observed min | null)}; a null draw's
    own p is taken against the other draws."""
    b = len(next(iter(null_stats.values())))
    ps, per_draw = {}, []
    for k, x in null_stats.items():
        srt = np.sort(np.asarray(x, dtype=float))
        ps[k] = float((1 + b - np.searchsorted(srt, observed[k], side="left")) / (1 + b))
        per_draw.append((b - np.searchsorted(srt, x, side="left")) / b)
    smallest = np.min(per_draw, axis=0)
    p_min = min(ps.values())
    return {"p": ps, "p_min": p_min, "p_joint": float((1 + np.sum(smallest <= p_min)) / (1 + b))}


def null_strength_sd(null: dict, name: str) -> float:
    """Sd of the linearised strength estimate -g/H of candidate ``name`` over the simulated null (a
    parametric bootstrap: every draw's noise re-estimated, as the comparison estimates it). With noise
    estimated from few replicates or specimens it exceeds 1/sqrt(H), which treats the estimated
    covariance as exact. NaN if the candidate has no finite draws."""
    g, h = _null_score(null["v"][name], null["w"])
    s = -g[h > 0] / h[h > 0]
    return float(np.std(s)) if len(s) > 1 else float("nan")


def alarm_from_null(residuals: pd.DataFrame, alpha: float = 0.01, draws: int = 4000, seed: int = 0,
                    noise=None, null: dict | None = None) -> dict:
    """The alarm against the simulated null: observed sum zw^2, the null's 1 - alpha quantile, p-value."""
    r = scored_rows(residuals)
    col = "zw" if "zw" in r else "z"
    chi2 = float((r[col] ** 2).sum())
    null_chi = (null or null_draws(residuals, draws, seed, noise))["chi2"]
    p = float((1 + np.sum(null_chi >= chi2)) / (1 + len(null_chi)))
    return {"chi2": chi2, "dof": int(len(r)), "null_quantile": float(np.quantile(null_chi, 1 - alpha)),
            "p_value_simulated": p, "alarm": bool(p < alpha), "draws": len(null_chi),
            "null": "simulated: the model as the truth, measurement and replicate noise drawn, z as compare computes "
                    "it (riceomm/diagnose/why.py)"}


def residual_trends(residuals: pd.DataFrame) -> pd.DataFrame:
    """Slope of z against each controlled variable, per observable (rows with >= 3 distinct values)."""
    r = scored_rows(residuals)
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

    r = scored_rows(residuals)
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


def parameter_drift(base: pd.DataFrame, moved: dict, steps: dict, units: dict,
                    noise=None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The drift check: each base parameter refitted per condition group.

    ``moved`` {parameter: residual table of the model with the parameter moved by ``steps[parameter]``
    [its unit, ``units``]}. For every controlled variable with >= 3 values among the test rows, the
    rows are grouped by its value and the parameter's shift that best fits each group alone is
    estimated (linearised least squares). Grouped by a condition that keeps curves whole (water
    ratio, fill mass, speed, preload), residuals and sensitivities are taken in the whitened
    coordinates of the base's ``noise`` model (a curve's correlation used); grouped by strain (one
    point of each curve per group) row by row with each row's marginal variance. A parameter whose
    fitted shift trends with a condition is absorbing a missing effect that depends on it.

    Returns (groups, trends): ``groups`` one row per parameter, variable and value with the fitted
    shift and its sd [parameter unit]; ``trends`` one row per parameter and variable: the weighted
    slope of shift on the variable [parameter unit per variable unit], its sd, z and p-value, and the
    chi^2/dof of the groups about a constant (a drift that is not linear shows there)."""
    r = scored_rows(base)
    var = residual_variance(r).to_numpy(float)
    res = (r["simulated"] - r["measured"]).to_numpy(float)
    keys = list(r["row"])
    groups, trends = [], []
    for par, m in moved.items():
        jm = dict(zip(m["row"], m["simulated"]))
        moved_sim = np.array([jm.get(k, np.nan) for k in keys])
        jac = (moved_sim - r["simulated"].to_numpy(float)) / steps[par]
        if noise is not None:  # whitened: unit variance, curves decorrelated
            white_r = noise.whiten(keys, res)
            white = (white_r, (noise.whiten(keys, moved_sim - r["measured"].to_numpy(float)) - white_r) / steps[par],
                     np.ones(len(keys)))
        else:
            white = (res, jac, var)
        for c in CONDITION_COLUMNS:
            e, jc, vc = (res, jac, var) if c == "strain" else white
            ok = np.isfinite(jc) & np.isfinite(e) & (vc > 0)
            x = r[c].astype(float).to_numpy()
            use = ok & np.isfinite(x)
            values = np.unique(np.round(x[use], 9))
            if len(values) < 3:
                continue
            rows = []
            for v in values:
                g = use & np.isclose(x, v)
                w = 1.0 / vc[g]
                h = float((w * jc[g] ** 2).sum())
                if h <= 0:
                    continue
                shift = -float((w * jc[g] * e[g]).sum()) / h
                rows.append({"parameter": par, "unit": units[par], "variable": c, "variable_unit": UNITS[c],
                             "value": float(v), "shift": shift, "shift_sd": float(1 / np.sqrt(h)),
                             "n_rows": int(g.sum())})
            groups += rows
            if len(rows) < 3:
                continue
            xs = np.array([q["value"] for q in rows])
            ys = np.array([q["shift"] for q in rows])
            wt = 1.0 / np.array([q["shift_sd"] for q in rows]) ** 2
            xm = (wt * xs).sum() / wt.sum()
            sxx = (wt * (xs - xm) ** 2).sum()
            slope = float((wt * (xs - xm) * (ys - (wt * ys).sum() / wt.sum())).sum() / sxx)
            sd = float(1 / np.sqrt(sxx))
            mean = (wt * ys).sum() / wt.sum()
            trends.append({"parameter": par, "unit": units[par], "variable": c, "variable_unit": UNITS[c],
                           "n_groups": len(rows), "slope": slope, "slope_sd": sd, "z": slope / sd,
                           "p_value": float(2 * stats.norm.sf(abs(slope / sd))),
                           "chi2_per_dof_about_constant": float((wt * (ys - mean) ** 2).sum() / (len(rows) - 1))})
    cols_g = ["parameter", "unit", "variable", "variable_unit", "value", "shift", "shift_sd", "n_rows"]
    cols_t = ["parameter", "unit", "variable", "variable_unit", "n_groups", "slope", "slope_sd", "z", "p_value",
              "chi2_per_dof_about_constant"]
    return pd.DataFrame(groups, columns=cols_g), pd.DataFrame(trends, columns=cols_t)
