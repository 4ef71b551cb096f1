"""The diagnosis on data with a hidden effect, blind: `synth` writes grain moduli of a truth model (a
hidden library effect, none, or a plugin effect outside the candidates) with the truth kept apart;
`blind` diagnoses each set from its measurements alone and then scores it against the truth. The score
test's algebra is checked on a linear toy."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from riceomm.cli import main
from riceomm.diagnose import candidate_scores, held_out_check, sensitivity_rows

PLUGIN = str(Path(__file__).parent / "plugins" / "wet_stiffening.py")  # wetter grains harder: not a candidate


def three_sets(strength: str) -> dict:
    """synth options of the three blind cases: a hidden library effect, a null set, an outside effect."""
    return {"hidden": ["--effect", "MoistureHardness", "--strength", strength], "null": ["--effect", "none"],
            "outside": ["--plugin", PLUGIN, "--effect", "WetStiffening"]}


def blind_cases(tmp_path, sets) -> tuple[dict, dict]:
    """Run `blind` on the synth folders ``sets`` under ``tmp_path``; (summary, cases by folder name)."""
    assert main(["blind", *(str(tmp_path / n) for n in sets), "--plugin", PLUGIN,
                 "--candidates", "MoistureHardness,SoftSurfaceLayer", "--out", str(tmp_path / "blind")]) == 0
    s = json.loads((tmp_path / "blind" / "blind.json").read_text())
    return s, {Path(c["dataset"]).name: c for c in s["cases"]}


def test_blind_on_a_hidden_effect_a_null_set_and_an_effect_outside_the_library(tmp_path, capsys):
    sets = three_sets("0.6")
    for name, how in sets.items():
        assert main(["synth", *how, "--targets", "modulus", "--seeds", "1", "--sd-scale", "0.2",
                     "--out", str(tmp_path / name)]) == 0
        truth = json.loads((tmp_path / name / "truth.json").read_text())
        meas = pd.read_csv(tmp_path / name / "measurements.csv")
        assert len(meas) == 3 and "strength" not in " ".join(meas.columns)  # the truth is not in the data
        assert (truth["hidden"] == []) == (name == "null")
    s, cases = blind_cases(tmp_path, sets)
    hidden = cases["hidden"]
    assert hidden["named"] == "MoistureHardness" and hidden["alarm"]
    assert hidden["strength_recovered"] == pytest.approx(0.6, abs=0.1)
    assert hidden["chi2_per_dof_after"] < 0.05 * hidden["chi2_per_dof_before"]
    assert not cases["null"]["alarm"] and cases["null"]["named"] is None
    assert cases["outside"]["alarm"] and cases["outside"]["named"] is None
    assert cases["outside"]["verdict"].startswith("something outside the candidate list remains")
    assert s["identification_accuracy"] == 1.0 and s["false_alarm_rate"] == 0.0 and s["outside_library_flagged"] == 1.0


def test_bad_inputs_of_the_loop_commands(tmp_path):
    assert main(["synth", "--effect", "Nosuch", "--out", str(tmp_path / "x")]) == 2
    assert main(["blind", str(tmp_path), "--out", str(tmp_path / "b")]) == 2          # not a synth folder
    assert main(["diagnose", "--candidates", "Nosuch", "--targets", "modulus"]) == 2
    assert main(["diagnose", "--step", "0", "--targets", "modulus"]) == 2
    assert main(["diagnose", "--firm-up", "-1", "--targets", "modulus", "--out", str(tmp_path / "f")]) == 2
    assert main(["diagnose", "--firm-up", "31", "--targets", "modulus", "--out", str(tmp_path / "f")]) == 2
    assert main(["diagnose", "--seeds", "990", "--firm-up", "10", "--targets", "modulus",
                 "--out", str(tmp_path / "f")]) == 2                # would reach the synthetic truth's seeds
    assert not (tmp_path / "f").exists()
    assert main(["diagnose", "--targets", "grain_curve"]) == 2        # the paper has no curve to score
    assert main(["synth", "--effect", "none", "--targets", "grain_curve", "--specimens", "1",
                 "--out", str(tmp_path / "s")]) == 2
    assert main(["synth", "--effect", "none", "--targets", "ball_curve", "--seeds", "1",
                 "--out", str(tmp_path / "s1")]) == 2               # one packing is one specimen
    assert main(["calibrate", "--no-paper", "--out", str(tmp_path / "c")]) == 2  # nothing to fit, no data


def test_score_test_on_a_linear_toy():
    """Simulated = truth - 3 J (a missing strength 3): the score finds s = 3 and the full chi^2 drop;
    a candidate that pushes the wrong way gets LM = 0; the held-out fit predicts the left-out rows."""
    rng = np.random.default_rng(4)
    k = 12
    jac = rng.uniform(0.5, 2.0, k)
    meas = rng.normal(10, 1, k)
    base = pd.DataFrame({"observable": np.repeat(["a", "b", "c"], 4), "condition": [str(i) for i in range(k)],
                         "measured": meas, "sd": 0.1, "n": 1.0, "simulated": meas - 3 * jac, "sim_sd": 0.0,
                         "n_sim": 1, "role": "test"})
    base["row"] = base["observable"] + " | " + base["condition"]  # residual_table's row key
    good = base.assign(simulated=base["simulated"] + 0.5 * jac)
    wrong = base.assign(simulated=base["simulated"] - 0.5 * jac)
    t = candidate_scores(base, {"good": good, "wrong": wrong}, {"good": 0.5, "wrong": 0.5}).set_index("candidate")
    chi2 = float(((3 * jac) ** 2 / 0.01).sum())
    assert t.loc["good", "strength_hat"] == pytest.approx(3.0)
    assert t.loc["good", "LM"] == pytest.approx(chi2)
    assert t.loc["good", "chi2_after_predicted"] == pytest.approx(0.0, abs=1e-6)
    assert t.loc["wrong", "LM"] == 0.0 and t.loc["wrong", "p_value"] == 1.0 and t.loc["wrong", "sign"] == "-"
    assert t.loc["good", "fraction_of_misfit_explained"] == pytest.approx(1.0)
    assert t.loc["good", "p_value_corrected"] == pytest.approx(min(1.0, 2 * t.loc["good", "p_value"]))
    held = held_out_check(sensitivity_rows(base, good, 0.5))
    assert (held["chi2_after"] < 1e-6 * held["chi2_before"]).all()


def test_calibrate_adds_the_hidden_effect_and_refuses_one_that_soaks_up_nothing(tmp_path, capsys):
    """Synthetic modulus data with MoistureHardness at strength 0.6: calibrate recovers it within its
    uncertainty, the training and held-out errors fall to noise and the rule accepts it; a second
    call adding SoftSurfaceLayer (no effect on one grain) builds on that version and is refused."""
    assert main(["synth", "--effect", "MoistureHardness", "--strength", "0.6", "--targets", "modulus", "--seeds", "1",
                 "--sd-scale", "0.2", "--out", str(tmp_path / "data")]) == 0
    out = tmp_path / "cal"
    args = ["calibrate", "--file", str(tmp_path / "data" / "measurements.csv"), "--no-paper", "--seeds", "1",
            "--out", str(out)]
    assert main([*args, "--effects", "MoistureHardness"]) == 0
    r = json.loads((out / "calibration.json").read_text())
    (p,) = r["parameters"]
    assert p["name"] == "MoistureHardness.strength" and 0 < p["sd"] < 0.5
    assert abs(p["value"] - 0.6) < 2 * p["sd"] + 0.05, p
    assert r["held_out_groups"] == ["grain_apparent_modulus @ W/R 1.6"]  # the stated default split
    h = pd.read_csv(out / "history.csv")
    assert list(h["version"]) == ["base", "MoistureHardness"] and list(h["accepted"]) == [True, True]
    assert h["chi2_per_dof_train"].iloc[1] < 3 and h["chi2_per_dof_held_out"].iloc[1] < 3
    assert h["chi2_per_dof_held_out"].iloc[0] > 10 * h["chi2_per_dof_held_out"].iloc[1]
    assert h["BIC"].iloc[1] < h["BIC"].iloc[0] - 10
    assert main([*args, "--effects", "SoftSurfaceLayer"]) == 0
    h = pd.read_csv(out / "history.csv")
    assert list(h["version"])[-1] == "MoistureHardness + SoftSurfaceLayer" and not h["accepted"].iloc[-1]
    assert "refused" in h["decision"].iloc[-1]
    assert (out / "history.png").stat().st_size > 1000
    assert main([*args, "--effects", "Nosuch"]) == 2
    assert main([*args, "--effects", "MoistureHardness,MoistureHardness"]) == 2
    assert main([*args, "--effects", "MoistureHardness", "--fit", "K,K"]) == 2
    assert main([*args, "--effects", "MoistureHardness", "--holdout", "water_ratio=9"]) == 2
    assert main([*args, "--effects", "MoistureHardness", "--holdout", "water_ratio=1.2",
                 "--holdout", "water_ratio=1.6"]) == 2  # one condition twice: refused, not the last kept


def test_blind_on_single_grain_curves_names_the_hidden_effect_and_its_drift(tmp_path):
    """Measured stress-strain curves (single grains at three water ratios, 8 specimens each, correlated
    along the strain): a hidden MoistureHardness is named first and recovered within its uncertainty,
    the drift check sees K drift with the water ratio, the error falls to noise; on a null set nothing
    is added; a hidden effect outside the candidates (wetter grains harder) leaves a misfit."""
    sets = three_sets("1.0")
    for name, how in sets.items():
        assert main(["synth", *how, "--targets", "grain_curve", "--seeds", "1", "--specimens", "8",
                     "--sd-scale", "0.5", "--out", str(tmp_path / name)]) == 0
    meas = pd.read_csv(tmp_path / "hidden" / "measurements.csv")
    assert set(meas["observable"]) == {"grain_compression_stress"} and meas["specimen"].nunique() == 8
    s, cases = blind_cases(tmp_path, sets)
    hidden = cases["hidden"]
    assert hidden["named"] == "MoistureHardness" and hidden["alarm"]
    assert abs(hidden["strength_recovered"] - 1.0) < 3 * hidden["strength_sd"] + 0.05, hidden
    assert hidden["chi2_per_dof_after"] < 2.0 < hidden["chi2_per_dof_before"]
    drift = pd.read_csv(tmp_path / "blind" / "set0" / "drift.csv").set_index(["parameter", "variable"])
    assert drift.loc[("K", "water_ratio"), "p_value"] < 0.01
    shifts = pd.read_csv(tmp_path / "blind" / "set0" / "base_shifts.csv")
    assert set(shifts["parameter"]) == {"K", "epsilon"} and shifts["p_value_corrected"].between(0, 1).all()
    assert not cases["null"]["alarm"] and cases["null"]["named"] is None
    assert cases["outside"]["alarm"] and cases["outside"]["named"] is None


def test_calibrate_fits_the_stress_scale_instead_of_the_anchor(tmp_path):
    """Grain moduli 30 % above the base model's at every water ratio (another rice, or a load cell off by
    30 %). The anchored unit (the paper's 70 kPa at W/R 1.4) leaves every row off; --fit stress_scale
    recovers the factor within its sd, scores the anchor row like the others, and the training and
    held-out errors fall to noise."""
    assert main(["synth", "--effect", "none", "--targets", "modulus", "--seeds", "1", "--sd-scale", "0.2",
                 "--out", str(tmp_path / "data")]) == 0
    f = tmp_path / "data" / "measurements.csv"
    d = pd.read_csv(f)
    d["mean"] *= 1.3
    d["sd"] *= 1.3
    d.to_csv(f, index=False)
    out = tmp_path / "cal"
    assert main(["calibrate", "--file", str(f), "--no-paper", "--seeds", "1", "--fit", "stress_scale",
                 "--holdout", "water_ratio=1.6", "--out", str(out)]) == 0
    r = json.loads((out / "calibration.json").read_text())
    (p,) = r["parameters"]
    assert p["name"] == "stress_scale" and 0 < p["sd"] < 0.1 and abs(p["value"] - 1.3) < 3 * p["sd"], p
    assert "grain_apparent_modulus @ W/R 1.4" in r["training_groups"]  # the anchor row is scored now
    h = pd.DataFrame(r["history"])
    assert h["chi2_per_dof_train"].iloc[0] > 50 and h["chi2_per_dof_train"].iloc[1] < 3
    assert h["chi2_per_dof_held_out"].iloc[1] < 3 < h["chi2_per_dof_held_out"].iloc[0]
    assert main(["calibrate", "--file", str(f), "--no-paper", "--out", str(out / "x")]) == 2  # nothing to fit


def test_an_implied_strength_beyond_the_stated_plausible_range_is_reported_not_dropped():
    """plausibility() reads the class's plausible_strength with 2 sd of slack; a plugin that states none
    says so; the verdict names the candidate and adds the caution by the same rule (it never drops it)."""
    import pandas as pd
    from riceomm.diagnose.loop import plausibility, verdict
    from riceomm.effects import Effect

    class _NoRange(Effect, register=False):
        pass

    assert plausibility("PlasticCreep", 29.0, 1.0) == (10.0, "no")
    assert plausibility("PlasticCreep", 11.0, 1.0) == (10.0, "yes")  # 11 - 2 sd reaches 10
    assert plausibility("LoadHistoryAdhesion", 2.6, 0.14) == (10.0, "yes")
    assert _NoRange.plausible_strength is None
    ranking = pd.DataFrame([{"candidate": "PlasticCreep", "p_value_corrected": 1e-4}])
    alarm = {"alarm": True}
    text = verdict(alarm, ranking, {"strength": 29.0, "misfit_remains": False, "chi2_per_dof_after": 1.0}, 2.0)
    assert text.startswith("PlasticCreep explains it (strength 29)") and "outside the 0-10" in text
    # the verdict and the ranking use one rule: 11 +- 1 reaches 10 within 2 sd, so no caution; 13 +- 1 does not
    refit = {"strength": 11.0, "strength_sd": 1.0, "misfit_remains": False, "chi2_per_dof_after": 1.0}
    assert "caution" not in verdict(alarm, ranking, refit, 2.0)
    assert "caution: strength 13 +- 1" in verdict(alarm, ranking, {**refit, "strength": 13.0}, 2.0)
    text = verdict(alarm, ranking, {"strength": 3.0, "misfit_remains": False, "chi2_per_dof_after": 1.0}, 2.0)
    assert text == "PlasticCreep explains it (strength 3)"
    # a refit that leaves a misfit at an implausible strength says so too (the paper's moulding data:
    # SoftSurfaceLayer refitted to 110)
    left = {"strength": 110.0, "strength_sd": 5.0, "misfit_remains": True, "chi2_per_dof_after": 16.3}
    text = verdict(alarm, ranking, left, 2.0)
    assert text.startswith("something outside the candidate list remains: PlasticCreep helps") and \
        "caution: strength 110 +- 5 lies outside the 0-10" in text
    assert "caution" not in verdict(alarm, ranking, {**left, "strength": 3.0}, 2.0)


def test_a_refusal_says_when_the_held_out_rows_cannot_see_the_effect(tmp_path):
    """The rule is unchanged (BIC and held-out fall); a version whose held-out chi^2 is identical to
    the reference's while its training chi^2 moved gets the reason in its decision."""
    from riceomm.diagnose.calibrate import _append_history

    def v(name, key, c_tr, ho, k):
        return {"version": name, "model_key": key, "chi2_train": c_tr, "chi2_per_dof_train": c_tr / 4,
                "chi2_per_dof_held_out": ho, "BIC": c_tr + k * 1.386, "k": k}

    h = _append_history(tmp_path, [v("base", "a", 80.0, 5.0964, 1), v("+X", "b", 16.0, 5.0964, 2)])
    d = h.set_index("version").loc["+X", "decision"]
    assert h.set_index("version").loc["+X", "accepted"] in (False, "False")
    assert "refused" in d and "cannot test it" in d
    h = _append_history(tmp_path, [v("+Y", "c", 16.0, 2.0, 2)])  # the held-out rows moved: accepted, no note
    d = h.set_index("version").loc["+Y", "decision"]
    assert "accepted" in d and "cannot test" not in d


def test_synth_on_a_condition_grid_with_a_hidden_effects_own_parameter(tmp_path):
    """--conditions water_ratio=1.3,1.5 writes the moduli at those water ratios with the relative sd
    of the nearest paper row; --param n=4 sets the hidden effect's exponent (in truth.json), and a drier
    grain comes out stiffer; bad grids and parameters are refused with the option named."""
    out = tmp_path / "grid"
    assert main(["synth", "--effect", "MoistureHardness", "--param", "n=4", "--conditions", "water_ratio=1.3,1.5",
                 "--targets", "modulus", "--seeds", "1", "--sd-scale", "0", "--out", str(out)]) == 0
    m = pd.read_csv(out / "measurements.csv").set_index("water_ratio")
    assert sorted(m.index) == [1.3, 1.5] and set(m["observable"]) == {"grain_apparent_modulus"}
    assert m.loc[1.3, "mean"] > m.loc[1.5, "mean"] > 0
    truth = json.loads((out / "truth.json").read_text())
    assert truth["hidden"][0]["n"] == 4.0 and truth["conditions"] == {"water_ratio": [1.3, 1.5]}
    base = ["synth", "--targets", "modulus", "--seeds", "1", "--out", str(tmp_path / "bad")]
    assert main([*base, "--effect", "MoistureHardness", "--conditions", "water_ratio=1.8"]) == 2
    assert main([*base, "--effect", "MoistureHardness", "--conditions", "nosuch=1"]) == 2
    assert main([*base, "--effect", "MoistureHardness", "--conditions", "water_ratio=a"]) == 2
    assert main([*base, "--effect", "MoistureHardness", "--param", "n=x"]) == 2
    assert main([*base, "--effect", "MoistureHardness", "--param", "nosuch=1"]) == 2
    assert main([*base, "--effect", "none", "--param", "n=4"]) == 2
    assert main([*base, "--effect", "MoistureHardness", "--param", "strength=2"]) == 2  # that is --strength
    assert main([*base, "--effect", "MoistureHardness", "--param", "n=3", "--param", "n=4"]) == 2  # twice
    assert main([*base, "--effect", "MoistureHardness", "--conditions", "water_ratio=1.3",
                 "--conditions", "water_ratio=1.5"]) == 2  # one column twice
    assert main([*base, "--effect", "MoistureHardness", "--conditions", "water_ratio=1.3,1.3"]) == 2  # a value twice
    assert not (tmp_path / "bad" / "measurements.csv").exists()


def test_a_candidate_the_data_cannot_tell_from_the_best_is_named_beside_it():
    """alternatives(): significant and within TOLD_APART_CHI2 of the best's chi^2 drop; the verdict says
    so; one further away, or not significant, is not named."""
    import pandas as pd
    from riceomm.diagnose.loop import TOLD_APART_CHI2, alternatives, verdict

    ranking = pd.DataFrame([
        {"candidate": "A", "LM": 50.0, "p_value_corrected": 1e-4, "strength_hat": 1.0},
        {"candidate": "B", "LM": 50.0 - TOLD_APART_CHI2 / 2, "p_value_corrected": 1e-4, "strength_hat": 2.0},
        {"candidate": "C", "LM": 50.0 - 2 * TOLD_APART_CHI2, "p_value_corrected": 1e-4, "strength_hat": 3.0},
        {"candidate": "D", "LM": 49.5, "p_value_corrected": 0.5, "strength_hat": 4.0}])
    alt = alternatives(ranking)
    assert [a["candidate"] for a in alt] == ["B"] and alt[0]["delta_LM"] == TOLD_APART_CHI2 / 2
    text = verdict({"alarm": True}, ranking, {"strength": 1.0, "misfit_remains": False, "chi2_per_dof_after": 1.0},
                   2.0)
    assert text.startswith("A explains it (strength 1)") and "do not tell it apart from B" in text
    assert "C (" not in text and "D (" not in text
    assert alternatives(ranking.iloc[[0, 2]]) == []


def test_a_base_parameter_off_is_scored_two_sided_and_named_as_a_recalibration():
    """base_shifts(): the toy's misfit is K off by -30 (sensitivity J per unit K): the shift, the refitted
    value and the full chi^2 drop are found whichever way K moved, p against its own simulated null;
    the verdict appends the recalibration where it explains about as much as the best candidate."""
    from riceomm.diagnose.loop import BASE, base_shifts, verdict
    from riceomm.diagnose.why import null_draws

    rng = np.random.default_rng(5)
    k = 12
    jac = rng.uniform(0.01, 0.03, k)  # per unit K
    meas = rng.normal(10, 1, k)
    base = pd.DataFrame({"observable": np.repeat(["a", "b", "c"], 4), "condition": [str(i) for i in range(k)],
                         "measured": meas, "sd": 0.1, "n": 5.0, "simulated": meas + 30 * jac, "sim_sd": 0.1,
                         "n_sim": 3, "role": "test"})
    base["row"] = base["observable"] + " | " + base["condition"]
    base["z"] = (base["simulated"] - base["measured"]) / np.sqrt(0.1 ** 2 / 5 + 0.1 ** 2 / 3)
    up = base.assign(simulated=base["simulated"] + 10 * jac)  # K + 10
    flat = base.assign(simulated=base["simulated"] + 1e-9 * jac)  # epsilon: moves nothing
    null = null_draws(base, 2000, 0, None, {BASE + "K": 10 * jac, BASE + "epsilon": 1e-9 * jac})
    t = base_shifts(base, {"K": up, "epsilon": flat}, {"K": 10.0, "epsilon": 0.1},
                    {"K": "epsilon/rad^2", "epsilon": "epsilon"}, {"K": 100.0, "epsilon": 1.0}, null)
    row = t.set_index("parameter").loc["K"]
    assert row["shift"] == pytest.approx(-30.0, rel=1e-6) and row["refitted"] == pytest.approx(70.0, rel=1e-6)
    se2 = 0.1 ** 2 / 5 + 0.1 ** 2 / 3
    assert row["LM"] == pytest.approx(float(((30 * jac) ** 2 / se2).sum()), rel=1e-6)
    assert row["p_value_corrected"] < 0.001 and t.iloc[0]["parameter"] == "K"
    recs = t.to_dict(orient="records")
    ranking = pd.DataFrame([{"candidate": "A", "LM": row["LM"] - 1.0, "p_value_corrected": 1e-4, "strength_hat": 1.0}])
    refit = {"strength": 1.0, "misfit_remains": False, "chi2_per_dof_after": 1.0}
    text = verdict({"alarm": True}, ranking, refit, 2.0, recs)
    assert text.startswith("A explains it") and "recalibration fits about as well: K = 70" in text
    assert "removes 100 % of the misfit" in text
    wild = [{**recs[0], "shift": -60.0, "refitted": 40.0}]  # beyond the linearised step's reach: a clue only
    text = verdict({"alarm": True}, ranking, refit, 2.0, wild)
    assert "recalibration fits" not in text
    assert verdict({"alarm": True}, ranking, refit, 2.0, [{**recs[0], "shift": -130.0, "refitted": -30.0}]) == \
        "A explains it (strength 1)"  # a negative K: nothing said
    assert "moving K alone would remove 100 % of the misfit (linearised), but by -60 %" in text
    far = ranking.assign(LM=row["LM"] + 100.0)  # the candidate explains far more: no clause
    assert "recalibration" not in verdict({"alarm": True}, far, refit, 2.0, recs)
    assert "recalibration" not in verdict({"alarm": False, "p_value": 0.5}, ranking, None, 2.0, recs)


def _toy_evaluation(f_of_s, target: float = 2.0):
    """evaluate_at for secant_refit: three rows measured at ``target`` (sd 0.1, n 1), simulated at
    f(s); chi^2/dof = mean((f - target) / 0.1)^2."""
    from types import SimpleNamespace

    def at(s, k):
        f = f_of_s(s)
        res = pd.DataFrame({"row": ["a", "b", "c"], "observable": "x", "role": "test", "measured": target,
                            "simulated": f, "sd": 0.1, "n": 1, "sim_sd": 0.0, "n_sim": 1})
        return f"model at {s:g}", SimpleNamespace(residuals=res, summary={"chi2_per_dof": ((f - target) / 0.1) ** 2})
    return at


def test_a_secant_step_that_raises_the_misfit_is_not_taken():
    """secant_refit on a response that turns past s = 1 (f = s, then 1 - 5 (s - 1)): from s = 0.5 the
    chord proposes 2.0, where the misfit is worse; the fit stays at 0.5 and says so. On a saturating
    response (f = 2 s / (1 + s)) every step lowers the misfit and is taken."""
    from riceomm.diagnose.loop import secant_refit

    base = _toy_evaluation(lambda s: 0.0)(0.0, 0)[1].residuals
    turning = _toy_evaluation(lambda s: s if s <= 1 else 1 - 5 * (s - 1))
    fit = secant_refit(0.5, 0.01, 1.0, base, None, turning)
    assert fit["path"] == [0.5, 2.0] and fit["step_not_taken"] == 2.0
    assert fit["strength"] == 0.5 and fit["model"] == "model at 0.5"
    assert fit["path_chi2_per_dof"] == pytest.approx([225.0, 3600.0])
    saturating = _toy_evaluation(lambda s: 2 * s / (1 + s), target=1.6)
    fit = secant_refit(1.0, 0.01, 1.0, base, None, saturating, steps=2)
    chi2 = fit["path_chi2_per_dof"]
    assert fit["step_not_taken"] is None and len(fit["path"]) == 3 and chi2[0] > chi2[1] > chi2[2]
    assert fit["strength"] == fit["path"][-1] > fit["path"][1] > 1.0
