"""Firming up a ranking that is not firm (riceomm/diagnose/firmup.py), on tables whose answer is known:
the truth is candidate A, whose shift varies from seed to seed (chaotic runs), against B, exact at
every seed and mostly along the truth. On three seeds the resampling leaves them unfirm (or puts B
first); on 24 the truth is first in every resample. Then `diagnose --firm-up` end to end on those
tables: only the base and the contenders are simulated at the added seeds, the order and the verdict
follow the firm-up, the first round's p-values stay."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from riceomm.compare.core import residual_table, summarize
from riceomm.compare.evaluate import Evaluation
from riceomm.diagnose import loop
from riceomm.diagnose.firmup import comparable_lm, contenders, firm_up_note, firm_up_scores, leading, more_seeds, reorder
from riceomm.diagnose.score import candidate_scores
from riceomm.diagnose.stability import ranking_stability, stability_note
from riceomm.effects import Model

MASSES = np.arange(20.0, 28.0, 1.0)
D_A = 0.04 * np.linspace(0.5, 1.5, len(MASSES))  # the truth: A at strength 1 [1]
D_B = 0.85 * D_A + 0.012 * np.cos(np.arange(len(MASSES)))  # mostly along the truth, partly across
A, B, C = "ContactDamping", "LoadHistoryAdhesion", "PlasticCreep"  # library names for the three shapes
N_SEEDS = 24


def _measurements():
    return pd.DataFrame({"observable": "rice_ball_void_fraction", "table": 3, "water_ratio": 1.4,
                         "fill_mass_g": MASSES, "speed_mm_s": 10.0, "mean": 0.3 + D_A, "sd": 0.004, "n": 5,
                         "unit": "1", "dataset": "paper"})


def _world(rng_seed: int = 26) -> dict:
    """Per seed 1..N_SEEDS (rows) and mass (columns): the base's void fraction and each candidate's
    shift per unit strength; A's shift scatters by 80 % from seed to seed, B's and C's do not (rng seed 26:
    one of the draws whose first three seeds put B first)."""
    rng = np.random.default_rng(rng_seed)
    base = 0.3 + rng.normal(0, 0.01, (N_SEEDS, len(MASSES)))
    return {"base": base, A: D_A * (1 + rng.normal(0, 0.8, (N_SEEDS, 1))),
            B: np.tile(D_B, (N_SEEDS, 1)), C: np.tile(0.02 * np.cos(3 * np.arange(len(MASSES))), (N_SEEDS, 1))}


def _values(world, model: Model, seeds) -> np.ndarray:
    v = world["base"][np.asarray(seeds) - 1].copy()
    for e in model.extra:
        v += float(e.get("strength", 1.0)) * world[e["type"]][np.asarray(seeds) - 1]
    return v


def _sim(values, seeds):
    return pd.DataFrame([{"observable": "rice_ball_void_fraction", "water_ratio": 1.4, "fill_mass_g": m,
                          "speed_mm_s": 10.0, "value": float(values[s, k]), "unit": "1", "seed": seed}
                         for s, seed in enumerate(seeds) for k, m in enumerate(MASSES)])


def _evaluation(world, model: Model, seeds):
    sim = _sim(_values(world, model, seeds), seeds)
    res, noise = residual_table(_measurements(), sim)
    res["role"] = "test"
    summary = {**summarize(res), "not_simulated": [], "dropped_replicates": [], "vanishing_effects": []}
    return Evaluation(model, res, sim, summary, None, list(seeds), noise=noise)


def _scores(world, names, seeds):
    base = _evaluation(world, Model(), seeds)
    moved = {n: _evaluation(world, Model().with_effects({"type": n, "strength": 1.0}), seeds) for n in names}
    r = candidate_scores(base.residuals, {n: e.residuals for n, e in moved.items()}, {n: 1.0 for n in names},
                         base.noise)
    st = ranking_stability(base.residuals, base.simulated, {n: e.simulated for n, e in moved.items()}, 1.0, base.noise)
    return r.merge(st, on="candidate"), base, moved


def test_more_seeds_make_the_truth_first_in_every_resample():
    world = _world()
    first, _, _ = _scores(world, [A, B], [1, 2, 3])
    assert first.iloc[0]["candidate"] == B  # three seeds put the wrong one first,
    assert contenders(first) == [B, A]  # and the resampling says the order is not firm
    _, base, moved = _scores(world, [A, B], list(range(1, N_SEEDS + 1)))
    firm = firm_up_scores(base, moved, 1.0)
    assert list(firm["candidate"]) == [A, B]
    assert firm.iloc[0]["share_ranked_first_firm_up"] == 1.0
    ranking = reorder(first.assign(p_value_corrected=[0.001, 0.002]), firm)
    assert list(ranking["candidate"]) == [A, B]
    assert list(ranking["p_value_corrected"]) == [0.002, 0.001]  # the first round's, carried with the row
    note = firm_up_note(ranking, list(range(1, N_SEEDS + 1)), 3)
    assert f"21 more seeds (24 in all) for {A}, {B}: {A} first in 100 %" in note and note.endswith("a firm order")


def test_contenders_seeds_and_the_note_on_tables():
    r = pd.DataFrame({"candidate": ["X", "Y", "Z"], "LM": [30.0, 20.0, 0.0], "share_ranked_first": [0.6, 0.3, 0.1]})
    assert contenders(r) == ["X", "Y"]  # Z: first in 10 % but no positive LM
    assert contenders(r.assign(share_ranked_first=[0.97, 0.03, 0.0])) == []
    assert contenders(r.assign(share_ranked_first=np.nan)) == []  # one seed: unknown, no firm-up
    assert contenders(r.drop(columns="share_ranked_first")) == []
    # first in every resample, yet the LMs' resampling sds overlap: the paper's data with the mouldings
    paper = pd.DataFrame({"candidate": ["LHA", "MH", "CD", "SSL", "CB"], "LM": [344.2, 67.0, 18.6, 2.45, 0.0],
                          "LM_sd_seeds": [151.9, 0.0, 50.1, 64.8, 51.4], "share_ranked_first": [1.0, 0, 0, 0, 0]})
    assert contenders(paper) == ["LHA", "MH", "CD", "SSL"]  # CB: LM 0 (the wrong sign)
    assert contenders(paper.assign(LM_sd_seeds=[40.0, 0.0, 50.1, 64.8, 51.4])) == []  # 344 - 80 > 67 + 0, 18.6 + 100
    note = stability_note(paper)
    assert "LHA first in 100 %" in note and "within 2 resampling sds of its LM (344 +- 1.5e+02): MH (67 +- 0)" in note
    assert "CB" not in note
    assert more_seeds([1, 2, 3], 4) == [4, 5, 6, 7]
    with pytest.raises(ValueError, match="reserved for the truth"):
        more_seeds([1, 2, 3], 998, limit=1001)
    with pytest.raises(ValueError, match=">= 1"):
        more_seeds([1, 2, 3], 0)
    firm = pd.DataFrame({"candidate": ["Y", "X"], "LM_firm_up": [40.0, 35.0], "share_ranked_first_firm_up": [0.7, 0.3]})
    got = reorder(r, firm)
    assert list(got["candidate"]) == ["Y", "X", "Z"] and np.isnan(got.iloc[2]["LM_firm_up"])
    note = firm_up_note(got, [1, 2, 3, 4, 5], 3)
    assert "Y first in 70 %" in note and "X 30 %" in note and "still not firm" in note
    assert firm_up_note(r, [1, 2, 3], 3) == ""


def test_the_lead_carries_the_firm_up_scores_and_the_contenders_p():
    """Three seeds gave the truth a wrong sign (LM 0, p 1) and another candidate p 0.001: after the
    firm-up names the truth first, the refit and the verdict read its firm-up scores, and the
    contenders' smallest p (they compete for one misfit)."""
    r = pd.DataFrame({"candidate": ["Y", "X", "Z"], "LM": [30.0, 0.0, 1.0], "p_value_corrected": [0.001, 1.0, 0.4],
                      "strength_hat": [2.0, -0.5, 0.1], "strength_sd": [0.3, 0.9, 0.5],
                      "strength_sd_linearised": [0.2, 0.6, 0.4], "chi2_before": 50.0,
                      "chi2_after_predicted": [20.0, 50.0, 49.0]})
    firm = pd.DataFrame({"candidate": ["X", "Y"], "LM_firm_up": [44.0, 25.0], "strength_hat_firm_up": [1.1, 1.8],
                         "strength_sd_firm_up": [0.1, 0.2], "chi2_before_firm_up": 48.0,
                         "chi2_after_predicted_firm_up": [4.0, 23.0], "share_ranked_first_firm_up": [1.0, 0.0]})
    got = reorder(r, firm)
    lead = leading(got)
    assert lead["candidate"] == "X" and lead["LM"] == 44.0 and lead["strength_hat"] == 1.1
    assert lead["strength_sd"] == lead["strength_sd_linearised"] == 0.1 and lead["chi2_after_predicted"] == 4.0
    assert lead["p_value_corrected"] == 0.001  # Y's, the contenders' smallest; Z is not a contender
    assert got.iloc[0]["p_value_corrected"] == 1.0  # the table keeps the first round's
    assert [comparable_lm(row) for _, row in got.iterrows()] == [44.0, 25.0, 1.0]
    plain = leading(r)  # no firm-up: the row as it is
    assert plain["candidate"] == "Y" and plain["LM"] == 30.0 and plain["p_value_corrected"] == 0.001


@pytest.fixture
def fake_simulations(monkeypatch):
    """diagnose() with the tables above instead of simulations; records (model, seeds) per evaluation."""
    world, calls = _world(), []

    def evaluate(m, meas, targets, seeds, *a, **k):
        calls.append((tuple(d["type"] for d in m.extra), tuple(seeds)))
        return _evaluation(world, m, seeds)

    monkeypatch.setattr(loop, "evaluate", evaluate)
    monkeypatch.setattr(loop, "ModelBatches", lambda *a, **k: SimpleNamespace(run=lambda models: 0))
    return calls


def test_diagnose_firms_up_the_contenders_only_and_the_verdict_follows(tmp_path, fake_simulations):
    first = loop.diagnose(Model(), _measurements(), [A, B, C], ["molding"], [1, 2, 3], tmp_path / "plain", None,
                          drift=False, separate=(), refit=False, log=lambda *a: None)
    assert first["ranking"][0]["candidate"] == B and "firm_up" not in first
    assert first["verdict"].startswith(f"something outside the candidate list remains: {B} helps")  # no refit
    assert f"the ranking is not firm: resampling the seeds puts {B} first" in first["verdict"]
    fake_simulations.clear()
    r = loop.diagnose(Model(), _measurements(), [A, B, C], ["molding"], [1, 2, 3], tmp_path / "firm", None,
                      drift=False, separate=(), refit=False, log=lambda *a: None, firm_up=N_SEEDS - 3)
    all_seeds = tuple(range(1, N_SEEDS + 1))
    at_more = sorted(names for names, seeds in fake_simulations if seeds == all_seeds)
    assert at_more == [(), (A,), (B,)]  # the base and the two contenders; C (never first) is not rerun
    assert r["firm_up"]["contenders"] == [B, A] and r["firm_up"]["seeds"] == list(all_seeds)
    assert [row["candidate"] for row in r["ranking"]] == [A, B, C]
    plain = {row["candidate"]: row for row in first["ranking"]}
    for row in r["ranking"]:  # the first round's scores and p-values are kept beside the firm-up's
        assert row["LM"] == pytest.approx(plain[row["candidate"]]["LM"])
        assert row["p_value_corrected"] == plain[row["candidate"]]["p_value_corrected"]
    assert r["verdict"].startswith(f"something outside the candidate list remains: {A} helps")
    assert r["verdict"].endswith(f"(24 in all) for {A}, {B}: {A} first in 100 % of the resamples, a firm order")
    table = pd.read_csv(tmp_path / "firm" / "firm_up.csv")
    assert list(table["candidate"]) == [A, B]
    saved = json.loads((tmp_path / "firm" / "diagnosis.json").read_text())
    assert saved["firm_up"]["scores"][0]["candidate"] == A
    fake_simulations.clear()
    fitted = loop.diagnose(Model(), _measurements(), [A, B, C], ["molding"], [1, 2, 3], tmp_path / "refit", None,
                           drift=False, separate=(), log=lambda *a: None, firm_up=N_SEEDS - 3)
    assert fitted["refit"]["candidate"] == A  # the firm-up's lead is refitted, from its firm-up strength
    assert fitted["refit"]["strength_path"][0] == pytest.approx(fitted["firm_up"]["scores"][0]["strength_hat_firm_up"])
    assert fitted["refit"]["seeds"] == list(all_seeds)  # on all the firm-up's seeds, against the base on them
    assert fitted["refit"]["chi2_per_dof_after"] < 0.01 * fitted["refit"]["chi2_per_dof_before"]
    assert fitted["verdict"].startswith(f"{A} explains it")  # three seeds alone name B (the first diagnosis)
    fake_simulations.clear()
    firm = loop.diagnose(Model(), _measurements(), [A, C], ["molding"], [1, 2, 3], tmp_path / "firm-already", None,
                         drift=False, separate=(), refit=False, log=lambda *a: None, firm_up=5)
    assert firm["firm_up"]["contenders"] == [] and "not needed" in firm["firm_up"]["note"]
    assert all(seeds == (1, 2, 3) for _, seeds in fake_simulations)  # nothing simulated at more seeds
