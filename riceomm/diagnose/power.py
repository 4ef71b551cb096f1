"""What more data would show: a candidate's information with more simulated seeds.

A candidate's score test has information :math:`H = J^T \\Sigma^{-1} J` (:mod:`riceomm.diagnose.score`),
with the residual covariance :math:`\\Sigma = C_y / n_y + C_m / n_m` per curve and
:math:`s_y^2/n_y + s_m^2/n_m` per single row: the simulated replicates' part falls with more seeds,
the measurement's does not. :func:`information_with_seeds` recomputes H with the simulated part
divided by ``factor`` (``inf``: measurement noise alone), so the detectable strength, which scales
as :math:`1/\\sqrt{H}`, can be stated for more seeds and for the measurement-limited case. It tells a
user whether to run more seeds or to measure more. Units: J in each row's unit per unit strength;
H in 1/strength^2.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_triangular

from ..compare.core import residual_variance
from .why import scored_rows


def information_with_seeds(residuals, noise, raw: np.ndarray, factor: float = 1.0) -> float:
    """H of the raw sensitivity ``raw`` (rows of :func:`riceomm.diagnose.why.scored_rows`, [row unit per
    unit strength]) with ``factor`` times the simulated seeds (``np.inf``: no simulation noise left).
    Rows where ``raw`` is not finite, or curves with such a point, are left out, as the score test
    leaves them out."""
    r = scored_rows(residuals).reset_index(drop=True)
    raw = np.asarray(raw, dtype=float)
    where = {k: i for i, k in enumerate(r["row"])}
    h, in_curve = 0.0, set()
    for b in (noise.curves if noise is not None else []):
        idx = [where.get(k) for k in b.keys]
        in_curve.update(b.keys)
        if any(i is None for i in idx) or not np.all(np.isfinite(b.cov)):
            continue
        j = raw[idx]
        if np.all(np.isfinite(j)):  # whitened as the comparison whitens it (its jitter included)
            h += float((solve_triangular(b.cholesky(factor), j, lower=True) ** 2).sum())
    v = residual_variance(r, factor).to_numpy(float)
    ok = ~r["row"].isin(in_curve).to_numpy() & np.isfinite(raw) & (v > 0)
    return h + float((raw[ok] ** 2 / v[ok]).sum())


def detectable_with_seeds(residuals, noise, raw, detectable: float, factors=(4.0, np.inf)) -> dict:
    """{factor: the strength detectable with 80 % power at ``factor`` x the seeds}, scaled from
    ``detectable`` (at the seeds used) by sqrt(H / H_factor); NaN where nothing is informative."""
    h1 = information_with_seeds(residuals, noise, raw, 1.0)
    out = {}
    for f in factors:
        hf = information_with_seeds(residuals, noise, raw, f)
        out[f] = float(detectable * np.sqrt(h1 / hf)) if h1 > 0 and hf > 0 and np.isfinite(detectable) else float("nan")
    return out
