"""Inflection point of a stress-strain curve against analytic cubics."""

import numpy as np
import pytest

from riceomm.analysis.curves import cubic_fit_inflection


def test_cubic_inflection_exact():
    e = np.linspace(0, 0.8, 81)
    s = 10 * (e - 0.25) ** 3 + 2 * e
    x, y = cubic_fit_inflection(e, s)
    assert x == pytest.approx(0.25, abs=1e-9)
    assert y == pytest.approx(0.5, abs=1e-9)


def test_noisy_curve_and_no_inflection():
    rng = np.random.default_rng(3)
    e = np.linspace(0, 0.8, 200)
    s = 10 * (e - 0.3) ** 3 + e + rng.normal(0, 0.01, e.size)
    x, _ = cubic_fit_inflection(e, s)
    assert x == pytest.approx(0.3, abs=0.02)
    assert cubic_fit_inflection(e, -(e**3)) is None       # convex-downward to upward: not the paper's kind


def test_both_inflection_methods_agree_on_a_clean_cubic():
    from riceomm.virtual.inflection import inflection_point
    e = np.linspace(0, 0.8, 81)
    s = 10 * (e - 0.25) ** 3 + 2 * e
    assert inflection_point(e, s).strain == pytest.approx(cubic_fit_inflection(e, s)[0], abs=1e-6)


@pytest.mark.parametrize("unit", [1.0, 0.14222150642481288, 7.03, 1e4])
def test_a_straight_line_has_no_inflection_in_any_unit(unit):
    """Its second derivative is round-off; whatever the stress unit, its sign must not make an
    inflection (an exactly linear curve gave one at strain 0.245 in one unit and none in another)."""
    from riceomm.virtual.inflection import inflection_point
    e = np.linspace(0, 0.5, 21)
    for slope in (2.0, 0.3, 55.0):
        assert not inflection_point(e, slope * e * unit).found
    s = (10 * (e - 0.25) ** 3 + 2 * e) * unit  # a real inflection still is one
    assert inflection_point(e, s).strain == pytest.approx(0.25, abs=0.01)


@pytest.mark.parametrize("unit", [1.0, 0.14222150642481288, 7.03, 1e4])
def test_the_cubic_fit_finds_no_inflection_on_a_straight_line(unit):
    e = np.linspace(0, 0.5, 21)
    for slope in (2.0, 0.3, 55.0):
        assert cubic_fit_inflection(e, slope * e * unit) is None
    assert cubic_fit_inflection(e, (10 * (e - 0.25) ** 3 + 2 * e) * unit)[0] == pytest.approx(0.25, abs=1e-6)
