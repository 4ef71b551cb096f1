r"""The inflection point of a stress-strain curve, as the paper's Fig. 2 defines it.

The paper: "the point at which the stress-strain curve changes from convex upward to convex
downward". Convex upward (concave, the curve bends over: yielding) is a negative second
derivative, convex downward (the curve turns up: densification) a positive one, so the
inflection point is the first strain where :math:`d^2\sigma/d\varepsilon^2` crosses zero from
below - after a significant concave stretch and into a significant convex one. A convex start
(point contact becoming surface contact, Hertz-like) before the concave stretch is not it.

How (robust to noise and to coarse or uneven sampling):

1. the curve is interpolated linearly onto a uniform strain grid (``n_grid`` points);
2. a Savitzky-Golay filter (cubic, window ``window`` in strain) gives the smoothed curve and
   its second derivative;
3. a second derivative counts as negative / positive only beyond ``noise_sigmas`` times its own
   noise level: the noise of the samples is the residual of the smoothing at the sampled strains
   (1.4826 x median absolute deviation), propagated as white noise through a filter window of
   as many samples, so linear stretches and noise do not make sign changes;
4. the inflection is the linearly interpolated zero of the smoothed second derivative between
   the last significantly negative grid point and the first significantly positive one after it.

No inflection (the curve never turns from concave to convex: e.g. concave throughout, or
stopped before densification) gives ``found = False`` and NaN strain and stress; callers report
the NaN and a 0/1 flag, never a made-up value.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import savgol_coeffs, savgol_filter


@dataclass(frozen=True)
class Inflection:
    """Result of :func:`inflection_point`.

    Attributes
    ----------
    found : bool
    strain : float
        Strain at the inflection (NaN if not found), same unit as the input strain.
    stress : float
        Smoothed stress there (NaN if not found), same unit as the input stress.
    grid, smoothed, d2 : ndarray
        The uniform strain grid, the smoothed stress and its second derivative on it.
    threshold : float
        |d2| below which the sign was not trusted.
    """

    found: bool
    strain: float
    stress: float
    grid: np.ndarray
    smoothed: np.ndarray
    d2: np.ndarray
    threshold: float


def inflection_point(strain, stress, window: float = 0.2, n_grid: int = 201, polyorder: int = 3,
                     noise_sigmas: float = 3.0, min_strain: float | None = None,
                     max_strain: float | None = None) -> Inflection:
    """First concave-to-convex inflection of ``stress(strain)`` (see the module docstring).

    Parameters
    ----------
    strain, stress : array-like, same length
        The curve; any order, duplicates of strain are averaged.
    window : float
        Savitzky-Golay window in strain units (at least ``polyorder + 2`` grid points).
    n_grid : int
        Points of the uniform grid.
    noise_sigmas : float
        Significance of a sign of the second derivative, in noise standard deviations.
    min_strain, max_strain : float, optional
        Restrict the search to this strain range.
    """
    x = np.asarray(strain, dtype=float)
    y = np.asarray(stress, dtype=float)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"strain and stress must be 1-D arrays of one length, got {x.shape} and {y.shape}")
    ok = np.isfinite(x) & np.isfinite(y)
    if min_strain is not None:
        ok &= x >= min_strain
    if max_strain is not None:
        ok &= x <= max_strain
    x, y = x[ok], y[ok]
    ux, inv = np.unique(x, return_inverse=True)
    uy = np.bincount(inv, weights=y) / np.bincount(inv)
    empty = np.array([])
    if len(ux) < 5:
        return Inflection(False, np.nan, np.nan, ux, uy, empty, np.nan)
    grid = np.linspace(ux[0], ux[-1], int(n_grid))
    h = grid[1] - grid[0]
    yg = np.interp(grid, ux, uy)
    w = int(round(window / h)) | 1
    w = max(w, polyorder + 2 + (polyorder + 2 + 1) % 2)
    if w > len(grid):
        w = len(grid) if len(grid) % 2 else len(grid) - 1
    if w <= polyorder:
        return Inflection(False, np.nan, np.nan, grid, yg, np.zeros_like(grid), np.nan)
    ys = savgol_filter(yg, w, polyorder, mode="interp")
    d2 = savgol_filter(yg, w, polyorder, deriv=2, delta=h, mode="interp")
    # Noise of the samples (residual of the smoothing at the sampled strains), propagated to the
    # second derivative as white noise through a Savitzky-Golay window of as many samples.
    # The residual of a fit over m samples is smaller than the noise by sqrt(1 - leverage).
    spacing = (ux[-1] - ux[0]) / (len(ux) - 1)
    m = int(round(window / spacing)) | 1
    m = max(m, polyorder + 2 + (polyorder + 1) % 2)
    leverage = savgol_coeffs(m, polyorder)[m // 2]
    noise = 1.4826 * np.median(np.abs(uy - np.interp(ux, grid, ys))) / np.sqrt(max(1 - leverage, 1e-3))
    gain = np.sqrt(np.sum(savgol_coeffs(m, polyorder, deriv=2, delta=spacing) ** 2))
    # floors: round-off of the filter itself (relative to its largest output), and a curvature that
    # over the whole range moves the stress by a millionth of its span (a straight line's d2 is
    # round-off of that size, and its sign must not count)
    span = 1e-6 * np.ptp(uy) / np.ptp(ux) ** 2
    threshold = max(noise_sigmas * noise * gain, 1e-9 * np.max(np.abs(d2)), span)
    sign = np.where(d2 > threshold, 1, np.where(d2 < -threshold, -1, 0))
    last_neg = None
    for j, s in enumerate(sign):
        if s < 0:
            last_neg = j
        elif s > 0 and last_neg is not None:
            k = max(i for i in range(last_neg, j) if d2[i] < 0)  # last negative grid point before j
            x0 = grid[k] - d2[k] * (grid[k + 1] - grid[k]) / (d2[k + 1] - d2[k])
            return Inflection(True, float(x0), float(np.interp(x0, grid, ys)), grid, ys, d2, float(threshold))
    return Inflection(False, np.nan, np.nan, grid, ys, d2, float(threshold))
