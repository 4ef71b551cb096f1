"""benchmarks/adhesion_hold.py: the hold figures of a known trace, and bad inputs named."""

import importlib.util
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "benchmarks" / "adhesion_hold.py"
spec = importlib.util.spec_from_file_location("adhesion_hold", SCRIPT)
ah = importlib.util.module_from_spec(spec)
spec.loader.exec_module(ah)


def test_hold_figures_of_a_servo_stepping_at_its_clip():
    n = 8
    trace = pd.DataFrame({"phase": ["approach"] + ["hold"] * n + ["pull"],
                          "plunger_force [epsilon/sigma]": [0.0] + [90.0, 110.0] * (n // 2) + [0.0],
                          "plunger_z [sigma]": [0.0] + list(0.01 * np.arange(n)) + [0.0],
                          "kinetic_temperature [epsilon/k_B]": [1.0] + [2.0] * (n // 2) + [4.0] * (n // 2) + [3.0]})
    f = ah.hold_figures(trace, preload=100.0, set_temperature=2.0)
    assert f["force_mean_over_preload"] == pytest.approx(1.0)
    assert f["force_sd_over_mean"] == pytest.approx(np.std([90.0, 110.0] * 4, ddof=1) / 100.0)
    assert f["steps_at_clip"] == 1.0
    assert (f["T_hold_first_half"], f["T_hold_second_half"], f["T_pull"]) == (1.0, 2.0, 1.5)


@pytest.mark.parametrize("argv", [["--seeds", "0"], ["--preload-mn", "-1"], ["--hold-time", "0"]])
def test_bad_arguments_exit_before_any_run(argv):
    with pytest.raises(SystemExit, match="adhesion_hold.py"):
        ah.main(argv)
