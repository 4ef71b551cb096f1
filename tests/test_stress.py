"""Grain-level virial stress = minus the strain derivative of the energy (Reference platform)."""

from __future__ import annotations

import numpy as np
import openmm
import pytest

from riceomm.analysis import grain_stress
from riceomm.effects import GrainHardness, LJAdhesion
from riceomm.model.assembly import GrainAssembly, build_system
from riceomm.platforms import make_context


def _compressed(small_packing, factor=0.96):
    asm, _ = small_packing
    x = asm.positions.reshape(asm.n_grains, asm.n_beads, 3)
    c = x.mean(axis=1, keepdims=True)
    return GrainAssembly(asm.grain, (x + c * (factor - 1)).reshape(-1, 3), asm.box * factor)


def _energy(ctx, asm, F):
    """Energy [epsilon] after the affine map F of grain centres and box (grains move rigidly)."""
    x = asm.positions.reshape(asm.n_grains, asm.n_beads, 3)
    c = x.mean(axis=1, keepdims=True)
    xn = x + (c @ F.T - c)
    vecs = (F @ np.diag(asm.box)).T  # rows: box vectors a, b, c
    ctx.setPeriodicBoxVectors(*[openmm.Vec3(*v) for v in vecs])
    ctx.setPositions(xn.reshape(-1, 3))
    return ctx.getState(getEnergy=True).getPotentialEnergy()._value


@pytest.mark.parametrize("cutoff", [2.5, 2 ** (1 / 6)])
def test_virial_equals_minus_strain_derivative(small_packing, cutoff):
    asm = _compressed(small_packing)
    lj = LJAdhesion(epsilon=1.0, cutoff=cutoff)
    effects = [GrainHardness(K=100.0), lj]
    ctx = make_context(build_system(asm, effects), openmm.VerletIntegrator(0.001), "Reference")
    s = grain_stress(asm.positions, asm.box, asm.n_beads, [lj], asm.excluded_pairs())
    W = s.virial
    scale = np.abs(np.diag(W)).max()
    assert scale > 1.0  # the packing is really loaded
    h = 1e-5
    # displacement gradient e_ab = du_a/dx_b; OpenMM's reduced box allows a <= b
    for a, b in [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)]:
        E = np.zeros((3, 3))
        E[a, b] = h
        dU = (_energy(ctx, asm, np.eye(3) + E) - _energy(ctx, asm, np.eye(3) - E)) / (2 * h)
        # -dU/de_ab = sum_pairs f_a R_b = W[b, a]; double precision, O(h^2) error ~ 1e-10 relative
        assert -dU == pytest.approx(W[b, a], rel=1e-4, abs=1e-4 * scale), (a, b)


def test_triclinic_pair_search_matches_orthorhombic(small_packing):
    asm = _compressed(small_packing)
    lj = LJAdhesion()
    s1 = grain_stress(asm.positions, asm.box, asm.n_beads, [lj], asm.excluded_pairs())
    s2 = grain_stress(asm.positions, np.diag(asm.box), asm.n_beads, [lj], asm.excluded_pairs())
    np.testing.assert_allclose(s1.virial, s2.virial, rtol=1e-10, atol=1e-10)


def test_kinetic_part_is_grain_momentum_flux():
    rng = np.random.default_rng(11)
    n_beads, n_grains = 5, 4
    pos = rng.uniform(0, 10, size=(n_beads * n_grains, 3))
    vel = rng.normal(size=pos.shape)
    s = grain_stress(pos, np.full(3, 10.0), n_beads, [], np.zeros((0, 2), int), velocities=vel, bead_mass=2.0)
    V = vel.reshape(n_grains, n_beads, 3).mean(axis=1)
    ref = sum(2.0 * n_beads * np.outer(v, v) for v in V)
    np.testing.assert_allclose(s.kinetic, ref, rtol=1e-12)
    np.testing.assert_allclose(s.total, ref / 1000.0, rtol=1e-12)


def test_intra_grain_pairs_do_not_stress():
    """Two beads of one grain in the same image: equal and opposite, R_IJ = 0, no contribution."""
    lj = LJAdhesion()
    pos = np.array([[5.0, 5, 5], [6.1, 5, 5]])
    s = grain_stress(pos, np.full(3, 10.0), 2, [lj], np.zeros((0, 2), int))
    assert np.all(s.virial == 0)
    s2 = grain_stress(pos, np.full(3, 10.0), 1, [lj], np.zeros((0, 2), int))  # now two grains of one bead
    r = 1.1
    f = 24 * (2 * r**-12 - r**-6) / r
    assert s2.virial[0, 0] == pytest.approx(r * f, rel=1e-12)


def test_pair_virial_counts_pairs_of_two_grains_less_their_exclusions():
    """Two grains of two beads, a linear pair force f(r) = 1 - r inside r < 1.5: the virial is
    sum over pairs of two grains of R (x) f, R the grain-centre separation; an excluded pair of two
    grains drops out; a pair inside one grain adds nothing (its R is zero)."""
    from types import SimpleNamespace

    from riceomm.analysis.stress import effects_virial

    eff = SimpleNamespace(stress_role="pair", cutoff=1.5,
                          pair_energy_force=lambda r: (np.zeros_like(r), 1.0 - r))
    x = np.array([[1.0, 1.0, 1.0], [1.2, 1.0, 1.0], [2.0, 1.3, 1.0], [2.1, 1.0, 1.4]])
    box = np.array([10.0, 10.0, 10.0])
    c = np.repeat(x.reshape(2, 2, 3).mean(axis=1), 2, axis=0)

    def brute(skip=()):
        w = np.zeros((3, 3))
        for i in (0, 1):
            for j in (2, 3):
                rij = x[i] - x[j]
                r = np.linalg.norm(rij)
                if r < 1.5 and (i, j) not in skip:
                    w += np.outer(c[i] - c[j], rij * (1.0 - r) / r)
        return w

    none = np.zeros((0, 2), int)
    np.testing.assert_allclose(effects_virial([eff], x, box, 2, none), brute(), rtol=1e-12, atol=1e-14)
    ex = np.array([[0, 1], [1, 2]])  # one pair inside grain 0, one of two grains
    np.testing.assert_allclose(effects_virial([eff], x, box, 2, ex), brute(skip={(1, 2)}), rtol=1e-12, atol=1e-14)
    assert not np.allclose(brute(), brute(skip={(1, 2)}))


def test_a_grain_touching_its_own_periodic_image_stresses_the_cell():
    """One grain of two beads 2.4 sigma apart in a 3 sigma box: their minimum image is 0.6 sigma
    across the boundary, so the pair acts between the grain and its own image, R = the box vector
    (a compressed cell allows it). The virial is R (x) f, not zero (the pair was dropped as 'inside
    one grain' before); an excluded pair still adds nothing; the same pair inside the box, R = 0."""
    from types import SimpleNamespace

    from riceomm.analysis.stress import effects_virial

    eff = SimpleNamespace(stress_role="pair", cutoff=1.5, pair_energy_force=lambda r: (np.zeros_like(r), 1.0 - r))
    box = np.array([3.0, 3.0, 3.0])
    x = np.array([[0.2, 1.0, 1.0], [2.6, 1.0, 1.0]])
    rij = np.array([0.6, 0.0, 0.0])  # x0 - x1 in the minimum image
    f = rij * (1.0 - 0.6) / 0.6
    R = np.array([3.0, 0.0, 0.0])  # the grain's centre minus its image's: one box vector
    none = np.zeros((0, 2), int)
    np.testing.assert_allclose(effects_virial([eff], x, box, 2, none), np.outer(R, f), rtol=1e-12)
    assert np.all(effects_virial([eff], x, box, 2, np.array([[0, 1]])) == 0)
    inside = np.array([[0.2, 1.0, 1.0], [1.2, 1.0, 1.0]])
    assert np.all(effects_virial([eff], inside, box, 2, none) == 0)


def test_a_box_below_twice_the_cutoff_is_refused_not_half_counted():
    """The minimum image misses pairs in a box below twice the cutoff: an error naming box and cutoff."""
    from riceomm.analysis.pairs import interacting_pairs

    x = np.array([[0.5, 0.5, 0.5], [1.5, 0.5, 0.5]])
    with pytest.raises(ValueError, match=r"box \[10.0, 10.0, 4.0\] sigma has a height below twice the cutoff 2.5"):
        interacting_pairs(x, np.array([10.0, 10.0, 4.0]), 2.5)
    assert len(interacting_pairs(x, np.array([10.0, 10.0, 5.0]), 2.5)[0]) == 1


def test_context_stress_zz_is_grain_stress_without_a_pair_search(small_packing):
    """The moulding test's stop criterion: the same stress_zz as the pair formula, with a "general"
    (CapillaryBridge, per-bead state) and a "dissipative" (ContactDamping) effect in the model."""
    from riceomm.analysis.stress import context_stress_zz
    from riceomm.effects import Model
    from riceomm.engine import EngineSettings, make_simulation, read_state

    asm = _compressed(small_packing, 0.95)
    model = Model().with_effects({"type": "CapillaryBridge", "strength": 2.0}, {"type": "ContactDamping",
                                                                                "strength": 5.0})
    effects = model.effects()
    sim = make_simulation(asm, effects, EngineSettings(platform="CPU"), 5)
    sim.step(40)  # velocities and bridges set
    st = read_state(sim.context, velocities=True)
    exact = grain_stress(st["positions"], st["box"], asm.n_beads, effects, asm.excluded_pairs(), st["velocities"],
                         context=sim.context).total[2, 2]
    fast = context_stress_zz(sim.context, asm.n_beads, effects, st["positions"], st["velocities"], st["box"])
    assert abs(exact) > 0.05  # loaded
    assert fast == pytest.approx(exact, rel=1e-3)
    after = read_state(sim.context)  # the Context is left as it was
    np.testing.assert_array_equal(after["positions"], st["positions"])
