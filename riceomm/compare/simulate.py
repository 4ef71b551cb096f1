"""Simulate the observables of the measurements with a chosen model (virtual lab tests).

A *target* is an observable with a method to simulate it (ForceBalance's idea): each entry of
``TARGETS`` takes the model, the physical scale, the conditions to simulate and replicate seeds,
and returns long rows ``observable, <conditions>, value, unit, seed`` in the measurement's unit.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from ..analysis.curves import inflection_point
from ..engine import EngineSettings
from ..model.grain import GrainSpec, build_grain
from ..physical import PhysicalScale


@dataclass
class ModelSpec:
    """The model under test: the paper's parameters plus optional extra effects (plugins)."""

    K: float = 100.0
    epsilon: float = 1.0
    cutoff: float = 2.5
    extra_effects: list = field(default_factory=list)

    def to_dict(self):
        return {"K": self.K, "epsilon": self.epsilon, "cutoff": self.cutoff, "extra_effects": self.extra_effects}


def simulate_modulus(model: ModelSpec, scale: PhysicalScale, conditions: pd.DataFrame, seeds, out_dir, engine, log):
    """Apparent grain modulus [kPa] per water ratio (quasi-static: deterministic, one replicate)."""
    from ..virtual.single_grain import apparent_modulus, single_grain_compression

    rows = []
    for wr in sorted(conditions["water_ratio"].dropna().unique()):
        grain = build_grain(GrainSpec(water_ratio=float(wr)))
        e = apparent_modulus(single_grain_compression(grain, model.K, np.linspace(0, 0.1, 6), platform=engine.platform))
        rows.append({"observable": "grain_apparent_modulus", "water_ratio": float(wr),
                     "value": float(scale.stress_kPa(e)), "unit": "kPa", "seed": 0})
    return rows


def simulate_ball_inflection(model: ModelSpec, scale, conditions, seeds, out_dir, engine, log, quick=True):
    """Inflection strain of the rice-ball compression curve (the core protocol), per seed."""
    from ..protocols.compression import CompressionSpec, RunConfig, run_compression
    from ..protocols.sweep import load_system

    grain, packing = load_system("quick8" if quick else "paper27")
    comp = CompressionSpec(compression_rate=0.2, total_steps=3500, output_interval=250, max_strain=0.5) if quick \
        else CompressionSpec(compression_rate=0.005, total_steps=400_000, output_interval=1000, max_strain=0.8)
    rows, frames = [], []
    for seed in seeds:
        cfg = RunConfig(name=f"seed{seed}", K=model.K, epsilon=model.epsilon, cutoff=model.cutoff, seed=seed,
                        grain=grain, packing=replace(packing, seed=seed), compression=comp, engine=engine,
                        extra_effects=list(model.extra_effects))
        df = run_compression(cfg, Path(out_dir) / "ball" / cfg.name, packing_cache=Path(out_dir) / "packings",
                             log=log, progress=False)
        df["stress [kPa]"] = scale.stress_kPa(df["stress_zz [epsilon/sigma^3]"])
        frames.append(df)
        ip = inflection_point(df["strain"], df["stress [kPa]"])
        if ip is None:
            log(f"rice-ball compression seed {seed}: no inflection point in the curve")
            continue
        rows.append({"observable": "rice_ball_inflection_strain", "value": ip[0], "unit": "1", "seed": seed})
    return rows, pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
