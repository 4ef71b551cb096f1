"""The ranking's firmness under a resampling of the seeds (riceomm/diagnose/stability.py), on tables
whose answer is known: a candidate whose sensitivity does not depend on the seed is first in every
resample; two candidates of one mean sensitivity, one of them noisy from seed to seed, swap places;
the same tables and seed give the same numbers; the verdict's clause follows the shares."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from riceomm.compare.core import residual_table
from riceomm.diagnose.score import candidate_scores
from riceomm.diagnose.stability import ranking_stability, stability_note

MASSES = [20.0, 22.0, 24.0, 26.0, 28.0]
SEEDS = [1, 2, 3]


def _measurements():
    """Five void fractions rising with the fill mass (a trend the candidates follow more or less)."""
    return pd.DataFrame({"observable": "rice_ball_void_fraction", "table": 3, "water_ratio": 1.4,
                         "fill_mass_g": MASSES, "speed_mm_s": 10.0, "mean": 0.4 + np.array([0, .02, .04, .06, .08]),
                         "sd": 0.02, "n": 5, "unit": "1", "dataset": "paper"})


def _sim(values):
    """values: (seeds, masses) void fractions -> a replicate table."""
    return pd.DataFrame([{"observable": "rice_ball_void_fraction", "water_ratio": 1.4, "fill_mass_g": m,
                          "speed_mm_s": 10.0, "value": float(values[s, k]), "unit": "1", "seed": seed}
                         for s, seed in enumerate(SEEDS) for k, m in enumerate(MASSES)])


def _case():
    rng = np.random.default_rng(7)
    base = 0.3 + rng.normal(0, 0.01, (3, 5))
    firm = base + 0.05 * np.array([1.2, 1.1, 1, 0.9, 0.8])  # the same shift at every seed
    # a shift closer to the data's trend, but noisy from seed to seed: on these seeds its LM is
    # Firm's to 1 %, so the seeds decide which is first
    noisy = base + 0.05 * np.array([0.5, 0.75, 1, 1.25, 1.5]) + rng.normal(0, 0.02, (3, 5))
    across = base + 0.05 * np.array([1, -1, 1, -1, 1])  # moves the rows apart, not towards the data
    return base, {"Firm": firm, "Noisy": noisy, "Across": across}


def test_a_seed_independent_sensitivity_is_first_in_every_resample_and_noise_makes_a_tie():
    base, cands = _case()
    meas = _measurements()
    res, noise = residual_table(meas, _sim(base))
    moved = {n: _sim(v) for n, v in cands.items()}
    st = ranking_stability(res, _sim(base), {"Firm": moved["Firm"], "Across": moved["Across"]}, 1.0, noise, draws=200)
    st = st.set_index("candidate")
    assert st.loc["Firm", "share_ranked_first"] == 1.0 and st.loc["Across", "share_ranked_first"] == 0.0
    # Firm's sensitivity is exact at every seed: its LM moves only with the base's own resampled mean
    lm = candidate_scores(res, {n: residual_table(meas, m)[0] for n, m in moved.items()}, {n: 1.0 for n in moved},
                          noise).set_index("candidate")["LM"]
    assert st.loc["Firm", "LM_sd_seeds"] < 0.5 * lm["Firm"]
    both = ranking_stability(res, _sim(base), {"Firm": moved["Firm"], "Noisy": moved["Noisy"]}, 1.0, noise,
                             draws=200).set_index("candidate")
    assert both["share_ranked_first"].sum() == 1.0
    assert 0.05 <= both.loc["Noisy", "share_ranked_first"] <= 0.95  # one mean shift: the seeds decide
    assert both.loc["Noisy", "LM_sd_seeds"] > 2 * both.loc["Firm", "LM_sd_seeds"]
    again = ranking_stability(res, _sim(base), {"Firm": moved["Firm"], "Noisy": moved["Noisy"]}, 1.0, noise,
                              draws=200).set_index("candidate")
    pd.testing.assert_frame_equal(both, again)  # seeded


def test_one_seed_gives_no_number_and_the_note_follows_the_shares():
    base, cands = _case()
    meas = _measurements()
    one = _sim(base)[lambda d: d["seed"] == 1]
    res, noise = residual_table(meas, one)
    st = ranking_stability(res, one, {"Firm": _sim(cands["Firm"])[lambda d: d["seed"] == 1]}, 1.0, noise)
    assert st["LM_sd_seeds"].isna().all() and st["share_ranked_first"].isna().all()
    ranking = pd.DataFrame({"candidate": ["A", "B", "C"], "LM": [30.0, 20.0, 1.0],
                            "share_ranked_first": [0.6, 0.38, 0.02]})
    note = stability_note(ranking)
    assert "A first in 60 %" in note and "B 38 %" in note and "C" not in note
    assert stability_note(ranking.assign(share_ranked_first=[0.97, 0.03, 0.0])) == ""
    assert stability_note(ranking.drop(columns="share_ranked_first")) == ""


def test_the_benchmark_recomputes_a_diagnosis_folder_and_refuses_another(tmp_path, capsys):
    import importlib.util
    import json
    from pathlib import Path

    spec = importlib.util.spec_from_file_location("rs", Path(__file__).parents[1] / "benchmarks" / "ranking_stability.py")
    rs = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(rs)
    base, cands = _case()
    res, noise = residual_table(_measurements(), _sim(base))
    (tmp_path / "base").mkdir()
    res.to_csv(tmp_path / "base" / "residuals.csv", index=False)
    _sim(base).to_csv(tmp_path / "base" / "simulated.csv", index=False)
    for name in ("Firm", "Noisy"):
        (tmp_path / f"candidate-{name}").mkdir()
        _sim(cands[name]).to_csv(tmp_path / f"candidate-{name}" / "simulated.csv", index=False)
    out = tmp_path / "st.json"
    assert rs.main([str(tmp_path), "--draws", "200", "--json", str(out)]) == 0
    got = {r["candidate"]: r for r in json.loads(out.read_text())["rows"]}
    direct = ranking_stability(res, _sim(base), {n: _sim(cands[n]) for n in ("Firm", "Noisy")}, 1.0, noise,
                               draws=200).set_index("candidate")
    for name in ("Firm", "Noisy"):
        assert got[name]["share_ranked_first"] == direct.loc[name, "share_ranked_first"]
    assert "replicate 3" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="no diagnosis folder"):
        rs.main([str(tmp_path / "nothing")])


def test_with_every_replicate_drawn_the_lm_is_the_rankings():
    """The resampling recomputes the ranking's own LM: with each replicate drawn once, the means are
    the residual table's and the LM is candidate_scores' to round-off."""
    from riceomm.compare.core import condition_key
    from riceomm.diagnose.score import _rows
    from riceomm.diagnose.stability import _means, _per_seed, row_labels

    base, cands = _case()
    meas = _measurements()
    res, noise = residual_table(meas, _sim(base))
    b = _rows(res)
    rows, keys, measured = list(zip(b["observable"], condition_key(b))), list(b["row"]), b["measured"].to_numpy(float)
    bv = _per_seed(_sim(base))
    labels = row_labels(bv, rows)
    every = np.arange(len(SEEDS))
    np.testing.assert_allclose(_means(bv, rows, every, labels), b["simulated"], rtol=1e-12)
    r = noise.whiten(keys, _means(bv, rows, every, labels) - measured)
    ref = candidate_scores(res, {n: residual_table(meas, _sim(v))[0] for n, v in cands.items()},
                           {n: 1.0 for n in cands}, noise).set_index("candidate")["LM"]
    for name, v in cands.items():
        j = noise.whiten(keys, _means(_per_seed(_sim(v)), rows, every, labels) - measured) - r
        g, h = float(np.sum(j * r)), float(np.sum(j * j))
        assert (g * g / h if g < 0 else 0.0) == pytest.approx(ref[name], rel=1e-9, abs=1e-12), name
