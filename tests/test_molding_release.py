"""benchmarks/molding_release.py: its variants of the release, their seed-by-seed differences, bad inputs named."""

import importlib.util
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from riceomm.virtual.molding import RELEASE_RATE, compression_rate

SCRIPT = Path(__file__).resolve().parent.parent / "benchmarks" / "molding_release.py"
spec = importlib.util.spec_from_file_location("molding_release", SCRIPT)
mr = importlib.util.module_from_spec(spec)
spec.loader.exec_module(mr)


def test_variants_are_the_release_settings_they_name():
    assert mr.variant_params("default", 1.0) == {}
    assert mr.variant_params("version1", 1.0) == {"release_rate": pytest.approx(compression_rate(1.0, 0.1))}
    assert compression_rate(10.0, 0.1) == pytest.approx(RELEASE_RATE)
    assert mr.variant_params("version1", 10.0) is None          # version 1 at 10 mm/s is the default
    assert mr.variant_params("version1", 10.0, tau_s=2.0) == {"release_rate": pytest.approx(1.0)}
    assert mr.variant_params("fast-lid", 1.0) == {"release_rate": 4 * RELEASE_RATE}
    assert mr.variant_params("long", 1.0) == {"release_time": 40.0}
    with pytest.raises(ValueError, match="unknown variant 'slow'"):
        mr.variant_params("slow", 1.0)


def test_differences_are_paired_seed_by_seed_against_the_default():
    rng = np.random.default_rng(1)
    packing = rng.normal(0.2, 0.02, 3)  # one packing per seed, shared by the variants
    runs = pd.DataFrame([{"speed [mm/s]": 10.0, "fill_mass [g]": 20.0, "variant": v, "seed": s + 1,
                          "void_fraction": packing[s] + shift + 0.001 * s, "released": float(v != "default"),
                          "release_duration": 10.0, "release_end_stress": 0.1, "molding_stress": 2.0, "run_s": 30.0}
                         for v, shift in (("default", 0.0), ("fast-lid", 0.03)) for s in range(3)])
    t = mr.summarize(runs, {(10.0, 20.0): 0.01}).set_index("variant")
    assert t.loc["fast-lid", "minus_default [1]"] == pytest.approx(0.03)
    assert t.loc["fast-lid", "over_measured_se"] == pytest.approx(3.0)
    own = packing + 0.001 * np.arange(3)
    assert t.loc["fast-lid", "void_sd [1]"] == pytest.approx(np.std(own, ddof=1))  # the packings' spread ...
    assert np.isnan(t.loc["fast-lid", "z"])                  # ... cancels in the pairs (no spread left)
    assert np.isnan(t.loc["default", "minus_default [1]"])
    assert t.loc["fast-lid", "released [fraction]"] == 1.0 and t.loc["default", "end_stress / molding_stress"] == pytest.approx(0.05)


def test_bad_options_are_named(capsys):
    with pytest.raises(SystemExit, match="--variants 'default,bogus'"):
        mr.main(["--variants", "default,bogus"])
    with pytest.raises(SystemExit, match="--seeds must be >= 2"):
        mr.main(["--seeds", "1"])
    with pytest.raises(SystemExit, match="--speeds"):
        mr.main(["--speeds", "0"])
