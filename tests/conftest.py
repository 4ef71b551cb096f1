"""Shared fixtures. Every random source is seeded; packings are built once per test session."""

from __future__ import annotations

import os

import numpy as np
import pytest

from riceomm.engine import EngineSettings
from riceomm.model.grain import GrainSpec, build_grain
from riceomm.model.packing import PackingSpec
from riceomm.protocols.packing import pack
from riceomm.effects import GrainHardness, LJAdhesion
from riceomm.platforms import available_platforms

def _plugin_mark():
    """Skip where riceomm's C++ plugin cannot be built (no compiler), except in CI (CI=true), where
    a plugin that fails to compile must fail the run instead of skipping its tests."""
    from riceomm.kernels import plugin

    in_ci = os.environ.get("CI", "").lower() in ("1", "true", "yes")
    return pytest.mark.skipif(not plugin.available() and not in_ci,
                              reason=f"C++ plugin unavailable: {plugin.unavailable_reason()}")


#: Platforms to compare: Reference always; CPU where present (it is on every PyPI build).
PLATFORMS = [p for p in ("Reference", "CPU") if p in available_platforms()]


requires_plugin = _plugin_mark()


def force_context(force, n, platform="Reference", box=None):
    """A Context of ``n`` unit-mass particles holding only ``force`` (box [sigma]: periodic edges)."""
    import openmm
    from riceomm.model.assembly import set_box
    from riceomm.platforms import make_context

    s = openmm.System()
    for _ in range(n):
        s.addParticle(1.0)
    if box is not None:
        set_box(s, box)
    s.addForce(force)
    return make_context(s, openmm.VerletIntegrator(0.001), platform)


def energy_forces(ctx, x, groups=None):
    """Energy [epsilon] and forces [epsilon/sigma] (n, 3) at positions x [sigma] (optionally of some groups)."""
    ctx.setPositions(np.asarray(x, dtype=float))
    kw = {} if groups is None else {"groups": groups}
    st = ctx.getState(getEnergy=True, getForces=True, **kw)
    return st.getPotentialEnergy()._value, st.getForces(asNumpy=True)._value


def assert_finite_difference_forces(ctx, x, f, particles=None, h=1e-6, rel=1e-6, abs=1e-6):
    """Force components f [epsilon/sigma] of ``particles`` (default all) at x [sigma] equal the
    central difference of the energy, step h [sigma]."""
    for p in range(len(x)) if particles is None else particles:
        for d in range(3):
            xp, xm = x.copy(), x.copy()
            xp[p, d] += h
            xm[p, d] -= h
            fd = -(energy_forces(ctx, xp)[0] - energy_forces(ctx, xm)[0]) / (2 * h)
            assert f[p, d] == pytest.approx(fd, rel=rel, abs=abs), (p, d)


def final_positions(asm, effects, settings, seed, steps):
    """Positions [sigma] after ``steps`` Langevin steps of a fresh Simulation (make_simulation)."""
    from riceomm.engine import make_simulation

    sim = make_simulation(asm, effects, settings, seed=seed)
    sim.step(steps)
    return sim.context.getState(getPositions=True).getPositions(asNumpy=True)._value


class PointModel:
    """Minimal stand-in for a GrainAssembly: n free beads, given exclusions and angles."""

    def __init__(self, n, excluded=(), angles=()):
        self.n_particles = n
        self._excl = np.asarray(excluded, dtype=int).reshape(-1, 2)
        self._angles = list(angles)

    def excluded_pairs(self):
        return self._excl

    def angles(self):
        return iter(self._angles)


@pytest.fixture(scope="session")
def small_grain():
    """A 30-bead grain: same construction as the paper's, cheap enough for the Reference platform."""
    return build_grain(GrainSpec(n_beads=30))


@pytest.fixture(scope="session")
def small_packing(small_grain):
    """8 small grains packed to 30 % free volume (CPU platform for speed; seed 3)."""
    spec = PackingSpec(grid=(2, 2, 2), free_volume=0.30, seed=3, compress_time=1.0, relax_time=0.5)
    asm, info = pack(small_grain, spec, [GrainHardness(K=100), LJAdhesion()], EngineSettings(platform="CPU"),
                     log=lambda *a: None)
    return asm, info
