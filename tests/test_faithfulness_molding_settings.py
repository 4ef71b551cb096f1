"""benchmarks/faithfulness_molding_settings.py: the models it compares, its run times per setting, bad inputs named."""

import importlib.util
from pathlib import Path

import pandas as pd
import pytest

from riceomm.compare.simulate import setting_tag

SCRIPT = Path(__file__).resolve().parent.parent / "benchmarks" / "faithfulness_molding_settings.py"
spec = importlib.util.spec_from_file_location("faithfulness_molding_settings", SCRIPT)
fs = importlib.util.module_from_spec(spec)
spec.loader.exec_module(fs)


def test_the_models_are_the_base_the_drift_checks_and_each_candidate_at_the_score_tests_step():
    m = fs.models_to_compare(["LoadHistoryAdhesion", "PlasticCreep"], drift=True)
    assert list(m) == ["base", "K x 1.1", "epsilon x 1.1", "LoadHistoryAdhesion", "PlasticCreep"]
    assert m["K x 1.1"].K == pytest.approx(1.1 * m["base"].K) and m["K x 1.1"].epsilon == m["base"].epsilon
    assert m["LoadHistoryAdhesion"].names()[-1] == "LoadHistoryAdhesion"
    assert m["LoadHistoryAdhesion"].to_dict()["effects"][0]["strength"] == 1.0
    assert list(fs.models_to_compare([], drift=False)) == ["base"]


def test_run_seconds_are_each_settings_own_runs():
    tag = setting_tag({"dt": 0.004})
    runs = pd.DataFrame({"out_dir": ["/w/molding/m/wr1.4_m20_v10/seed1-s5", f"/w/molding/m/wr1.4_m20_v10{tag}/seed1-s5",
                                     f"/w/molding/m/wr1.4_m28_v10{tag}/seed2-s6"],
                         "started_at": [0.0, 0.0, 10.0], "finished_at": [40.0, 12.0, 24.0]})
    assert fs.run_seconds(runs, {}) == pytest.approx(40.0)
    assert fs.run_seconds(runs, {"dt": 0.004}) == pytest.approx(13.0)


@pytest.mark.parametrize("argv, msg", [
    (["--seeds", "1"], "--seeds must be >= 2"), (["--masses", "20,x"], "give numbers"),
    (["--speed", "0"], "must be > 0"), (["--other", "bogus=1"], r"unknown parameter\(s\) \['bogus'\]"),
    (["--other", "dt=-1"], "dt=-1.0 is outside"), (["--other", "fill_mass_g=20"], "come from the conditions"),
    (["--other", "dt"], "give KEY=VALUE"), (["--effects", "NoSuchEffect"], "unknown"),
])
def test_bad_arguments_are_named_before_any_simulation(argv, msg):
    with pytest.raises(SystemExit, match=msg):
        fs.main(argv)
