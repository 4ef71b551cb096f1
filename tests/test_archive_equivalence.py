"""benchmarks/archive_equivalence.py: two sets of archived runs, equivalent or not, on known curves."""

import importlib.util
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "benchmarks" / "archive_equivalence.py"
spec = importlib.util.spec_from_file_location("archive_equivalence", SCRIPT)
ae = importlib.util.module_from_spec(spec)
spec.loader.exec_module(ae)


def runs(shift=0.0, seeds=(1, 2, 3), value=500.0, end=0.8):
    """stress = 100 e^3 + seed offset (sd 1 between seeds) + shift; coordination 6 + 8 e."""
    rows = []
    for k, s in enumerate(seeds):  # offsets -1, 0, +1 whatever the seed numbers
        for e in np.linspace(0, end, 81):
            rows.append({"strain": e, ae.STRESS: 100 * e ** 3 + (k - 1) + shift,
                         "coordination_number": 6 + 8 * e + 0.1 * (k - 1), "value": value, "seed": s})
    return pd.DataFrame(rows)


def test_a_shift_within_the_seed_spread_passes_and_one_beyond_it_fails():
    same = ae.equivalence(runs(), runs(0.5, seeds=(4, 5, 6)))["500"]
    assert same["stress_zz [epsilon/sigma^3]"]["rms_difference_of_means"] == pytest.approx(0.5, abs=1e-9)
    assert same["stress_zz [epsilon/sigma^3]"]["bound_2se"] == pytest.approx(2 * np.sqrt(2 / 3), abs=1e-9)
    assert same["equivalent"]
    off = ae.equivalence(runs(), runs(3.0))["500"]
    assert not off["stress_zz [epsilon/sigma^3]"]["equivalent"] and off["coordination_number [1]"]["equivalent"]
    assert not off["equivalent"]


def test_grid_ends_at_the_shortest_run_and_bad_inputs_are_named(tmp_path):
    short = ae.equivalence(runs(), runs(end=0.5))["500"]
    assert short["strain_grid_end"] == pytest.approx(0.5)
    with pytest.raises(SystemExit, match="the reference has 1 seed"):
        ae.equivalence(runs(seeds=(1,)), runs())
    with pytest.raises(SystemExit, match="not in both sets"):
        ae.equivalence(runs(), runs(), values=[1000.0])
    with pytest.raises(SystemExit, match="no such archive"):
        ae.load(str(tmp_path / "none.csv.gz"))
    runs().to_csv(tmp_path / "a.csv.gz", index=False)
    assert ae.main(["--reference", str(tmp_path / "a.csv.gz"), "--variant", str(tmp_path / "a.csv.gz"),
                    "--out", str(tmp_path / "o.json")]) == 0
    assert (tmp_path / "o.json").is_file()
