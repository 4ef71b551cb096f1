"""The physical scale of a model: its stress unit fitted to the measured grain modulus."""

from __future__ import annotations

import numpy as np

from ..effects import Model
from ..engine import EngineSettings
from ..model.grain import GrainSpec, build_grain
from ..physical import REFERENCE_MODULUS_KPA, PhysicalScale, bead_mass_g_for, sigma_mm_for
from ..virtual.single_grain import apparent_modulus, single_grain_compression


def calibrate(model: Model | None = None, spec: GrainSpec = GrainSpec(), tau_s: float = 0.1,
              engine: EngineSettings | None = None, modulus_kpa: float | None = None) -> PhysicalScale:
    """The scale whose stress unit [kPa] makes the simulated single-grain modulus of ``model`` (every
    effect) at ``spec``'s water ratio equal the measured one (``modulus_kpa``, default the paper's)."""
    model = model or Model()
    e_sim = apparent_modulus(single_grain_compression(build_grain(spec), model, np.linspace(0, 0.1, 6),
                                                      engine=engine or EngineSettings()))
    if not e_sim > 0:
        raise ValueError(f"calibration: the model's grain modulus is {e_sim:.4g} epsilon/sigma^3 (not > 0); "
                         f"no stress unit can be fitted ({model})")
    e_meas = REFERENCE_MODULUS_KPA[spec.water_ratio] if modulus_kpa is None else modulus_kpa
    return PhysicalScale(sigma_mm=sigma_mm_for(spec), stress_kpa=e_meas / e_sim, tau_s=tau_s,
                         bead_mass_g=bead_mass_g_for(spec))
