"""benchmarks/faithfulness_adhesion.py: the setting comparison on known rows, and bad inputs named."""

import importlib.util
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "benchmarks" / "faithfulness_adhesion.py"
spec = importlib.util.spec_from_file_location("faithfulness_adhesion", SCRIPT)
fa = importlib.util.module_from_spec(spec)
spec.loader.exec_module(fa)


def forces(values, preload=40.0):
    return pd.DataFrame([{"preload_mN": preload, "seed": k, "value": v} for k, v in enumerate(values, 1)])


def test_z_against_the_seeds_and_against_the_loops_noise_and_the_shifts_seed_by_seed():
    got = {("base", "quick"): forces([5.0, 5.2, 5.4]), ("base", "full"): forces([6.0, 6.1, 6.2]),
           ("E", "quick"): forces([7.0, 7.3, 7.5]), ("E", "full"): forces([9.0, 9.1, 9.4])}
    t = fa.compare_settings(got, ["quick", "full"], ["base", "E"], {40.0: 2.0}).set_index("model")
    se = np.sqrt(0.2 ** 2 / 3 + 0.1 ** 2 / 3)
    assert t.loc["base", "z"] == pytest.approx((5.2 - 6.1) / se)
    assert t.loc["base", "z_loop"] == pytest.approx((5.2 - 6.1) / np.sqrt(se ** 2 + 4.0))
    dq, df = np.array([2.0, 2.1, 2.1]), np.array([3.0, 3.0, 3.2])  # effect - base, seed by seed
    assert t.loc["E", "shift_quick [mN]"] == pytest.approx(dq.mean())
    assert t.loc["E", "z_shift"] == pytest.approx((dq.mean() - df.mean()) /
                                                  np.sqrt(dq.var(ddof=1) / 3 + df.var(ddof=1) / 3))
    assert np.isnan(t.loc["base", "shift_quick [mN]"])  # the base model has no shift of its own


@pytest.mark.parametrize("argv, msg", [
    (["--seeds", "1"], "--seeds must be >= 2"),
    (["--preloads", "40,x"], "give numbers"), (["--preloads", "-40"], "must be > 0"),
    (["--full", "bogus=1"], r"unknown parameter\(s\) \['bogus'\]"),
    (["--full", "hold_time=-1"], "hold_time=-1.0 is outside"),
    (["--full", "force_hold=maybe"], "give KEY=VALUE"), (["--full", "hold_time"], "give KEY=VALUE"),
    (["--full", "force_hold=1"], "force_hold=1.0 must be true or false"),
    (["--full", "preload=5"], "come from the conditions"),
    (["--effects", "NoSuchEffect"], "unknown \\['NoSuchEffect'\\]"),
])
def test_bad_arguments_are_named_before_any_simulation(argv, msg):
    with pytest.raises(SystemExit, match=msg):
        fa.main(argv)
