"""The C++ GrainPairForce's stateless "soft" kind (SoftSurfaceLayer's shell repulsion): two beads against
the formula written out here, identity with the effect's CustomNonbondedForce on a deformed packing
(minimum image and image shifts), finite differences, CPU/Reference agreement, the live strength,
serialisation, the subclass fallback and bad input."""

from __future__ import annotations

import numpy as np
import openmm
import pytest

from riceomm.effects import GrainCore, GrainHardness, LJAdhesion, SoftSurfaceLayer
from riceomm.kernels import plugin
from riceomm.model.assembly import GrainAssembly, build_system
from riceomm.platforms import choose_platform, make_context

from conftest import PLATFORMS, assert_finite_difference_forces, energy_forces as _ef, force_context, requires_plugin

pytestmark = requires_plugin


def soft_ref(r, A, rc, s=1.0):
    """U = s A (1 - r/rc)^2 [epsilon] and -dU/dr [epsilon/sigma], written out."""
    if r >= rc:
        return 0.0, 0.0
    return s * A * (1 - r / rc) ** 2, 2 * s * A * (1 - r / rc) / rc


@pytest.mark.parametrize("platform", PLATFORMS)
def test_two_beads_of_two_grains_against_the_formula(platform):
    box = (9.0, 10.0, 11.0)
    d = np.array([0.48, -0.6, 0.64])  # unit vector
    force = plugin.grain_soft_pair_force(2, [], [0, 1], k=2.5, cutoff=1.42, strength=1.3, strength_name="shell_strength")
    ctx = force_context(force, 2, platform, box)
    for r in (0.3, 0.9, 1.2, 1.4199, 1.4201, 2.5):
        for origin in ((1.0, 2.0, 3.0), (8.9, 0.05, 10.95), (-20.0, 31.0, 4.0)):
            x0 = np.array(origin)
            e, f = _ef(ctx, [x0, x0 + r * d])
            e_ref, f_ref = soft_ref(r, 2.5, 1.42, 1.3)
            assert e == pytest.approx(e_ref, rel=1e-12, abs=1e-14), r
            np.testing.assert_allclose(f[1], f_ref * d, rtol=1e-10, atol=1e-12)  # pushes bead 1 away
            np.testing.assert_allclose(f[0], -f[1], rtol=0, atol=1e-14)
    same = plugin.grain_soft_pair_force(2, [], [4, 4], k=2.5, cutoff=1.42, strength_name="shell_strength")
    e, f = _ef(force_context(same, 2, platform, box), [[1, 1, 1], [1, 1, 1.5]])
    assert e == 0.0 and not f.any()  # one grain: never


def _system(asm, effect, lj):
    return build_system(asm, [effect], bonds="harmonic", lj=lj, bonded="native")


@pytest.mark.parametrize("tiles", [1, 2])
def test_identical_to_the_effects_custom_force(small_packing, tiles):
    """Deformed packing of 8 and 64 grains: the kernel's energy and forces equal the
    CustomNonbondedForce's (Reference, double); in a cell squeezed below twice the cut-off along z
    (image shifts) they are half of the two stacked copies' (where a grain meets its own image: left out)."""
    asm, _ = small_packing
    asm = asm.replicated(tiles, tiles, tiles)
    x = asm.positions + np.random.default_rng(5).normal(0, 0.06, asm.positions.shape)
    res = {}
    for lj in ("custom", "plugin"):
        eff = SoftSurfaceLayer(strength=1.7, thickness=0.3)
        ctx = make_context(_system(asm, eff, lj), openmm.VerletIntegrator(0.001), "Reference")
        res[lj] = _ef(ctx, x, {eff.group})
        assert eff._plugin is (lj == "plugin")
    (e_c, f_c), (e_p, f_p) = res["custom"], res["plugin"]
    assert e_c > 0 and e_p == pytest.approx(e_c, rel=1e-12)
    assert np.abs(f_p - f_c).max() <= 1e-12 * np.abs(f_c).max()
    assert "CustomNonbondedForce" not in [type(f).__name__ for f in _system(asm, SoftSurfaceLayer(), "plugin").getForces()]
    from riceomm.protocols.compression import stack_z

    z = 1.3 * 2.5
    flat = GrainAssembly(asm.grain, x * np.array([1, 1, z / asm.box[2]]), asm.box * np.array([1, 1, z / asm.box[2]]))
    two = GrainAssembly(asm.grain, stack_z(flat.positions, z, 2), flat.box * np.array([1, 1, 2]))
    eff = SoftSurfaceLayer(strength=1.7, thickness=0.3)
    e_p, f_p = _ef(make_context(_system(flat, eff, "plugin"), openmm.VerletIntegrator(0.001), "Reference"),
                   flat.positions, {eff.group})
    stacked = _system(two, SoftSurfaceLayer(strength=1.7, thickness=0.3), "custom")
    custom = next(f for f in stacked.getForces() if isinstance(f, openmm.CustomNonbondedForce))
    n_grains = asm.n_particles // asm.n_beads
    for i in range(custom.getNumParticles()):  # a grain's copy is the grain: its own image stays out
        custom.setParticleParameters(i, [float(i // asm.n_beads % n_grains)])
    e_r, f_r = _ef(make_context(stacked, openmm.VerletIntegrator(0.001), "Reference"), two.positions, {eff.group})
    assert e_p > 0 and e_p == pytest.approx(e_r / 2, rel=1e-11)
    assert np.abs(f_p - f_r[: asm.n_particles]).max() <= 1e-11 * np.abs(f_r).max()


def test_finite_differences_platforms_live_strength_and_serialisation(small_packing):
    asm, _ = small_packing
    x = asm.positions + np.random.default_rng(2).normal(0, 0.05, asm.positions.shape)
    system = build_system(asm, [GrainHardness(K=100.0), GrainCore(), LJAdhesion(), eff := SoftSurfaceLayer()],
                          bonds="harmonic", lj="plugin", bonded="plugin")
    assert choose_platform("auto", system) == "Reference"  # no CustomNonbondedForce left
    g = {eff.group}
    out = {p: _ef(make_context(system, openmm.VerletIntegrator(0.001), p), x, g) for p in PLATFORMS}
    (e0, f0), (e1, f1) = out["Reference"], out[PLATFORMS[-1]]
    assert e0 > 0 and e1 == pytest.approx(e0, rel=1e-13) and np.abs(f1 - f0).max() <= 1e-13 * np.abs(f0).max()
    ctx = make_context(system, openmm.VerletIntegrator(0.001), "Reference")
    moved = np.argsort(-np.linalg.norm(f0, axis=1))[:3]

    class Grouped:  # the finite-difference helper, on the effect's force group alone
        def __init__(self, c):
            self.c = c

        def setPositions(self, p):
            self.c.setPositions(p)

        def getState(self, **kw):
            return self.c.getState(groups=g, **kw)
    assert_finite_difference_forces(Grouped(ctx), x, f0, particles=moved, rel=1e-6, abs=1e-7)
    eff.set_strength(ctx, 0.5)
    assert _ef(ctx, x, g)[0] == pytest.approx(0.5 * e0, rel=1e-13)
    s2 = openmm.XmlSerializer.deserialize(openmm.XmlSerializer.serialize(system))
    c2 = make_context(s2, openmm.VerletIntegrator(0.001), "Reference")
    assert _ef(c2, x, g)[0] == pytest.approx(e0, rel=1e-13)  # kind, k and cut-off carried over
    with pytest.raises(ValueError, match="no history or bridge"):
        plugin.set_pair_state(next(f for f in system.getForces() if f.getName() == "SoftSurfaceLayer"),
                              np.zeros(asm.n_particles))


def test_a_subclass_with_its_own_term_keeps_the_custom_force(small_packing):
    class ThickerShell(SoftSurfaceLayer, register=False):
        @property
        def cutoff(self):
            return super().cutoff + 0.1

    assert ThickerShell.pair_kind is None and SoftSurfaceLayer.pair_kind == "soft"
    eff = ThickerShell()
    names = [type(f).__name__ for f in _system(small_packing[0], eff, "plugin").getForces()]
    assert "CustomNonbondedForce" in names and eff._plugin is False


def test_bad_input_is_named():
    with pytest.raises(ValueError, match=r"grain \(1\) needs one value per particle \(2\)"):
        plugin.grain_soft_pair_force(2, [], [0], k=1.0, cutoff=1.4, strength_name="s")
    with pytest.raises(ValueError, match="cutoff=0"):
        plugin.grain_soft_pair_force(2, [], [0, 1], k=1.0, cutoff=0, strength_name="s")
    xml = openmm.XmlSerializer.serialize(plugin.grain_soft_pair_force(2, [], [0, 1], k=1.0, cutoff=1.4,
                                                                      strength_name="s"))
    with pytest.raises(Exception, match="a soft force needs one grain per particle and no state"):
        openmm.XmlSerializer._deserializeForce(xml.replace('state=""', 'state="0 0"'))


def test_dynamics_follow_the_custom_force(small_packing):
    """Same packing, seed and model on Reference: the kernel's run and the CustomNonbondedForce's stay
    together over 300 Langevin steps with the shell strong."""
    from riceomm.engine import EngineSettings, make_simulation

    asm, _ = small_packing
    runs = {}
    for lj in ("custom", "plugin"):
        sim = make_simulation(asm, [GrainHardness(K=100.0), GrainCore(), LJAdhesion(), SoftSurfaceLayer(strength=3.0)],
                              EngineSettings(platform="Reference", lj=lj, temperature=0.3), seed=6)
        sim.step(300)
        runs[lj] = sim.context.getState(getPositions=True).getPositions(asNumpy=True)._value
    assert 0 < np.abs(runs["plugin"] - runs["custom"]).max() < 1e-6
