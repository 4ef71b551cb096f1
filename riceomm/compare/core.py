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
mean = midpoint, sd = quarter width (the range read as +-2 sd), n = 1. Raw values of specimens
(rows with a ``specimen``) become mean, sd and n per point.

A curve (rows of a curve observable, one per strain) is scored as a whole: its residuals are
correlated, and :mod:`riceomm.compare.noise` whitens them (``zw``; ``z`` stays the marginal,
point-by-point value for plots). The figure of merit sums ``zw^2``: for single values the Welch
z, for a curve :math:`r^T \Sigma^{-1} r`.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

from ..measurements import CURVE_OBSERVABLES, MeasurementFileError
from .noise import CurveBlock, NoiseModel, kernel_covariance, pool_blocks

#: Conditions of a measurement (``strain``: the point of a curve) [1, g, mm/s, mN, 1].
CONDITION_COLUMNS = ["water_ratio", "fill_mass_g", "speed_mm_s", "preload_mN", "strain"]
#: The conditions that pick a curve (all but the strain along it).
CURVE_CONDITIONS = CONDITION_COLUMNS[:-1]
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


def _specimen_groups(m: pd.DataFrame):
    for c in CONDITION_COLUMNS:
        if c not in m:
            m[c] = np.nan
    spec = m["specimen"].fillna("").astype(str) if "specimen" in m else pd.Series("", index=m.index)
    return m[spec != ""], m[spec == ""]


def pool_specimens(measurements: pd.DataFrame) -> pd.DataFrame:
    """Rows of specimens (one value each) pooled into mean, sd and n per observable and condition."""
    raw, rest = _specimen_groups(measurements.copy())
    if raw.empty:
        return rest
    rows = []
    keys = ["observable", "dataset", *CONDITION_COLUMNS]
    for _, g in raw.groupby(keys, sort=False, dropna=False):
        r = g.iloc[0].copy()
        if len(g) < 2:
            raise MeasurementFileError(f"{r['dataset']}: {r['observable']} at {_condition_label(r)}: one specimen "
                                       f"({r['specimen']}) gives no spread; give at least two, or mean, sd and n")
        r["mean"], r["sd"], r["n"] = g["mean"].mean(), g["mean"].std(ddof=1), len(g)
        r["specimen"], r["statistic"], r["sd_reported"] = "", "mean", True
        rows.append(r)
    out = pd.concat([rest, pd.DataFrame(rows)], ignore_index=True)
    for c in ("table", "n", "decimals"):
        if c in out:
            out[c] = pd.to_numeric(out[c].astype(object).where(out[c].notna(), np.nan), errors="coerce")
    return out


def range_observable(observable: pd.Series) -> pd.Series:
    """The observable a range's two rows (``..._low``, ``..._high``) measure together."""
    return observable.str.replace(r"_(low|high)$", "", regex=True)


def measured_table(measurements: pd.DataFrame) -> pd.DataFrame:
    """One row per observable and condition: mean, sd, n used for scoring (ranges and specimens folded in)."""
    m = pool_specimens(measurements)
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
    for obs, g in ranges.groupby(range_observable(ranges["observable"])):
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


def residual_variance(res: pd.DataFrame, sim_factor: float = 1.0) -> pd.Series:
    """Variance [unit^2] of each row's residual: measured sd^2/n plus, with >= 2 seeds, simulated
    sd^2/n_sim (divided by ``sim_factor``: that many times the seeds; ``np.inf``: none of it)."""
    sim = np.where(res["n_sim"] > 1, res["sim_sd"] ** 2 / res["n_sim"], 0.0)
    return res["sd"] ** 2 / res["n"] + (0.0 if np.isinf(sim_factor) else sim / sim_factor)


def rows_of_curve(df: pd.DataFrame, first) -> pd.DataFrame:
    """The rows of ``df`` of the curve that the row ``first`` belongs to (its observable and every condition
    but the strain; empty conditions match empty cells)."""
    sel = df["observable"] == first["observable"]
    for c in CURVE_CONDITIONS:
        v = first[c]
        sel &= df[c].isna() if pd.isna(v) else np.isclose(df[c].astype(float), float(v), atol=1e-9)
    return df[sel]


#: Significant digits to which :func:`condition_key` compares a condition's values.
KEY_DIGITS = 9


def condition_key(df: pd.DataFrame, columns=CONDITION_COLUMNS, observable: bool = False) -> pd.Series:
    """(rows,) tuples naming each row's condition: the value of each of ``columns`` to :data:`KEY_DIGITS`
    significant digits, None where it is empty or the column is absent; with ``observable``, the
    observable first (a range's ``_low``/``_high`` rows folded: :func:`range_observable`). The one key by
    which measured and simulated rows, scored and unscored rows and probes are matched."""
    def value(v):
        return None if pd.isna(v) else float(f"{float(v):.{KEY_DIGITS}g}")

    parts = [[value(v) for v in df[c]] if c in df else [None] * len(df) for c in columns]  # lists keep None
    if observable:
        parts.insert(0, list(range_observable(df["observable"].astype(str))))
    return pd.Series(list(zip(*parts)) if parts else [()] * len(df), index=df.index, dtype=object)


def compare(measurements: pd.DataFrame, simulated: pd.DataFrame) -> pd.DataFrame:
    """The residual table of :func:`residual_table` (without its noise model)."""
    return residual_table(measurements, simulated)[0]


def distinct_measurements(measurements: pd.DataFrame) -> tuple[pd.DataFrame, list[dict]]:
    """The measurement rows with each measurement that is reported in more than one table kept once
    (its first row): rows of one dataset equal in observable, conditions, mean, sd and n (the paper's
    Tables 4 and 6 repeat the W/R 1.4 rows of Tables 3 and 5). Scored twice, such a row would count
    its evidence twice. Returns (rows, one dict per repeat: observable, condition, sources)."""
    keys = [c for c in ["dataset", "observable", *CONDITION_COLUMNS, "mean", "sd", "n"] if c in measurements]
    filled = measurements[keys].astype(object).where(measurements[keys].notna(), "<empty>")
    repeated = filled.duplicated(keep="first")
    out = []
    if repeated.any():
        group = filled.apply(tuple, axis=1)
        src = measurements["source"] if "source" in measurements else pd.Series("", index=measurements.index)
        for g in group[repeated].unique():
            rows = measurements[group == g]
            out.append({"observable": rows["observable"].iloc[0], "condition": _condition_label(rows.iloc[0]),
                        "sources": [str(x) for x in src[group == g]], "scored": "once"})
    return measurements[~repeated], out


def residual_table(measurements: pd.DataFrame, simulated: pd.DataFrame) -> tuple[pd.DataFrame, NoiseModel]:
    """Residual table and its noise model.

    simulated : long DataFrame with ``observable``, condition columns, ``value`` (one row per
        replicate seed, with its ``seed``) in the same unit as the measurement.
    Returns columns ``observable, table, condition, curve, <conditions>, measured, sd, n, simulated,
    sim_sd, n_sim, unit, z, zw, rw, flag``, one row per matched observable and condition: ``z`` the
    marginal standardized residual (flag = |z| > 2), ``zw`` the whitened one (= z off curves) whose
    squares sum to the chi^2, ``rw`` the whitened residual that the score test uses (r / se off
    curves), and the :class:`~riceomm.compare.noise.NoiseModel` that gives ``rw``.
    """
    meas = measured_table(measurements)
    sim = simulated.copy()
    for c in CONDITION_COLUMNS:
        if c not in sim:
            sim[c] = np.nan
    if "seed" not in sim:
        sim["seed"] = 0
    sim["_k"] = condition_key(sim)
    agg = sim.groupby(["observable", "_k"])["value"].agg(["mean", "std", "count"]).reset_index()
    meas["_k"] = condition_key(meas)
    j = meas.merge(agg, on=["observable", "_k"], how="inner")
    z = standardized_residual(j["mean_x"], j["sd_used"], j["n_used"], j["mean_y"], j["std"].fillna(0), j["count"])
    out = pd.DataFrame({
        "observable": j["observable"], "table": j["table"] if "table" in j else "",
        "condition": j.apply(_condition_label, axis=1), "curve": "",
        **{c: j[c] for c in CONDITION_COLUMNS},
        "measured": j["mean_x"], "sd": j["sd_used"], "n": j["n_used"],
        "simulated": j["mean_y"], "sim_sd": j["std"].fillna(0.0), "n_sim": j["count"],
        "unit": j["unit"], "z": z, "dataset": j["dataset"].fillna("") if "dataset" in j else "",
    }).reset_index(drop=True)
    out["n"] = out["n"].astype(float)
    # one key per row: observable, conditions, table and data set (the paper gives some observables twice)
    def text(col):  # NaN-safe (pandas' str dtype keeps NaN through astype(str))
        return out[col].astype(object).where(out[col].notna(), "").map(str)

    out["row"] = text("observable") + " | " + text("condition") + " | table " + text("table") + " | " + text("dataset")
    if out["row"].duplicated().any():
        out["row"] = out["row"] + " | #" + out.groupby("row").cumcount().astype(str)
    var = residual_variance(out)
    noise = NoiseModel(var=dict(zip(out["row"], var.astype(float))))
    raw, _ = _specimen_groups(measurements.copy())
    curves = []
    for idx in _curves(out):
        block = _curve_block(out.loc[idx], sim, raw)
        dead = np.diag(block.cov) <= 0
        if dead.any():  # no noise at a point (stress 0 at strain 0): not scored, the rest stays one curve
            out.loc[[i for i, d in zip(idx, dead) if d], "z"] = np.nan
            idx = [i for i, d in zip(idx, dead) if not d]
            if not idx:
                continue
            block = _curve_block(out.loc[idx], sim, raw)
        curves.append((idx, block))
    noise.curves = [b for _, b in curves]
    pool_blocks(noise.curves)
    several = out["dataset"].nunique() > 1
    for idx, block in curves:
        first = out.loc[idx[0]]
        out.loc[idx, "curve"] = f"{first['observable']} at {_condition_label(first, False)}" + \
            (f" ({first['dataset']})" if several else "")
        out.loc[idx, "z"] = (out.loc[idx, "simulated"] - out.loc[idx, "measured"]) / np.sqrt(np.diag(block.cov))
    out["rw"] = noise.whiten(list(out["row"]), out["simulated"] - out["measured"])
    out["zw"] = np.where(out["curve"] != "", out["rw"], out["z"])
    out["flag"] = out["z"].abs() > FLAG_Z
    return out, noise


def _curves(res: pd.DataFrame):
    """Row-index lists (strain increasing) of each curve in a residual table."""
    c = res[res["observable"].isin(CURVE_OBSERVABLES) & res["strain"].notna()]
    for _, g in c.groupby(["observable", "dataset", condition_key(c, CURVE_CONDITIONS)], sort=False):
        yield list(g.sort_values("strain").index)


def _replicates(rows: pd.DataFrame, by: str, strains) -> np.ndarray:
    """(replicates, strains) matrix of ``value``/``mean`` of ``rows`` (one column per strain, in
    ``strains`` order); replicates missing a strain are left out."""
    col = "value" if "value" in rows else "mean"
    keyed = rows.assign(_s=rows["strain"].astype(float).round(6))
    wide = keyed.pivot_table(index=by, columns="_s", values=col, aggfunc="mean")
    wide = wide.reindex(columns=np.round(np.asarray(strains, dtype=float), 6))
    return wide.dropna().to_numpy(float)


def _curve_block(rows: pd.DataFrame, sim: pd.DataFrame, raw: pd.DataFrame) -> CurveBlock:
    """Covariance pieces of one curve of the residual table (rows in strain order)."""
    first = rows.iloc[0]
    strains = rows["strain"].to_numpy(float)

    ys = _replicates(rows_of_curve(sim, first), "seed", strains)
    cov_sim, l_sim = kernel_covariance(ys, strains)
    spec = rows_of_curve(raw, first) if len(raw) else raw
    if len(spec) and "dataset" in spec:
        spec = spec[spec["dataset"].fillna("") == first["dataset"]]
    if len(spec):
        xs = _replicates(spec, "specimen", strains)
        if len(xs) < 2:
            raise MeasurementFileError(f"{first['observable']} at {_condition_label(first, False)}: fewer than two "
                                       f"specimens give every strain of the curve; give each specimen at every strain")
        cov_meas, l_meas = kernel_covariance(xs, strains)
        n_meas, from_specimens = float(len(xs)), True
    else:
        xs = None
    if xs is None:  # mean and sd only: independent points, the mean's variance sd^2/n each
        cov_meas = np.diag(rows["sd"].to_numpy(float) ** 2 / rows["n"].to_numpy(float))
        l_meas, n_meas, from_specimens = float("nan"), 1.0, False
    return CurveBlock(keys=list(rows["row"]), observable=str(first["observable"]), strain=strains, cov_sim=cov_sim,
                      n_sim=len(ys), cov_meas=cov_meas, n_meas=n_meas, specimens=from_specimens,
                      length_sim=l_sim, length_meas=l_meas, x_sim=ys, x_meas=xs)


def _condition_label(r, with_strain: bool = True) -> str:
    parts = []
    for c, u in (("water_ratio", "W/R"), ("fill_mass_g", "g"), ("speed_mm_s", "mm/s"), ("preload_mN", "mN"),
                 ("strain", "strain")):
        v = r.get(c)
        if v is not None and not pd.isna(v) and (with_strain or c != "strain"):
            parts.append(f"W/R {v:g}" if c == "water_ratio" else (f"strain {v:g}" if c == "strain" else f"{v:g} {u}"))
    return ", ".join(parts) or "-"


def summarize(residuals: pd.DataFrame) -> dict:
    """Figure of merit: chi^2 per degree of freedom (sum zw^2 / N: curves whitened), overall and per observable."""
    col = "zw" if "zw" in residuals else "z"
    r = residuals.dropna(subset=[col])
    per = {obs: {"chi2_per_dof": float((g[col] ** 2).mean()), "n": int(len(g)), "n_flagged": int(g["flag"].sum())}
           for obs, g in r.groupby("observable")}
    n = len(r)
    chi2 = float((r[col] ** 2).sum())
    lo, hi = (stats.chi2.ppf([0.005, 0.995], n) / n).tolist() if n else (np.nan, np.nan)
    return {"chi2_per_dof": chi2 / n if n else float("nan"), "dof": n, "chi2_per_dof_99pct_range": [lo, hi],
            "n_flagged": int(r["flag"].sum()), "per_observable": per}
