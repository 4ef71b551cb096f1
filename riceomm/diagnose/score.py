r"""Score test of candidate effects on the residuals of the current model.

For the rows of a comparison (observable x condition, the calibration anchor left out) with
residual :math:`r_k = \bar y_k - m_k`, variance :math:`v_k = s_{m,k}^2/n_{m,k} + s_{y,k}^2/n_{y,k}`
and the sensitivity of the simulated mean to a candidate's strength,
:math:`J_k = (\bar y_k(\delta) - \bar y_k(0))/\delta` (both with the same replicate seeds: common
random numbers), the linearised misfit along the candidate is
:math:`\chi^2(s) = \sum_k (r_k + s J_k)^2 / v_k`. Its gradient at s = 0 gives the score
:math:`g = \sum_k J_k r_k / v_k`, its curvature the information :math:`H = \sum_k J_k^2 / v_k`;
the Lagrange-multiplier statistic :math:`LM = g^2 / H` is the drop of chi^2 the candidate can give,
chi^2 with 1 degree of freedom under "the candidate is not needed". A strength cannot be negative,
so the test is one-sided: a candidate whose score points to s < 0 (``sign`` "-", unphysical) gets
LM = 0. The best strength is :math:`\hat s = -g/H`; p-values are also given Bonferroni-corrected
for the number of candidates (the diagnosis replaces that correction by the simulated max-statistic
one, :func:`riceomm.diagnose.why.max_score_null`).

Curves: the rows of a measured curve are correlated; their residuals and sensitivities are taken in
the whitened coordinates of the base model's noise model (:mod:`riceomm.compare.noise`:
:math:`w = L^{-1} r`, :math:`J_w = L^{-1} J`), where the sums above hold with :math:`v_k = 1`. Off
curves the whitening is :math:`r_k / \sqrt{v_k}`, so both cases are one formula.

Units: residuals, variances and sensitivities are in each observable's measurement unit; the whitened
ones and the statistic are dimensionless.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

from ..compare.core import residual_variance

KEY = ["row"]


def _rows(res: pd.DataFrame) -> pd.DataFrame:
    """Test rows with a whitened residual ``r`` (dimensionless)."""
    r = res[res.get("role", "test") == "test"] if "role" in res else res
    r = r.dropna(subset=["simulated", "measured"]).copy()
    var = residual_variance(r)
    r["r"] = r["rw"] if "rw" in r else (r["simulated"] - r["measured"]) / np.sqrt(var.where(var > 0))
    return r.dropna(subset=["r"])


def sensitivity_rows(base: pd.DataFrame, moved: pd.DataFrame, step: float, noise=None) -> pd.DataFrame:
    """Rows of ``base`` with whitened residual ``r`` and sensitivity ``J`` (per unit strength) from the
    residual table ``moved`` of the model with the candidate at strength ``step``, both in the
    coordinates of the base's ``noise`` model (:class:`riceomm.compare.noise.NoiseModel`; without one,
    r / se of each row)."""
    b = _rows(base)
    m = moved[KEY + ["simulated", "measured"]].rename(columns={"simulated": "simulated_moved",
                                                               "measured": "measured_moved"})
    j = b.merge(m, on=KEY, how="inner")
    if noise is not None:
        moved_w = noise.whiten(list(j["row"]), j["simulated_moved"] - j["measured"])
    else:
        var = residual_variance(j)
        moved_w = (j["simulated_moved"] - j["measured"]) / np.sqrt(var)
    j["J"] = (np.asarray(moved_w, dtype=float) - j["r"].to_numpy(float)) / step
    return j.dropna(subset=["J"])


def candidate_scores(base: pd.DataFrame, moved: dict, steps: dict, noise=None) -> pd.DataFrame:
    """One row per candidate: score g, information H, LM statistic, one-sided p-value, best strength,
    predicted chi^2 after (linearised), and the observable the candidate moves most; sorted by LM.
    ``noise``: the base's noise model (curves whitened with it)."""
    b = _rows(base)
    chi2_0 = float((b["r"] ** 2).sum())
    out = []
    for name, res in moved.items():
        j = sensitivity_rows(base, res, steps[name], noise)
        g = float((j["J"] * j["r"]).sum())
        h = float((j["J"] ** 2).sum())
        lm = g * g / h if h > 0 and g < 0 else 0.0
        s_hat = -g / h if h > 0 and g < 0 else 0.0
        contrib = (j["J"] ** 2).groupby(j["observable"]).sum()
        p = float(0.5 * stats.chi2.sf(lm, 1)) if lm > 0 else 1.0
        out.append({"candidate": name, "score": g, "information": h, "LM": lm, "p_value": p,
                    "p_value_corrected": min(1.0, p * len(moved)),  # Bonferroni over the candidates
                    "fraction_of_misfit_explained": lm / chi2_0 if chi2_0 > 0 else 0.0,
                    "sign": "+" if g < 0 else ("-" if g > 0 else "0"),  # "-": needs a negative strength
                    "strength_hat": s_hat, "strength_sd": float(1 / np.sqrt(h)) if h > 0 else float("inf"),
                    "chi2_before": chi2_0, "chi2_after_predicted": chi2_0 - lm,
                    "n_rows": int(len(j)),
                    "moves_most": str(contrib.idxmax()) if len(contrib) and contrib.max() > 0 else ""})
    return pd.DataFrame(out).sort_values("LM", ascending=False, ignore_index=True)


def held_out_check(rows: pd.DataFrame) -> pd.DataFrame:
    """Leave one observable (one curve, for curves) out: fit the strength on the others (linearised,
    s >= 0), predict the left-out one's chi^2. ``rows`` from :func:`sensitivity_rows`. A real missing
    effect lowers chi^2 also where it was not fitted."""
    out = []
    unit = rows["observable"]
    if "curve" in rows:
        unit = unit.where(rows["curve"].fillna("") == "", rows["curve"])
    for obs, held in rows.groupby(unit):
        fit = rows[unit != obs]
        h = float((fit["J"] ** 2).sum())
        s = max(0.0, -float((fit["J"] * fit["r"]).sum()) / h) if h > 0 else 0.0
        before = float((held["r"] ** 2).sum())
        after = float(((held["r"] + s * held["J"]) ** 2).sum())
        out.append({"held_out": obs, "strength_fitted_without_it": s, "chi2_before": before, "chi2_after": after,
                    "n_rows": int(len(held))})
    return pd.DataFrame(out)
