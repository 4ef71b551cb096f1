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
for the number of candidates.

Units: residuals, variances and sensitivities are in each observable's measurement unit; the
statistic is dimensionless.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

KEY = ["observable", "condition"]


def _rows(res: pd.DataFrame) -> pd.DataFrame:
    r = res[res.get("role", "test") == "test"] if "role" in res else res
    r = r.dropna(subset=["simulated", "measured"]).copy()
    r["var"] = r["sd"] ** 2 / r["n"] + np.where(r["n_sim"] > 1, r["sim_sd"] ** 2 / r["n_sim"], 0.0)
    return r[r["var"] > 0]


def sensitivity_rows(base: pd.DataFrame, moved: pd.DataFrame, step: float) -> pd.DataFrame:
    """Rows of ``base`` with residual ``r``, variance ``var`` and sensitivity ``J`` (per unit strength)
    from the residual table ``moved`` of the model with the candidate at strength ``step``."""
    b = _rows(base)
    m = moved[KEY + ["simulated"]].rename(columns={"simulated": "simulated_moved"})
    j = b.merge(m, on=KEY, how="inner")
    j["r"] = j["simulated"] - j["measured"]
    j["J"] = (j["simulated_moved"] - j["simulated"]) / step
    return j


def candidate_scores(base: pd.DataFrame, moved: dict, steps: dict) -> pd.DataFrame:
    """One row per candidate: score g, information H, LM statistic, one-sided p-value, best strength,
    predicted chi^2 after (linearised), and the observable the candidate moves most; sorted by LM."""
    b = _rows(base)
    chi2_0 = float(((b["simulated"] - b["measured"]) ** 2 / b["var"]).sum())
    out = []
    for name, res in moved.items():
        j = sensitivity_rows(base, res, steps[name])
        w = 1.0 / j["var"]
        g = float((w * j["J"] * j["r"]).sum())
        h = float((w * j["J"] ** 2).sum())
        lm = g * g / h if h > 0 and g < 0 else 0.0
        s_hat = -g / h if h > 0 and g < 0 else 0.0
        contrib = (w * j["J"] ** 2).groupby(j["observable"]).sum()
        p = float(0.5 * stats.chi2.sf(lm, 1)) if lm > 0 else 1.0
        out.append({"candidate": name, "score": g, "information": h, "LM": lm, "p_value": p,
                    "p_value_corrected": min(1.0, p * len(moved)),  # Bonferroni over the candidates
                    "fraction_of_misfit_explained": lm / chi2_0 if chi2_0 > 0 else 0.0,
                    "sign": "+" if g < 0 else ("-" if g > 0 else "0"),  # "-": needs a negative strength
                    "strength_hat": s_hat, "chi2_before": chi2_0, "chi2_after_predicted": chi2_0 - lm,
                    "n_rows": int(len(j)),
                    "moves_most": str(contrib.idxmax()) if len(contrib) and contrib.max() > 0 else ""})
    return pd.DataFrame(out).sort_values("LM", ascending=False, ignore_index=True)


def held_out_check(rows: pd.DataFrame) -> pd.DataFrame:
    """Leave one observable out: fit the strength on the others (linearised, s >= 0), predict the
    left-out observable's chi^2. ``rows`` from :func:`sensitivity_rows`. A real missing effect lowers
    chi^2 also where it was not fitted."""
    out = []
    for obs, held in rows.groupby("observable"):
        fit = rows[rows["observable"] != obs]
        w = 1.0 / fit["var"]
        h = float((w * fit["J"] ** 2).sum())
        s = max(0.0, -float((w * fit["J"] * fit["r"]).sum()) / h) if h > 0 else 0.0
        before = float((held["r"] ** 2 / held["var"]).sum())
        after = float(((held["r"] + s * held["J"]) ** 2 / held["var"]).sum())
        out.append({"held_out": obs, "strength_fitted_without_it": s, "chi2_before": before, "chi2_after": after,
                    "n_rows": int(len(held))})
    return pd.DataFrame(out)
