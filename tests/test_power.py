"""What more seeds would show (riceomm/diagnose/power.py): at the seeds used the information is the
score test's own; with more seeds the simulated share of the noise falls, the measurement's stays."""

from __future__ import annotations

import numpy as np
import pytest

from riceomm.compare.core import residual_table
from riceomm.diagnose import candidate_scores
from riceomm.diagnose.power import detectable_with_seeds, information_with_seeds
from riceomm.diagnose.why import scored_rows

from test_curve_noise import _curve_case
from test_shapes import table


def test_single_rows_information_with_more_seeds():
    res = table(np.full(6, 10.5), np.full(6, 20.0), sd=1.0, n=5.0, sim_sd=2.0, n_sim=4)
    raw = np.where(res["observable"] == "a", 1.0, 0.0)  # the candidate moves a by 1 per unit strength
    moved = res.assign(simulated=res["simulated"] + raw)
    t = candidate_scores(res, {"c": moved}, {"c": 1.0}).iloc[0]
    assert information_with_seeds(res, None, raw, 1.0) == pytest.approx(t["information"])
    # 6 rows of a: v = 1/5 + 4/4 at the seeds used, 1/5 + 1/4 with 4x, 1/5 with no simulation noise
    assert information_with_seeds(res, None, raw, 4.0) == pytest.approx(6 / (0.2 + 0.25))
    assert information_with_seeds(res, None, raw, np.inf) == pytest.approx(6 / 0.2)
    d = detectable_with_seeds(res, None, raw, 1.0)
    assert d[4.0] == pytest.approx(np.sqrt(0.45 / 1.2)) and d[np.inf] == pytest.approx(np.sqrt(0.2 / 1.2))


def test_curves_information_with_more_seeds():
    meas, sim = _curve_case(np.random.default_rng(3), n_spec=6, n_seeds=4)
    base, noise = residual_table(meas, sim)
    up = residual_table(meas, sim.assign(value=sim["value"] + sim["strain"]))[0]
    t = candidate_scores(base, {"up": up}, {"up": 1.0}, noise).iloc[0]
    raw = scored_rows(base)["strain"].to_numpy(float)
    h1 = information_with_seeds(base, noise, raw, 1.0)
    assert h1 == pytest.approx(t["information"], rel=1e-6)
    h4, hinf = information_with_seeds(base, noise, raw, 4.0), information_with_seeds(base, noise, raw, np.inf)
    assert h1 < h4 < hinf
    (b,) = noise.curves
    exact = raw @ np.linalg.solve(b.cov_meas / b.n_meas, raw)
    assert hinf == pytest.approx(exact, rel=1e-6)
