"""Full-size checks, excluded from the default run (``pytest -m slow``): minutes to hours."""

from __future__ import annotations

import json

import numpy as np
import pytest

from riceomm.engine import EngineSettings
from riceomm.protocols.sweep import Protocol
from riceomm.protocols.compression import run_compression

pytestmark = pytest.mark.slow


def test_paper_size_packing_and_first_steps(tmp_path):
    """Simulation 1, K = 100, at the paper's size: packing within 0.01 of 30 %, 2000 compression steps."""
    cfg = [c for c in Protocol("sim1").configs(EngineSettings(platform="CPU"), overrides={"total_steps": 2000})
           if c.K == 100.0][0]
    df = run_compression(cfg, tmp_path / "run", packing_cache=tmp_path / "packings", log=print, progress=False)
    info = json.loads((tmp_path / "run" / "run.json").read_text())
    assert abs(info["packing"]["free_volume_measured"] - 0.30) <= 0.01
    assert info["n_grains"] == 27 * info["replicate_z"]
    assert info["n_beads_per_grain"] == 125
    assert np.all(np.isfinite(df["stress_zz [epsilon/sigma^3]"]))
