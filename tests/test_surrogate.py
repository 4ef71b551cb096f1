"""The calibration's optimiser (riceomm.diagnose.surrogate) on residuals whose minimum and covariance
are known analytically, and the parsing of the fitted parameters (EFFECT.PARAM, boxes)."""

import numpy as np
import pandas as pd
import pytest

from riceomm.diagnose.calibrate import model_at, parse_parameters
from riceomm.diagnose.surrogate import minimise_residuals
from riceomm.effects import Model

WR = np.array([1.2, 1.3, 1.5, 1.6])


def moisture_residuals(truth, sd, noise=0.0):
    """z-scores of a MoistureHardness-like law s ((1.4 / w)^n - 1) against data from ``truth`` (s, n)."""
    data = truth[0] * ((1.4 / WR) ** truth[1] - 1) + noise
    return lambda x: pd.Series((x[0] * ((1.4 / WR) ** x[1] - 1) - data) / sd)


def test_a_strength_traded_against_an_exponent_is_followed_to_the_truth():
    """Noise-free data from (s, n) = (1, 4), started at the library's n = 2.3: the curved valley is
    followed to the truth (to a twentieth of its stated sd)."""
    fit = minimise_residuals(moisture_residuals((1.0, 4.0), 0.01), [0.0, 2.3], [0.0, 0.5], [5.0, 8.0])
    sd = np.sqrt(np.diag(fit.cov))
    assert np.all(np.abs(fit.x - [1.0, 4.0]) < 0.05 * sd), (fit.x, sd)  # noise-free: far inside its sd
    assert 1 <= fit.rounds <= 3 and len(fit.design) == (10 + 1 + 1) + fit.rounds * (5 + 1)  # the stated design


def test_each_rounds_design_is_announced_before_it_is_evaluated():
    """``prepare`` gets every design point of a round (to simulate them as one batch) before any of them
    is evaluated; the surrogate's minimum of each round comes alone."""
    seen, batches = [], []

    def residuals(x):
        seen.append(np.array(x, dtype=float))
        return pd.Series((x[0] - 0.6) * np.array([3.0, -1.0, 2.0]))

    def prepare(points):
        batches.append((len(seen), [np.array(p, dtype=float) for p in points]))

    fit = minimise_residuals(residuals, [0.0], [0.0], [5.0], prepare=prepare)
    assert [len(b) for _, b in batches] == [4 + 2 + 1] + [2 + 1] * fit.rounds  # 4d+2 and the start, then 2d+1
    for before, points in batches:  # announced first, then evaluated in that order
        assert all(np.array_equal(a, b) for a, b in zip(seen[before:before + len(points)], points))
    assert len(seen) == sum(len(b) for _, b in batches) + 1 + fit.rounds  # + each round's minimum


def test_the_covariance_is_the_inverse_of_j_transpose_j_at_the_minimum():
    """Rosenbrock residuals (10 (y - x^2), 1 - x): minimum (1, 1), J = [[-20, 10], [-1, 0]], so
    (J^T J)^-1 = [[1, 2], [2, 4.01]] exactly."""
    fit = minimise_residuals(lambda x: pd.Series([10 * (x[1] - x[0] ** 2), 1 - x[0]]), [-1.0, 1.0],
                             [-2.0, -1.0], [2.0, 3.0])
    assert fit.x == pytest.approx([1.0, 1.0], abs=1e-4)
    assert fit.cov == pytest.approx(np.array([[1.0, 2.0], [2.0, 4.01]]), rel=1e-3)


def test_the_stated_sd_covers_the_truth_under_noise():
    """20 noisy data sets (sd 0.05 of the z-scores' unit): the truth lies within 2 stated sd of the
    estimate in about 95 % of them (at least 80 % here), for both parameters."""
    rng = np.random.default_rng(3)
    hits = []
    for _ in range(20):
        sd = 0.05
        fit = minimise_residuals(moisture_residuals((1.0, 4.0), sd, rng.normal(0, sd, len(WR))), [0.0, 2.3],
                                 [0.0, 0.5], [5.0, 8.0])
        err = np.abs(fit.x - [1.0, 4.0]) / np.sqrt(np.diag(fit.cov))
        hits.append(err < 2)
    assert np.mean(hits, axis=0).min() >= 0.8, np.mean(hits, axis=0)


def test_a_linear_problem_stops_after_one_trust_box():
    """Residuals linear in the strength: the surrogate is exact, predicts its minimum, and the search
    ends after the first trust box (4d+2 + start + minimum, then 2d+1 + minimum) at the truth."""
    fit = minimise_residuals(lambda x: pd.Series((x[0] - 0.6) * np.array([3.0, -1.0, 2.0])), [0.0], [0.0], [5.0])
    assert fit.rounds == 1 and len(fit.design) == 8 + 4 and fit.x[0] == pytest.approx(0.6, abs=1e-6)
    assert fit.cov[0, 0] == pytest.approx(1 / 14)


def test_an_unidentified_parameter_gets_no_sd():
    """A parameter the residuals do not depend on: covariance NaN, not a made-up number."""
    fit = minimise_residuals(lambda x: pd.Series([x[0] - 1.0, 2 * (x[0] - 1.0)]), [0.0, 0.0], [-2, -2], [2, 2])
    assert fit.x[0] == pytest.approx(1.0, abs=1e-6) and np.isnan(fit.cov).all()


def test_an_added_effects_own_parameter_is_fitted_with_its_strength():
    params = parse_parameters(["MoistureHardness"], ["MoistureHardness.n=0.5:8", "K"])
    assert [p["name"] for p in params] == ["MoistureHardness.strength", "MoistureHardness.n", "K"]
    assert (params[1]["low"], params[1]["high"]) == (0.5, 8.0) and (params[2]["low"], params[2]["high"]) == (10, 500)
    m = model_at(Model(), params, [0.7, 3.5, 120.0])
    (e,) = m.extra
    assert m.K == 120.0 and e["type"] == "MoistureHardness" and e["strength"] == 0.7 and e["n"] == 3.5
    assert parse_parameters(["MoistureHardness"], ["MoistureHardness.n"])[1]["high"] == pytest.approx(11.5)


@pytest.mark.parametrize("fit, message", [
    (["LoadHistoryAdhesion.tau"], "not among the added effects"),
    (["MoistureHardness.nosuch"], "no real-valued parameter 'nosuch'"),
    (["MoistureHardness.n=9:1"], "within MoistureHardness.n's bounds"),
    (["MoistureHardness.n=0:30"], "within MoistureHardness.n's bounds"),
    (["MoistureHardness.n=a:b"], "two numbers"),
    (["MoistureHardness.n", "MoistureHardness.n=1:2"], "given twice"),
    (["stress"], "fit K, epsilon, stress_scale or an added effect's"),
])
def test_a_bad_fitted_parameter_is_refused_with_its_name(fit, message):
    with pytest.raises(ValueError, match=message):
        parse_parameters(["MoistureHardness"], fit)


def test_the_default_holdout_split_checks_every_observable_with_two_groups_or_more():
    """Per observable: of its condition groups in sorted order every third is held out, the last of two,
    none of one; whole curves stay together."""
    from riceomm.diagnose.calibrate import split

    rows = [("a", f"c{i}", "") for i in range(6)] + [("b", "c0", ""), ("b", "c1", "")] + [("c", "c0", "")] \
        + [("d", "w1", "curve1")] * 3 + [("d", "w2", "curve2")] * 3
    res = pd.DataFrame(rows, columns=["observable", "condition", "curve"]).assign(role="test")
    res.loc[0, "role"] = "anchor"
    held = split(res, None)
    got = sorted(set(zip(res.loc[held, "observable"], res.loc[held, "condition"])))
    assert got == [("a", "c3"), ("b", "c1"), ("d", "w2")]  # a: c1..c5 -> third is c3; b: last of two; c: none
    assert held[res["curve"] == "curve2"].all() and not held[res["curve"] == "curve1"].any()


def test_a_version_built_on_keeps_the_parameters_it_was_fitted_with(tmp_path):
    """The next calibration's k starts from the history's k of the current model (strength and n of
    MoistureHardness: 2), not one per effect; a model not in the history counts one per effect."""
    from riceomm.diagnose.calibrate import HISTORY, _fitted_count

    m = Model().with_effects({"type": "MoistureHardness", "strength": 1.0, "n": 3.8})
    assert _fitted_count(tmp_path, m) == 1
    pd.DataFrame([{"model_key": m.key(), "k": 2}]).to_csv(tmp_path / HISTORY, index=False)
    assert _fitted_count(tmp_path, m) == 2
    assert _fitted_count(tmp_path, Model()) == 0
