"""Curves as measurements: the file format (strain, specimens), the covariance estimator along a
curve, the whitened chi^2 against a direct r^T Sigma^-1 r, the simulated null (its false-alarm
rate), and the score test in whitened coordinates on a linear toy with correlated noise."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from riceomm.compare.core import measured_table, residual_table, summarize
from riceomm.compare.noise import correlation, kernel_covariance, log_sd_bias, smooth_sd
from riceomm.compare.plots import plot_measured_curves
from riceomm.diagnose.score import candidate_scores
from riceomm.diagnose.why import max_score_null, null_draws, null_strength_sd, scored_rows
from riceomm.measurements import MeasurementFileError, validate

STRAINS = np.round(np.arange(0.05, 0.46, 0.05), 3)


def curve_rows(values, obs="rice_ball_stress", wr=1.4, specimen=None, sd=None, n=None):
    return [{"observable": obs, "table": np.nan, "water_ratio": wr, "fill_mass_g": np.nan, "speed_mm_s": np.nan,
             "preload_mN": np.nan, "strain": e, "mean": v, "sd": np.nan if sd is None else sd[i],
             "n": np.nan if n is None else n, "unit": "kPa", "specimen": specimen or "",
             "statistic": "value" if specimen else "mean"} for i, (e, v) in enumerate(zip(STRAINS, values))]


def sim_rows(curves, obs="rice_ball_stress", wr=1.4):
    return pd.DataFrame([{"observable": obs, "water_ratio": wr, "strain": e, "value": v, "unit": "kPa", "seed": k}
                         for k, y in enumerate(curves, start=1) for e, v in zip(STRAINS, y)])


def test_curve_rows_are_validated_with_row_and_column_named():
    ok = validate(pd.DataFrame(curve_rows(np.arange(9.0), specimen="ball1")))
    assert ok["strain"].tolist() == STRAINS.tolist() and (ok["specimen"] == "ball1").all()
    bad = pd.DataFrame(curve_rows(np.arange(9.0), sd=[1.0] * 9, n=5))
    bad.loc[3, "strain"] = np.nan
    with pytest.raises(MeasurementFileError, match=r"data row 4.*'strain'.*curve"):
        validate(bad)
    bad = pd.DataFrame(curve_rows(np.arange(9.0), sd=[1.0] * 9, n=5))
    bad.loc[2, "strain"] = 1.2
    with pytest.raises(MeasurementFileError, match=r"data row 3.*strain 1.2 outside"):
        validate(bad)
    spec = pd.DataFrame(curve_rows(np.arange(9.0), specimen="ball1"))
    spec.loc[0, "sd"] = 0.3
    with pytest.raises(MeasurementFileError, match=r"data row 1.*'sd'.*specimen"):
        validate(spec)
    mod = pd.DataFrame([{"observable": "grain_apparent_modulus", "table": np.nan, "water_ratio": 1.4,
                         "fill_mass_g": np.nan, "speed_mm_s": np.nan, "preload_mN": np.nan, "strain": 0.1,
                         "mean": 70, "sd": 9, "n": 5, "unit": "kPa"}])
    with pytest.raises(MeasurementFileError, match=r"'strain'.*not a curve"):
        validate(mod)


def test_specimens_are_pooled_into_mean_sd_and_n():
    rng = np.random.default_rng(3)
    x = rng.normal(10, 2, size=(4, len(STRAINS)))
    m = validate(pd.DataFrame(sum((curve_rows(row, specimen=f"b{k}") for k, row in enumerate(x)), [])))
    t = measured_table(m).sort_values("strain")
    assert np.allclose(t["mean"], x.mean(axis=0)) and np.allclose(t["sd"], x.std(axis=0, ddof=1))
    assert (t["n"] == 4).all()
    one = validate(pd.DataFrame(curve_rows(x[0], specimen="b0")))
    with pytest.raises(MeasurementFileError, match="one specimen"):
        measured_table(one)


def test_kernel_covariance_recovers_a_known_correlation():
    rng = np.random.default_rng(0)
    sd = np.linspace(1, 3, len(STRAINS))
    cov = sd[:, None] * sd[None, :] * correlation(STRAINS, 0.2, 0.8)
    x = rng.normal(size=(4000, len(STRAINS))) @ np.linalg.cholesky(cov).T
    est, length = kernel_covariance(x, STRAINS)
    assert np.abs(est - cov).max() < 0.1 * cov.max() and 0.1 < length < 0.4
    assert np.allclose(kernel_covariance(x[:1], STRAINS)[0], 0)  # one replicate: nothing to estimate
    assert np.allclose(smooth_sd(np.exp(0.3 + 2 * STRAINS), STRAINS), np.exp(0.3 + 2 * STRAINS))


@pytest.mark.parametrize("n_rep", [2, 3, 5])
def test_smoothed_sds_of_few_replicates_are_not_biased_low(n_rep):
    """The log of a sample sd averages below log sigma (by 0.64 at two replicates, a factor 0.53); the
    smoothed sd, corrected for it, has the true sigma as its geometric mean over many draws."""
    rng = np.random.default_rng(3)
    sigma = np.exp(0.2 + 1.5 * STRAINS)
    logs, raw = [], []
    for _ in range(3000):
        x = sigma * rng.normal(size=(n_rep, len(STRAINS)))
        s = x.std(axis=0, ddof=1)
        logs.append(np.log(smooth_sd(s, STRAINS, n_rep - 1) / sigma))
        raw.append(np.log(smooth_sd(s, STRAINS) / sigma))
    assert abs(np.mean(logs)) < 0.02
    assert np.mean(raw) == pytest.approx(log_sd_bias(n_rep - 1), abs=0.02)
    assert log_sd_bias(1) == pytest.approx(-0.635, abs=1e-3) and abs(log_sd_bias(1e6)) < 1e-5


def _curve_case(rng, shift=0.0, n_spec=6, n_seeds=4, water_ratios=(1.4,)):
    """Curves at ``water_ratios`` (scales 1, 1.5, 2, ...) with one relative scatter: specimens and seeds."""
    meas, sims = [], []
    for k, wr in enumerate(water_ratios):
        truth = (1 + 0.5 * k) * (20 * STRAINS + 5 * STRAINS ** 2)
        cov = np.outer(0.1 * truth, 0.1 * truth) * correlation(STRAINS, 0.3, 0.9)
        lo = np.linalg.cholesky(cov)
        spec = truth + shift * STRAINS + rng.normal(size=(n_spec, len(STRAINS))) @ lo.T
        seeds = truth + rng.normal(size=(n_seeds, len(STRAINS))) @ lo.T
        meas += sum((curve_rows(row, wr=wr, specimen=f"b{j}") for j, row in enumerate(spec)), [])
        sims.append(sim_rows(seeds, wr=wr))
    return validate(pd.DataFrame(meas)), pd.concat(sims, ignore_index=True)


def test_whitened_chi2_is_the_quadratic_form_of_the_curve_covariance():
    meas, sim = _curve_case(np.random.default_rng(1), shift=3.0)
    res, noise = residual_table(meas, sim)
    (block,) = noise.curves
    r = (res.set_index("strain").loc[STRAINS, "simulated"] - res.set_index("strain").loc[STRAINS, "measured"]).to_numpy()
    direct = float(r @ np.linalg.solve(block.cov, r))
    assert (res["zw"] ** 2).sum() == pytest.approx(direct, rel=1e-6)
    assert summarize(res)["chi2_per_dof"] == pytest.approx(direct / len(STRAINS), rel=1e-6)
    assert res["curve"].nunique() == 1 and block.n_sim == 4 and block.n_meas == 6 and block.specimens


def test_curves_of_one_protocol_share_a_relative_scatter():
    """Three curves at the same strains: one pooled coefficient-of-variation profile and correlation,
    so each curve's covariance is the pooled relative one times its own mean; the chi^2 is still the
    quadratic form of the covariance used."""
    meas, sim = _curve_case(np.random.default_rng(5), water_ratios=(1.2, 1.4, 1.6))
    res, noise = residual_table(meas, sim)
    assert len(noise.curves) == 3 and {b.pool_meas for b in noise.curves} == {0}
    rel = [b.cov_meas / np.outer(b.level, b.level) for b in noise.curves]
    assert np.allclose(rel[0], rel[1]) and np.allclose(rel[0], rel[2])
    total = 0.0
    for b in noise.curves:
        rows = res.set_index("row").loc[b.keys]
        r = (rows["simulated"] - rows["measured"]).to_numpy()
        total += float(r @ np.linalg.solve(b.cov, r))
    assert (res["zw"] ** 2).sum() == pytest.approx(total, rel=1e-6)


@pytest.mark.parametrize("water_ratios", [(1.4,), (1.2, 1.4, 1.6)])
def test_the_simulated_null_holds_its_false_alarm_rate_on_curves(water_ratios):
    """Data drawn from the model itself, 120 times: the alarm at alpha 0.05 fires at about 5 %, for one
    curve and for three whose scatter is pooled."""
    rng = np.random.default_rng(7)
    alarms = []
    for k in range(120):
        meas, sim = _curve_case(rng, water_ratios=water_ratios)
        res, noise = residual_table(meas, sim)
        null = null_draws(res, 200, seed=k, noise=noise)
        alarms.append((1 + np.sum(null["chi2"] >= (res["zw"] ** 2).sum())) / 201 < 0.05)
    rate = float(np.mean(alarms))
    print("false-alarm rate at alpha 0.05:", rate)
    assert 0.01 < rate < 0.11, rate  # binomial sd at 5 %: 2 %


def test_score_test_in_whitened_coordinates_finds_a_missing_curve_shift():
    """The measurements carry a shift of 3 x (strain); a candidate that adds strain x s to the model has
    its LM far above the null's max-statistic and its strength near 3; one that moves the curve the
    other way gets LM = 0."""
    meas, sim = _curve_case(np.random.default_rng(2), shift=3.0, n_spec=8, n_seeds=6)
    base, noise = residual_table(meas, sim)
    up = residual_table(meas, sim.assign(value=sim["value"] + 1.0 * sim["strain"]))[0]
    down = residual_table(meas, sim.assign(value=sim["value"] - 1.0 * sim["strain"]))[0]
    t = candidate_scores(base, {"up": up, "down": down}, {"up": 1.0, "down": 1.0}, noise).set_index("candidate")
    assert t.loc["up", "strength_hat"] == pytest.approx(3.0, abs=1.5)
    assert t.loc["down", "LM"] == 0.0
    vec = {"up": base["strain"].to_numpy(float), "down": -base["strain"].to_numpy(float)}
    lm_null = max_score_null(null_draws(base, 2000, 0, noise, vec))
    assert t.loc["up", "LM"] > np.quantile(lm_null, 0.99)


def test_the_simulated_strength_sd_covers_the_true_strength():
    """60 data sets with a shift 3 x strain, 6 specimens and 4 seeds: the strength estimate's sd from
    the simulated null covers the truth at about the nominal rates (the linearised 1/sqrt(H), which
    takes the estimated covariance as exact, is smaller)."""
    rng = np.random.default_rng(11)
    err, sd_sim, sd_lin = [], [], []
    for k in range(60):
        meas, sim = _curve_case(rng, shift=3.0)
        base, noise = residual_table(meas, sim)
        up = residual_table(meas, sim.assign(value=sim["value"] + sim["strain"]))[0]
        t = candidate_scores(base, {"up": up}, {"up": 1.0}, noise).iloc[0]
        err.append(-t["score"] / t["information"] - 3.0)
        sd_lin.append(t["strength_sd"])
        sd_sim.append(null_strength_sd(null_draws(base, 300, k, noise, {"up": base["strain"].to_numpy(float)}), "up"))
    err, sd_sim = np.abs(err), np.array(sd_sim)
    print("coverage at 1 and 2 sd:", np.mean(err < sd_sim), np.mean(err < 2 * sd_sim))
    assert 0.5 < np.mean(err < sd_sim) < 0.85 and np.mean(err < 2 * sd_sim) > 0.85
    assert np.mean(sd_sim) > np.mean(sd_lin)


def test_the_comparison_draws_every_measured_curve(tmp_path):
    meas, sim = _curve_case(np.random.default_rng(9), water_ratios=(1.2, 1.4))
    res, _ = residual_table(meas, sim)
    path = plot_measured_curves(res, tmp_path / "curves.png")
    assert path.stat().st_size > 5000
    assert plot_measured_curves(res[res["curve"] == ""], tmp_path / "none.png") is None


def test_rows_and_curves_keep_apart_what_the_data_keep_apart():
    """(review findings) Two tables giving one observable at one condition are two rows, each scored;
    the same curve from two data sets is two curves; a point without noise (stress 0 at strain 0) is
    left out of its curve, the rest scored whole; a candidate lacking a point of a curve does not stop
    the null."""
    one = {"observable": "rice_ball_void_fraction", "water_ratio": 1.4, "fill_mass_g": 20.0, "speed_mm_s": 10.0,
           "preload_mN": np.nan, "strain": np.nan, "mean": 0.3, "sd": 0.02, "n": 5, "unit": "1"}
    meas = validate(pd.DataFrame([{**one, "table": 3}, {**one, "table": 5, "mean": 0.32}]))
    sim = pd.DataFrame([{"observable": "rice_ball_void_fraction", "water_ratio": 1.4, "fill_mass_g": 20.0,
                         "speed_mm_s": 10.0, "value": v, "seed": k} for k, v in enumerate([0.31, 0.33, 0.29])])
    res, _ = residual_table(meas, sim)
    assert len(res) == 2 and res["row"].nunique() == 2 and res["rw"].notna().all()

    rng = np.random.default_rng(11)
    a, sim = _curve_case(rng)
    b, _ = _curve_case(rng)
    both = validate(pd.concat([a.assign(dataset="lab A"), b.assign(dataset="lab B")], ignore_index=True))
    res, noise = residual_table(both, sim)
    assert len(noise.curves) == 2 and res["zw"].notna().all() and res["curve"].nunique() == 2

    meas, sim = _curve_case(np.random.default_rng(12))
    origin = [pd.DataFrame(curve_rows([0.0] * 9, specimen=f"b{k}")).iloc[:1].assign(strain=0.0) for k in range(6)]
    zero = validate(pd.concat([meas, *origin], ignore_index=True))
    sim0 = pd.concat([sim, pd.DataFrame([{"observable": "rice_ball_stress", "water_ratio": 1.4, "strain": 0.0,
                                          "value": 0.0, "unit": "kPa", "seed": k} for k in range(1, 5)])])
    res, noise = residual_table(zero, sim0)
    (block,) = noise.curves
    assert len(block.strain) == len(STRAINS) and 0.0 not in block.strain
    assert np.isnan(res.loc[res["strain"] == 0.0, "z"]).all() and res.loc[res["strain"] > 0, "zw"].notna().all()
    scored = scored_rows(res)  # the rows the null draws, in its order
    vec = scored["strain"].to_numpy(float).copy()
    vec[scored["strain"].to_numpy() == 0.3] = np.nan
    null = null_draws(res, 50, 0, noise, {"lacks a point": vec})
    assert np.isnan(null["v"]["lacks a point"]).all() and np.isfinite(null["chi2"]).all()
