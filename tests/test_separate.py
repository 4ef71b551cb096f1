"""Naming the test that would tell apart candidates the data cannot: the probe conditions are the
paper's (and extra preloads) less the data's own; the ranking's standard error is the measurement's
and the simulations' noise; end to end, moduli at W/R 1.2 alone fit MoistureHardness and a plugin
that stiffens only drier grains equally, and the diagnosis names the modulus at W/R 1.6 (where the
power law softens the grain and the plugin does nothing) as the test that separates them."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from riceomm.cli import main
from riceomm.compare.evaluate import quick_rows
from riceomm.diagnose.separate import EXTRA_PRELOADS_MN, SEPARATES_SE, describe, probe_measurements, separation
from riceomm.measurements import load_paper_measurements

PLUGIN = str(Path(__file__).parent / "plugins" / "dry_stiffening.py")


def test_probes_are_the_conditions_the_data_lack():
    paper = load_paper_measurements()
    data = paper[(paper["observable"] == "grain_adhesion_force") & (paper["water_ratio"] == 1.4)]
    obs = ["grain_adhesion_force", "grain_apparent_modulus", "rice_ball_inflection_strain_low",
           "rice_ball_inflection_strain_high"]
    p = probe_measurements(paper, data, obs)
    adh = p[p["observable"] == "grain_adhesion_force"]
    # the data's three pull-offs are gone; the other water ratios' stay; extra preloads at every water ratio
    assert not ((adh["water_ratio"] == 1.4) & adh["preload_mN"].isin([40.0, 80.0, 120.0])).any()
    assert len(adh) == 6 + 3 * len(EXTRA_PRELOADS_MN)
    heavy = adh[(adh["water_ratio"] == 1.2) & (adh["preload_mN"] == 200.0)].iloc[0]
    near = paper[(paper["observable"] == "grain_adhesion_force") & (paper["water_ratio"] == 1.2)
                 & (paper["preload_mN"] == 120.0)].iloc[0]
    assert heavy["mean"] == near["mean"]  # the nearest preload's
    rel = np.median(data["sd"] / data["mean"])  # the data's own precision: 0.01/0.07, 0.01/0.10, 0.02/0.12
    assert heavy["sd"] == pytest.approx(rel * heavy["mean"]) and heavy["n"] == 5
    modulus = p[p["observable"] == "grain_apparent_modulus"]  # not in the data: the paper's noise
    assert list(modulus["sd"]) == list(paper.loc[paper["observable"] == "grain_apparent_modulus", "sd"])
    assert set(p["observable"]) == set(obs) and (p["dataset"] == "probe").all()
    quick = p[quick_rows(p)]  # the quick scale pulls off at W/R 1.4 only
    assert set(quick.loc[quick["observable"] == "grain_adhesion_force", "preload_mN"]) == set(EXTRA_PRELOADS_MN)
    left = probe_measurements(paper, paper, obs)  # the paper's own conditions all measured: the extra preloads
    assert set(left["preload_mN"]) == set(EXTRA_PRELOADS_MN) and len(left) == 3 * len(EXTRA_PRELOADS_MN)


def _toy(sim, sim_sd):
    return pd.DataFrame({"row": ["r1", "r2", "r3"], "observable": ["x", "x", "y"], "condition": ["a", "b", "c"],
                         "unit": "kPa", "simulated": sim, "sim_sd": sim_sd, "n_sim": 3.0, "sd": [1.0, 1.0, 2.0],
                         "measured": [10.0, 20.0, 5.0], "n": [4.0, 4.0, 1.0], "role": ["test", "test", "calibration"]})


def test_separation_ranks_by_the_difference_over_its_standard_error():
    a = _toy([10.0, 10.0, 10.0], [0.3, 0.3, 0.0])
    b = _toy([10.1, 13.0, 50.0], [0.6, 0.6, 0.0])
    c = _toy([10.0, 10.4, 10.0], [0.3, 0.3, 0.0])
    t = separation({"A": a, "B": b, "C": c}, ["A", "B", "C"])
    ab = t[t["candidate_b"] == "B"]
    assert list(ab["condition"]) == ["b", "a"]  # the calibration row (r3) is no test
    meas_sd = (1.0 / 20.0) * (10.0 + 13.0) / 2  # the probe's relative sd on the predictions' scale
    se = np.sqrt(meas_sd ** 2 / 4 + 0.3 ** 2 / 3 + 0.6 ** 2 / 3)
    assert ab.iloc[0]["measurement_sd"] == pytest.approx(meas_sd)
    assert ab.iloc[0]["se"] == pytest.approx(se) and ab.iloc[0]["separation_se"] == pytest.approx(3.0 / se)
    text = describe(t)
    assert "x at b would separate A from B (10 vs 13 kPa" in text
    assert f"no virtual test tried separates A from C by {SEPARATES_SE:g} se" in text


def test_diagnosis_names_the_test_that_separates_two_candidates(tmp_path, monkeypatch):
    assert main(["synth", "--effect", "MoistureHardness", "--strength", "1.0", "--targets", "modulus",
                 "--conditions", "water_ratio=1.2", "--seeds", "1", "--sd-scale", "0.2",
                 "--out", str(tmp_path / "data")]) == 0
    out = tmp_path / "diag"
    args = ["diagnose", "--no-paper", "--file", str(tmp_path / "data" / "measurements.csv"), "--targets", "modulus",
            "--seeds", "1", "--no-drift", "--workers", "0", "--plugin", PLUGIN,
            "--candidates", "MoistureHardness,DryStiffening"]
    assert main([*args, "--separate", "modulus", "--out", str(out)]) == 0
    d = json.loads((out / "diagnosis.json").read_text())
    assert [a["candidate"] for a in d["alternatives"]] == ["DryStiffening"]
    top = d["separating_tests"][0]
    assert top["observable"] == "grain_apparent_modulus" and top["condition"] == "W/R 1.6"
    assert top["predicted_a"] < 0.85 * top["predicted_b"]  # the power law softens the wet grain, the plugin not
    data = pd.read_csv(tmp_path / "data" / "measurements.csv").iloc[0]  # a test as precise as the data's own
    sd = data["sd"] / data["mean"] * (top["predicted_a"] + top["predicted_b"]) / 2
    assert top["separation_se"] == pytest.approx(abs(top["predicted_b"] - top["predicted_a"]) / sd)
    assert "grain_apparent_modulus at W/R 1.6 would separate MoistureHardness from DryStiffening" in d["verdict"]
    assert (out / "separating_tests.csv").is_file() and (out / "probe-DryStiffening" / "residuals.csv").is_file()
    assert main([*args, "--separate", "none", "--out", str(tmp_path / "d2")]) == 0
    d2 = json.loads((tmp_path / "d2" / "diagnosis.json").read_text())
    assert "separating_tests" not in d2 and "would separate" not in d2["verdict"]
    assert main([*args, "--separate", "grain_curve", "--out", str(tmp_path / "d3")]) == 2  # not a probe target
    assert main([*args, "--separate", "modulus,,ball", "--out", str(tmp_path / "d3")]) == 2  # an empty item

    def blows_up(*a, **k):
        raise RuntimeError("probe run blew up")

    import riceomm.diagnose.loop as loop
    monkeypatch.setattr(loop, "separating_tests", blows_up)  # a failed probe keeps the diagnosis, and says so
    assert main([*args, "--separate", "modulus", "--out", str(tmp_path / "d4")]) == 0
    d4 = json.loads((tmp_path / "d4" / "diagnosis.json").read_text())
    assert d4["verdict"].startswith("MoistureHardness explains it") and d4["separating_tests"] == []
    assert d4["verdict"].endswith("no separating test named: the probe simulations failed (RuntimeError: probe run "
                                  "blew up)")


def test_blind_scoring_counts_a_name_with_an_alternative_beside_it_apart(tmp_path):
    from riceomm.diagnose.synth import TRUTH, score_case, summarize_cases

    def case(name, hidden, alternatives):
        d = tmp_path / name
        d.mkdir()
        (d / TRUTH).write_text(json.dumps({"hidden": [{"type": hidden, "strength": 1.0}]}))
        result = {"verdict": "A explains it (strength 1)", "alarm": {"alarm": True, "chi2_per_dof": 9.0},
                  "refit": {"candidate": "A", "strength": 1.0, "strength_sd": 0.1, "chi2_per_dof_after": 1.0},
                  "alternatives": [{"candidate": c} for c in alternatives], "ranking": [],
                  "separating_tests": [{"observable": "x", "separation_se": 3.0}] if alternatives else []}
        return score_case(d, result, ["A", "B"])

    cases = [case("alone", "A", []), case("beside", "A", ["B"]), case("outside", "Z", ["B"])]
    assert [c["correct"] for c in cases] == [True, True, False]
    assert cases[1]["not_told_apart_from"] == ["B"] and cases[1]["separating_test"]["observable"] == "x"
    s = summarize_cases(cases, ["A", "B"], "auto", [1])
    assert s["identification_accuracy"] == 1.0 and s["identification_unambiguous"] == 0.5
    assert s["outside_named_with_alternatives"] == 1 and s["outside_library_flagged"] == 0.0


def test_the_verdict_says_whether_another_observable_confirms_the_effect():
    """corroboration(): an observable carrying misfit (chi^2 beyond its 99 % point) that the effect,
    fitted on the rest, predicts confirms it; one that carries it alone does not."""
    from riceomm.diagnose.loop import corroboration, verdict

    quiet = {"held_out": "b", "strength_fitted_without_it": 0.3, "chi2_before": 2.0, "chi2_after": 2.0, "n_rows": 3}
    alone = {"held_out": "a", "strength_fitted_without_it": 0.0, "chi2_before": 236.0, "chi2_after": 236.0, "n_rows": 3}
    text = corroboration([alone, quiet])
    assert "the evidence rests on a alone" in text and "strength is 0" in text
    predicted = {**alone, "strength_fitted_without_it": 0.2, "chi2_after": 45.0}
    assert "confirmed out of sample: fitted without a (strength 0.2), it predicts it (chi^2 236 -> 45)" in \
        corroboration([predicted, quiet])
    two = [alone, {**alone, "held_out": "c"}]
    assert corroboration(two).startswith("; not confirmed out of sample") and corroboration([quiet]) == ""
    ranking = pd.DataFrame([{"candidate": "A", "LM": 50.0, "p_value_corrected": 1e-4, "strength_hat": 1.0}])
    refit = {"strength": 1.0, "misfit_remains": False, "chi2_per_dof_after": 1.0, "held_out": [alone, quiet]}
    assert verdict({"alarm": True}, ranking, refit, 2.0).startswith("A explains it (strength 1); the evidence rests")
