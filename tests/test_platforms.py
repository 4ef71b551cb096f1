"""Reference and CPU platforms agree on energies and forces of the same configuration."""

from __future__ import annotations

import numpy as np
import openmm
import pytest

from riceomm.effects import GrainHardness, LJAdhesion
from riceomm.model.assembly import build_system
from riceomm.platforms import make_context, get_platform

from conftest import PLATFORMS


def _state(asm, platform):
    system = build_system(asm, [GrainHardness(K=100.0), LJAdhesion(epsilon=1.5)])
    ctx = make_context(system, openmm.VerletIntegrator(0.001), platform)
    ctx.setPositions(asm.positions)
    st = ctx.getState(getEnergy=True, getForces=True)
    return st.getPotentialEnergy()._value, st.getForces(asNumpy=True)._value


@pytest.mark.skipif("CPU" not in PLATFORMS, reason="CPU platform not in this OpenMM build")
def test_reference_and_cpu_agree(small_packing):
    asm, _ = small_packing
    e_ref, f_ref = _state(asm, "Reference")
    e_cpu, f_cpu = _state(asm, "CPU")
    # CPU computes forces in single precision (~1e-7 relative per term; sums of ~1e4 terms)
    assert e_cpu == pytest.approx(e_ref, rel=1e-5, abs=1e-4)
    scale = np.sqrt((f_ref**2).sum(axis=1).mean())
    assert np.abs(f_cpu - f_ref).max() < 1e-4 * max(scale, 1.0) * 10


def test_unknown_platform_is_named():
    with pytest.raises(ValueError, match="platform='Quantum'"):
        get_platform("Quantum")
