"""Stress-strain curve features as the paper's Fig. 2 defines them."""

from __future__ import annotations

import numpy as np


def cubic_fit_inflection(strain, stress, max_strain: float | None = None):
    """Strain and stress where the curve turns from convex upward (concave) to convex downward.

    The curve is fitted by a cubic least-squares polynomial over [0, max_strain]; a cubic has one
    inflection, at strain = -b / (3a), and it is the concave-to-convex kind when a > 0. The fit
    smooths the thermal and rearrangement noise of simulated curves, which makes a pointwise
    second derivative useless. Returns ``(strain, stress)`` (stress in the input's unit), or
    ``None`` when the curve has no such inflection inside the fitted range.

    Used for the rice-ball curves of the compression runs (few, noisy frames). The single-grain
    test uses :func:`riceomm.virtual.inflection.inflection_point` (smoothed second derivative
    with a noise threshold), which needs densely sampled curves; the two agree on clean cubics.

    strain, stress : array-like, shape (n,)
    """
    e = np.asarray(strain, dtype=float)
    s = np.asarray(stress, dtype=float)
    keep = np.isfinite(e) & np.isfinite(s)
    if max_strain is not None:
        keep &= e <= max_strain
    e, s = e[keep], s[keep]
    if len(e) < 5:
        return None
    a, b, c, d = np.polyfit(e, s, 3)
    # a cubic term that moves the stress over the range by less than 1e-9 of its span is round-off
    # (a straight line's), and its sign says nothing
    if a <= 1e-9 * np.ptp(s) / max(np.ptp(e), 1e-300) ** 3:
        return None
    x = -b / (3 * a)
    if not (e.min() < x < e.max()):
        return None
    return float(x), float(np.polyval([a, b, c, d], x))
