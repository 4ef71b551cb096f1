"""The diagnosis on data with a hidden effect: synthetic grain moduli made by a truth model with an effect
the tested model lacks. The alarm rings, the hidden effect ranks first, its refitted strength is near
the truth's and the misfit falls; on data of the model itself nothing rings. The score test's algebra
is checked on a linear toy."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from riceomm.cli import main
from riceomm.compare.evaluate import evaluate
from riceomm.diagnose import candidate_scores, held_out_check, sensitivity_rows
from riceomm.effects import Model, load_plugin
from riceomm.engine import EngineSettings
from riceomm.measurements import load_paper_measurements

SD_KPA = 2.0


def synthetic_moduli(truth: Model, tmp_path) -> str:
    """The truth model's grain moduli at the paper's three water ratios, sd 2 kPa, n = 5, as a measurement file."""
    meas = load_paper_measurements()
    ev = evaluate(truth, meas, ["modulus"], [1], tmp_path / "truth", EngineSettings(platform="CPU"), log=lambda *a: None)
    sim = ev.simulated
    rows = [{"observable": "grain_apparent_modulus", "table": "", "water_ratio": r["water_ratio"], "fill_mass_g": "",
             "speed_mm_s": "", "preload_mN": "", "mean": r["value"], "sd": SD_KPA, "n": 5, "unit": "kPa"}
            for _, r in sim.iterrows()]
    path = tmp_path / "synthetic.csv"
    pd.DataFrame(rows).to_csv(path, index=False)
    return str(path)


def test_hidden_moisture_effect_is_found_refitted_and_the_error_falls(tmp_path, capsys):
    truth = Model(effects=[{"type": "MoistureHardness", "strength": 0.6}])
    data = synthetic_moduli(truth, tmp_path)
    assert main(["diagnose", "--no-paper", "--file", data, "--targets", "modulus", "--seeds", "1",
                 "--candidates", "MoistureHardness,SoftSurfaceLayer,PlasticCreep", "--out", str(tmp_path / "d"),
                 "--format", "json"]) == 0
    d = json.loads((tmp_path / "d" / "diagnosis.json").read_text())
    assert d["alarm"]["alarm"]
    assert d["ranking"][0]["candidate"] == "MoistureHardness" and d["ranking"][0]["p_value"] < 1e-3
    assert all(r["LM"] < 1e-6 for r in d["ranking"][1:])  # they do not move the grain's modulus
    assert d["refit"]["strength"] == pytest.approx(0.6, abs=0.1)
    assert d["refit"]["chi2_per_dof_after"] < 0.05 * d["refit"]["chi2_per_dof_before"]
    assert d["verdict"].startswith("MoistureHardness explains it")


def test_no_alarm_on_the_models_own_data(tmp_path):
    data = synthetic_moduli(Model(), tmp_path)
    assert main(["diagnose", "--no-paper", "--file", data, "--targets", "modulus", "--seeds", "1",
                 "--candidates", "MoistureHardness", "--out", str(tmp_path / "d"), "--format", "json"]) == 0
    d = json.loads((tmp_path / "d" / "diagnosis.json").read_text())
    assert not d["alarm"]["alarm"] and d["ranking"][0]["p_value"] > 0.05
    assert d["verdict"].startswith("no missing effect is needed")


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


def test_an_effect_outside_the_candidates_is_not_claimed(tmp_path):
    """Data made with a plugin effect the candidates do not contain (wetter grains harder): the alarm
    rings, MoistureHardness would need a negative strength (unphysical, LM 0), and the verdict says a
    misfit remains."""
    plugin = str(Path(__file__).parent / "plugins" / "wet_stiffening.py")
    load_plugin(plugin)
    data = synthetic_moduli(Model(effects=[{"type": "WetStiffening"}]), tmp_path)
    assert main(["diagnose", "--no-paper", "--file", data, "--targets", "modulus", "--seeds", "1",
                 "--candidates", "MoistureHardness,SoftSurfaceLayer", "--out", str(tmp_path / "d"),
                 "--format", "json"]) == 0
    d = json.loads((tmp_path / "d" / "diagnosis.json").read_text())
    assert d["alarm"]["alarm"]
    moist = next(r for r in d["ranking"] if r["candidate"] == "MoistureHardness")
    assert moist["sign"] == "-" and moist["LM"] == 0.0
    assert d["verdict"].startswith("something outside the candidate list remains")
