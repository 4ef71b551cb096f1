"""benchmarks/faithfulness_molding.py: the size comparison on known rows, and bad inputs named."""

import importlib.util
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "benchmarks" / "faithfulness_molding.py"
spec = importlib.util.spec_from_file_location("faithfulness_molding", SCRIPT)
fm = importlib.util.module_from_spec(spec)
spec.loader.exec_module(fm)


def rows(values, obs="rice_ball_void_fraction", mass=20.0):
    return pd.DataFrame([{"observable": obs, "fill_mass_g": mass, "value": v, "seed": k}
                         for k, v in enumerate(values, 1)])


def test_z_is_the_difference_over_both_seed_spreads():
    t = fm.compare_sizes(rows([0.30, 0.32, 0.34]), rows([0.20, 0.22, 0.24, 0.26]))
    r = t.iloc[0]
    se = np.sqrt(0.02 ** 2 / 3 + np.var([0.20, 0.22, 0.24, 0.26], ddof=1) / 4)
    assert r["z"] == pytest.approx((0.32 - 0.23) / se) and r["n_quick"] == 3 and r["n_full"] == 4


@pytest.mark.parametrize("argv, msg", [(["--seeds", "1"], "--seeds must be >= 2"),
                                       (["--masses", "20,x"], "give numbers"), (["--speed", "0"], "must be > 0")])
def test_bad_arguments_are_named(argv, msg):
    with pytest.raises(SystemExit, match=msg):
        fm.main(argv)
