"""The physical scale of a model: its stress unit fitted to the measured grain modulus."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..effects import Model
from ..engine import EngineSettings
from ..model.grain import GrainSpec, build_grain
from ..physical import REFERENCE_MODULUS_KPA, PhysicalScale, bead_mass_g_for, sigma_mm_for
from ..virtual.single_grain import apparent_modulus, single_grain_compression


@lru_cache(maxsize=256)
def grain_modulus(model: Model, water_ratio: float, engine: EngineSettings) -> float:
    """Apparent modulus [epsilon/sigma^3] of the model's grain at ``water_ratio`` (quasi-static, deterministic:
    cached per model key, water ratio and engine, so the calibration and the modulus target share it)."""
    grain = build_grain(GrainSpec(water_ratio=float(water_ratio)))
    return apparent_modulus(single_grain_compression(grain, model, np.linspace(0, 0.1, 6), engine=engine))


@lru_cache(maxsize=256)
def grain_curve(model: Model, water_ratio: float, strains: tuple, engine: EngineSettings) -> list[tuple]:
    """(strain, stress [epsilon/sigma^3]) of the model's grain at ``water_ratio`` compressed through
    ``strains`` (quasi-static from strain 0, deterministic: cached like :func:`grain_modulus`)."""
    grain = build_grain(GrainSpec(water_ratio=float(water_ratio)))
    path = np.unique(np.concatenate([np.linspace(0, max(strains), 1 + int(np.ceil(max(strains) / 0.02))), strains]))
    curve = single_grain_compression(grain, model, path, engine=engine)
    stress = np.interp(strains, curve["strain"], curve["stress [epsilon/sigma^3]"])
    return list(zip(strains, stress.tolist()))


def calibrate(model: Model | None = None, spec: GrainSpec = GrainSpec(), tau_s: float = 0.1,
              engine: EngineSettings | None = None, modulus_kpa: float | None = None) -> PhysicalScale:
    """The scale whose stress unit [kPa] makes the simulated single-grain modulus of ``model`` (every
    effect) at ``spec``'s water ratio equal the measured one (``modulus_kpa``, default the paper's)."""
    model = model or Model()
    if spec != GrainSpec(water_ratio=spec.water_ratio):  # not the standard grain: no cache
        e_sim = apparent_modulus(single_grain_compression(build_grain(spec), model, np.linspace(0, 0.1, 6),
                                                          engine=engine or EngineSettings()))
    else:
        e_sim = grain_modulus(model, spec.water_ratio, engine or EngineSettings())
    if not e_sim > 0:
        raise ValueError(f"calibration: the model's grain modulus is {e_sim:.4g} epsilon/sigma^3 (not > 0); "
                         f"no stress unit can be fitted ({model})")
    if modulus_kpa is None and spec.water_ratio not in REFERENCE_MODULUS_KPA:
        raise ValueError(f"calibration at water_ratio={spec.water_ratio:g}: the paper measured the grain modulus "
                         f"only at {sorted(REFERENCE_MODULUS_KPA)}; give the measured modulus [kPa]")
    e_meas = REFERENCE_MODULUS_KPA[spec.water_ratio] if modulus_kpa is None else modulus_kpa
    return PhysicalScale(sigma_mm=sigma_mm_for(spec), stress_kpa=e_meas / e_sim, tau_s=tau_s,
                         bead_mass_g=bead_mass_g_for(spec))
