"""Misfit shapes (riceomm/diagnose/shapes.py): an observable off by a fraction, or by one that changes
along a condition, found with its size; their max-statistic null keeps the false-alarm rate; a
consistent small offset that the omnibus chi^2 cannot see is seen."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from riceomm.compare.core import standardized_residual
from riceomm.diagnose.shapes import PREFIX, describe, misfit_shapes, shape_scores
from riceomm.diagnose.why import alarm_from_null, max_score_null, null_draws

WATER = [1.2, 1.3, 1.4, 1.5, 1.6, 1.4]


def table(measured_a, measured_b, sd=1.0, n=5.0, sim_sd=0.5, n_sim=4) -> pd.DataFrame:
    """Two observables, six conditions each; the model gives 10 (a) and 20 (b) everywhere."""
    k = len(WATER)
    t = pd.DataFrame({"observable": ["a"] * k + ["b"] * k, "condition": [f"W/R {w} #{i}" for i, w in enumerate(WATER)] * 2,
                      "water_ratio": WATER * 2, "measured": np.concatenate([measured_a, measured_b]),
                      "sd": sd, "n": n, "simulated": [10.0] * k + [20.0] * k, "sim_sd": sim_sd, "n_sim": n_sim,
                      "role": "test"})
    t["row"] = t["observable"] + " | " + t["condition"]
    t["z"] = standardized_residual(t["measured"], t["sd"], t["n"], t["simulated"], t["sim_sd"], t["n_sim"])
    return t


def test_an_offset_and_a_trend_are_found_with_their_size():
    w = np.array(WATER)
    a = 10.0 * 1.1 * np.ones(6)  # measured 10 % above the model
    b = 20.0 * (1 + 0.2 * (w - w.mean()) / (w.max() - w.min()))  # 20 % more over the water-ratio span
    res = table(a, b, sim_sd=0.0, n_sim=1)
    shapes = misfit_shapes(res)
    assert set(shapes) == {"offset of a", "trend of a along water_ratio", "offset of b", "trend of b along water_ratio"}
    s = shape_scores(res, shapes).set_index("shape")
    assert s.loc["offset of a", "size"] == pytest.approx(0.10) and s.loc["offset of a", "n_rows"] == 6
    assert s.loc["trend of b along water_ratio", "size"] == pytest.approx(0.20)
    assert s.loc["offset of b", "size"] == pytest.approx(0.0, abs=1e-12)  # b's trend is centred
    assert s.loc["trend of a along water_ratio", "size"] == pytest.approx(0.0, abs=1e-12)
    # LM is the chi^2 the shape removes: all of a's misfit (the offset is exact on a)
    se = np.sqrt(1.0 / 5.0)
    assert s.loc["offset of a", "LM"] == pytest.approx(6 * (1.0 / se) ** 2)
    # sd 1/sqrt(H): 6 rows of se sqrt(1/5) moved by 10 each -> 1/sqrt(6 x 500) = 1.8 %
    assert describe(s.reset_index().set_index("shape", drop=False).loc["offset of a"]) == \
        "a measured +10 +- 2 % from the model at every condition"
    assert describe(s.reset_index().set_index("shape", drop=False).loc["trend of b along water_ratio"]).startswith(
        "b off the model by a fraction that changes +20 +- ")
    # a shape pushed the other way is found too (two-sided): measurements 10 % below
    low = shape_scores(table(10.0 * 0.9 * np.ones(6), 20.0 * np.ones(6), sim_sd=0.0, n_sim=1), shapes)
    assert low.iloc[0]["shape"] == "offset of a" and low.iloc[0]["size"] == pytest.approx(-0.10)


def _null_sets(k: int, rng, shift_a: float = 0.0):
    """Data sets drawn from the model itself (plus ``shift_a`` x se on every row of a)."""
    se_m = 1.0 / np.sqrt(5.0)
    a = 10.0 + shift_a * se_m + rng.normal(0, se_m, 6)
    b = 20.0 + rng.normal(0, se_m, 6)
    t = table(a, b)
    # the model's own replicates (4 seeds, sd 0.5): their mean and sd as a comparison estimates them
    reps = rng.normal(0, 0.5, (12, 4))
    t["simulated"] = t["simulated"] + reps.mean(axis=1)
    t["sim_sd"] = reps.std(axis=1, ddof=1)
    t["z"] = standardized_residual(t["measured"], t["sd"], t["n"], t["simulated"], t["sim_sd"], t["n_sim"])
    return t


def _shape_p(res, draws=400, seed=0) -> tuple[float, float]:
    shapes = misfit_shapes(res)
    null = null_draws(res, draws, seed, None, {PREFIX + k: v["vector"] for k, v in shapes.items()})
    ref = max_score_null(null, two_sided=True)
    lm = shape_scores(res, shapes)["LM"].max()
    return float((1 + np.sum(ref >= lm)) / (1 + len(ref))), alarm_from_null(res, null=null)["p_value_simulated"]


def test_the_shape_test_keeps_its_false_alarm_rate_on_data_from_the_model():
    rng = np.random.default_rng(99)
    p = np.array([_shape_p(_null_sets(k, rng), seed=1000 + k)[0] for k in range(200)])
    # at alpha = 0.1: 20 expected of 200; binomial 99.9 % bounds about 8-34 (400 sets gave 0.083)
    assert 8 <= np.sum(p < 0.1) <= 34, np.sum(p < 0.1)
    assert 0.35 < np.median(p) < 0.65


def test_a_consistent_small_offset_is_seen_by_its_shape_not_by_the_omnibus_chi2():
    rng = np.random.default_rng(5)
    hits_shape, hits_omni = 0, 0
    for k in range(20):
        p_shape, p_omni = _shape_p(_null_sets(k, rng, shift_a=1.6), seed=k)
        hits_shape += p_shape < 0.01
        hits_omni += p_omni < 0.01
    # 1.6 se on each of 6 rows of a: the offset's LM ~ 6 x 1.6^2 / (1 + var of the sim mean) ~ 12
    assert hits_shape >= 10 and hits_omni <= hits_shape - 4, (hits_shape, hits_omni)  # measured 13 and 7


def test_tests_combined_by_their_smallest_p_on_the_same_null_draws():
    """Identical tests: the joint p is the single test's; independent tests: 1 - (1 - p)^2, which
    Bonferroni (2p) overstates; always between the smallest p and Bonferroni's."""
    from riceomm.diagnose.why import min_p_null
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=20000), rng.normal(size=20000)
    obs = float(np.quantile(a, 0.99))  # p 0.01 for either test
    same = min_p_null({"x": obs, "y": obs}, {"x": a, "y": a})
    assert same["p"]["x"] == pytest.approx(0.01, abs=1e-3) and same["p_joint"] == pytest.approx(same["p_min"], rel=0.05)
    indep = min_p_null({"x": obs, "y": float(np.quantile(b, 0.99))}, {"x": a, "y": b})
    assert indep["p_joint"] == pytest.approx(1 - 0.99 ** 2, rel=0.1)
    assert indep["p_min"] <= indep["p_joint"] <= 2 * indep["p_min"] + 1e-9


def test_the_verdict_names_a_hint_below_the_alarm_and_nothing_at_plain_noise():
    from riceomm.diagnose.loop import verdict
    ranking = pd.DataFrame({"candidate": ["X"], "p_value_corrected": [0.2], "strength_detectable_80pct": [1.5],
                            "strength_detectable_80pct_4x_seeds": [1.4], "strength_detectable_80pct_measurement_limited": [1.3]})
    shape = "grain_adhesion_force measured +8 +- 4 % from the model at every condition"
    hint = verdict({"alarm": False, "p_value": 0.057, "best_shape": shape}, ranking, None, 2.0)
    assert hint.startswith("no missing effect is needed") and f"a hint below the alarm (p = 0.057, alarm at 0.01): {shape}" in hint
    assert "X above strength 1.5 (1.4 with 4x the seeds, 1.3 with any number)" in hint
    plain = verdict({"alarm": False, "p_value": 0.4, "best_shape": shape}, ranking, None, 2.0)
    assert "hint" not in plain
    out = verdict({"alarm": True, "p_value": 0.001, "best_shape": shape}, ranking, None, 2.0)
    assert out == f"something outside the candidate list remains: no candidate is significant; the misfit's clearest shape: {shape}"
