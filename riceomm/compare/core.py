r"""Match simulated observables to measurements and score the difference.

For each observable and condition the measured mean :math:`m` (sd :math:`s_m`, n :math:`n_m`)
is compared with the simulated mean :math:`\bar y` over replicate seeds (sd :math:`s_y`, n
:math:`n_y`). The difference of two means has the standard error

.. math::

    se = \sqrt{s_m^2/n_m + s_y^2/n_y}, \qquad t = (\bar y - m) / se

with Welch-Satterthwaite degrees of freedom; ``z`` is the normal quantile of the same tail
probability (:math:`z = \Phi^{-1}(F_t(t))`), so that under "model = truth" z ~ N(0, 1) even
for n = 5 replicates. Values the paper prints without sd (sd below the last printed digit) get
the rounding uncertainty of the last digit, half a unit; ranges (low, high) become
mean = midpoint, sd = quarter width (the range read as +-2 sd), n = 1.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

CONDITION_COLUMNS = ["water_ratio", "fill_mass_g", "speed_mm_s", "preload_mN"]
FLAG_Z = 2.0


def standardized_residual(meas_mean, meas_sd, meas_n, sim_mean, sim_sd, sim_n):
    """z-score(s) of simulated vs measured means (see module docstring); arrays broadcast."""
    mm, ms, mn = (np.asarray(x, dtype=float) for x in (meas_mean, meas_sd, meas_n))
    ym, ys, yn = (np.asarray(x, dtype=float) for x in (sim_mean, sim_sd, sim_n))
    ys = np.where(yn > 1, ys, 0.0)
    vm, vy = ms**2 / mn, ys**2 / yn
    se = np.sqrt(vm + vy)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (ym - mm) / se
        df = (vm + vy) ** 2 / (np.where(mn > 1, vm**2 / (mn - 1), 0) + np.where(yn > 1, vy**2 / (yn - 1), 0))
    df = np.where(np.isfinite(df), df, np.inf)
    p = np.where(np.isinf(df), stats.norm.cdf(t), stats.t.cdf(t, np.where(np.isinf(df), 1, df)))
    z = stats.norm.ppf(np.clip(p, 1e-300, 1 - 1e-16))
    return np.where(se > 0, z, np.nan)


def measured_table(measurements: pd.DataFrame) -> pd.DataFrame:
    """One row per observable and condition: mean, sd, n used for scoring (ranges folded in)."""
    m = measurements.copy()
    stat = m["statistic"] if "statistic" in m else pd.Series("mean", index=m.index)
    rows = []
    plain = m[~stat.isin(["range_low", "range_high"])].copy()
    dec = plain["decimals"] if "decimals" in plain else pd.Series(np.nan, index=plain.index)
    rounding = 0.5 * 10.0 ** (-dec.astype(float))
    plain["sd_used"] = plain["sd"].where(plain["sd"].notna(), rounding)
    plain["n_used"] = plain["n"].fillna(1)
    plain["sd_note"] = np.where(plain["sd"].notna(), "", "sd below last printed digit: half a unit used")
    rows.append(plain)
    ranges = m[stat.isin(["range_low", "range_high"])]
    for obs, g in ranges.groupby(ranges["observable"].str.replace(r"_(low|high)$", "", regex=True)):
        lo = float(g[g["statistic"] == "range_low"]["mean"].iloc[0])
        hi = float(g[g["statistic"] == "range_high"]["mean"].iloc[0])
        r = g.iloc[0].copy()
        r["observable"], r["mean"] = obs, 0.5 * (lo + hi)
        r["sd_used"], r["n_used"], r["sd_note"] = 0.25 * (hi - lo), 1, f"range {lo}-{hi} read as +-2 sd"
        rows.append(pd.DataFrame([r]))
    out = pd.concat(rows, ignore_index=True)
    for c in CONDITION_COLUMNS:
        if c not in out:
            out[c] = np.nan
    return out


def _key(df):
    return df[CONDITION_COLUMNS].astype(float).fillna(-1.0).round(6).apply(tuple, axis=1)


def compare(measurements: pd.DataFrame, simulated: pd.DataFrame) -> pd.DataFrame:
    """Residual table.

    simulated : long DataFrame with ``observable``, condition columns, ``value`` (one row per
        replicate seed) in the same unit as the measurement.
    Returns columns ``observable, table, condition, <conditions>, measured, sd, n, simulated, sim_sd,
    n_sim, unit, z, flag`` (flag = |z| > 2), one row per matched observable and condition.
    """
    meas = measured_table(measurements)
    sim = simulated.copy()
    for c in CONDITION_COLUMNS:
        if c not in sim:
            sim[c] = np.nan
    sim["_k"] = _key(sim)
    agg = sim.groupby(["observable", "_k"])["value"].agg(["mean", "std", "count"]).reset_index()
    meas["_k"] = _key(meas)
    j = meas.merge(agg, on=["observable", "_k"], how="inner")
    z = standardized_residual(j["mean_x"], j["sd_used"], j["n_used"], j["mean_y"], j["std"].fillna(0), j["count"])
    out = pd.DataFrame({
        "observable": j["observable"], "table": j["table"] if "table" in j else "",
        "condition": j.apply(_condition_label, axis=1),
        **{c: j[c] for c in CONDITION_COLUMNS},
        "measured": j["mean_x"], "sd": j["sd_used"], "n": j["n_used"],
        "simulated": j["mean_y"], "sim_sd": j["std"].fillna(0.0), "n_sim": j["count"],
        "unit": j["unit"], "z": z,
    })
    out["flag"] = out["z"].abs() > FLAG_Z
    return out.reset_index(drop=True)


def _condition_label(r) -> str:
    parts = []
    for c, u in (("water_ratio", "W/R"), ("fill_mass_g", "g"), ("speed_mm_s", "mm/s"), ("preload_mN", "mN")):
        v = r.get(c)
        if v is not None and not pd.isna(v):
            parts.append(f"W/R {v:g}" if c == "water_ratio" else f"{v:g} {u}")
    return ", ".join(parts) or "-"


def summarize(residuals: pd.DataFrame) -> dict:
    """Figure of merit: chi^2 per degree of freedom (sum z^2 / N), overall and per observable."""
    r = residuals.dropna(subset=["z"])
    per = {obs: {"chi2_per_dof": float((g["z"] ** 2).mean()), "n": int(len(g)), "n_flagged": int(g["flag"].sum())}
           for obs, g in r.groupby("observable")}
    n = len(r)
    chi2 = float((r["z"] ** 2).sum())
    lo, hi = (stats.chi2.ppf([0.005, 0.995], n) / n).tolist() if n else (np.nan, np.nan)
    return {"chi2_per_dof": chi2 / n if n else float("nan"), "dof": n, "chi2_per_dof_99pct_range": [lo, hi],
            "n_flagged": int(r["flag"].sum()), "per_observable": per}
