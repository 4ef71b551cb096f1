"""Least squares of noisy, costly residuals through a surrogate of the residuals themselves.

:func:`minimise_residuals` minimises sum_i r_i(x)^2 over a box, where each evaluation of the residual
vector r(x) is a set of simulations. Every residual is fitted by least squares as a quadratic (linear
where too few points are near) in x over the evaluated points, and the sum of the fitted residuals'
squares is minimised: a Gauss-Newton step on a model of r, not a quadratic model of chi^2, so a
curved valley (a strength traded against an exponent) is followed. Design: a seeded Latin hypercube
of ``4 d + 2`` points over the whole box (and the start), then trust boxes around the best point with
``2 d + 1`` new points each, shrunk by :data:`SHRINK` when the surrogate's minimum lies inside and
moved when it lies on an edge that is not a bound; it stops early when the surrogate predicted the
sum of squares at its minimum within :data:`AGREE` (and it is the best point), or once a box's
half-width is below the estimate's sd in every parameter (refining within the noise gains nothing).
Covariance (J^T J)^-1 from the local surrogate's Jacobian at the estimate (Delta chi^2 = 1 when the
residuals are z-scores).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import optimize
from scipy.stats import qmc

#: Trust boxes after the first design, and the factor a box shrinks by when its minimum lies inside.
ROUNDS, SHRINK = 3, 0.4
#: A trust box ends the search when the simulated sum of squares at its minimum is the best so far and
#: within this of the surrogate's prediction (the local model held), or when the box is within one sd.
AGREE = 0.5


@dataclass
class ResidualFit:
    """Result: ``x`` (d,) the best evaluated point, ``cov`` (d, d) its covariance (NaN where not
    identified), ``design`` the evaluated points and ``values`` their sums of squares, ``rounds`` the
    trust boxes used."""

    x: np.ndarray
    cov: np.ndarray
    design: list
    values: list
    rounds: int


def minimise_residuals(residuals_at, x0, lo, hi, seed: int = 0, rounds: int = ROUNDS, prepare=None) -> ResidualFit:
    """Minimise the sum of squares of ``residuals_at(x)`` (a pd.Series, indexed by row) over [lo, hi].

    Rows missing at some points are left out of the fits that use those points. ``prepare``: called
    with the list of a round's design points before they are evaluated (to simulate them as one batch)."""
    x0, lo, hi = (np.asarray(v, dtype=float) for v in (x0, lo, hi))
    d = len(x0)
    design, values, resid = [], [], []

    def evaluate(x):
        z = residuals_at(x)
        design.append(np.array(x, dtype=float))
        values.append(float((z ** 2).sum()))
        resid.append(z)

    x_hat, frac, done = x0, 1.0, 0
    for rnd in range(rounds + 1):
        half = frac * (hi - lo) / 2
        centre = (lo + hi) / 2 if rnd == 0 else x_hat
        a, b = np.maximum(lo, centre - half), np.minimum(hi, centre + half)
        U = qmc.LatinHypercube(d=d, seed=seed + rnd).random(4 * d + 2 if rnd == 0 else 2 * d + 1)
        points = [a + u * (b - a) for u in U] + ([x0] if rnd == 0 else [])
        if prepare is not None:
            prepare(points)
        for x in points:
            evaluate(x)
        x_try, predicted, on_edge = _surrogate_minimum(design, resid, values, a, b, lo, hi)
        evaluate(x_try)
        x_hat = design[int(np.argmin(values))]
        done = rnd
        if rnd > 0 and not on_edge:
            held = abs(values[-1] - predicted) < AGREE and values[-1] == min(values)
            if held or np.all(half < np.sqrt(np.diag(_covariance(design, resid, x_hat, b - a)))):
                break  # the surrogate held at its minimum, or the box is inside the noise
        frac = frac if on_edge and rnd > 0 else frac * SHRINK
    return ResidualFit(x_hat, _covariance(design, resid, x_hat, (hi - lo) * frac), design, values, done)


def _covariance(design, resid, x, width) -> np.ndarray:
    """(J^T J)^-1 at ``x`` (NaN where J^T J is singular)."""
    J = jacobian_at(design, resid, x, width)
    JtJ = J.T @ J
    d = JtJ.shape[0]
    try:
        ok = np.all(np.linalg.eigvalsh(JtJ) > 1e-12 * max(np.trace(JtJ), 1e-300))
        return np.linalg.inv(JtJ) if ok else np.full((d, d), np.nan)
    except np.linalg.LinAlgError:
        return np.full((d, d), np.nan)


def _features(U: np.ndarray, quadratic: bool) -> np.ndarray:
    """Columns 1, u_i (and u_i u_j, i <= j) of the points U (n, d)."""
    n, d = U.shape
    cols = [np.ones(n)] + [U[:, i] for i in range(d)]
    if quadratic:
        cols += [U[:, i] * U[:, j] for i in range(d) for j in range(i, d)]
    return np.column_stack(cols)


def _local_fit(design, resid, centre, width):
    """Least-squares fit of every residual around ``centre`` in units of ``width``: quadratic where more
    points than its coefficients lie within one width, linear otherwise, over the nearest points.
    Returns (coefficients (n_coef, n_rows), quadratic?)."""
    X, d = np.array(design), len(centre)
    dist = np.max(np.abs((X - centre) / width), axis=1)
    n_quad = 1 + d + d * (d + 1) // 2
    inside = int((dist <= 1.0).sum())
    quad = inside >= n_quad + 1
    use = np.argsort(dist, kind="stable")[:max(inside, (n_quad if quad else d + 1) + 1)]
    Z = pd.concat([resid[i] for i in use], axis=1).dropna()
    coef, *_ = np.linalg.lstsq(_features((X[use] - centre) / width, quad), Z.to_numpy().T, rcond=None)
    return coef, quad


def _surrogate_minimum(design, resid, values, a, b, lo, hi):
    """Minimum over [a, b] of the fitted residuals' sum of squares, started from the three best
    evaluated points (``values``) and the centre: (x, the predicted sum, on an edge that is not a bound?)."""
    centre, width = (a + b) / 2, np.maximum(b - a, 1e-12)
    coef, quad = _local_fit(design, resid, centre, width)
    lo_u, hi_u = (a - centre) / width, (b - centre) / width

    def f(u):
        r = _features(u[None], quad)[0] @ coef
        return float(r @ r)

    X = np.array(design)
    best = [(X[i] - centre) / width for i in np.argsort(values)[:3]]
    starts = [np.clip(u, lo_u, hi_u) for u in best] + [np.zeros(len(a))]
    fit = min((optimize.minimize(f, s0, bounds=list(zip(lo_u, hi_u)), method="L-BFGS-B") for s0 in starts),
              key=lambda r: r.fun)
    edge = (np.isclose(fit.x, lo_u, atol=1e-3) & (a > lo)) | (np.isclose(fit.x, hi_u, atol=1e-3) & (b < hi))
    return centre + fit.x * width, float(fit.fun), bool(edge.any())


def jacobian_at(design, resid, x, width) -> np.ndarray:
    """d residual / d x (n_rows, d) at ``x`` from the local residual surrogate (``width``: its box)."""
    width = np.maximum(np.asarray(width, dtype=float), 1e-12)
    coef, _ = _local_fit(design, resid, np.asarray(x, dtype=float), width)
    return coef[1:1 + len(x)].T / width  # at u = 0 the quadratic terms' derivative vanishes
