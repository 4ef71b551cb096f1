"""Two- and three-bead energies and forces against independent numpy references (Reference platform)."""

from __future__ import annotations

import numpy as np
import openmm
import pytest

from riceomm.effects import GrainHardness, LJAdhesion, SoftRepulsion, effect_from_dict
from riceomm.effects.adhesion import WCA_CUTOFF
from riceomm.model.assembly import set_box
from riceomm.platforms import make_context

from conftest import PointModel

BOX = 20.0  # sigma, large enough that no image interacts


def _context(n, effects, model):
    system = openmm.System()
    for _ in range(n):
        system.addParticle(1.0)
    set_box(system, [BOX] * 3)
    for e in effects:
        e.add_to(system, model)
    return make_context(system, openmm.VerletIntegrator(0.001), "Reference")


def _energy_forces(ctx, pos):
    ctx.setPositions(pos)
    st = ctx.getState(getEnergy=True, getForces=True)
    return (st.getPotentialEnergy()._value, st.getForces(asNumpy=True)._value)


def lj_reference(r, eps, sig, rc):
    """Independent cut-and-shifted LJ: U(r) and -dU/dr, by hand."""
    u = lambda x: 4 * eps * ((sig / x) ** 12 - (sig / x) ** 6)
    du = lambda x: 4 * eps * (-12 * sig**12 / x**13 + 6 * sig**6 / x**7)
    return (np.where(r < rc, u(r) - u(rc), 0.0), np.where(r < rc, -du(r), 0.0))


@pytest.mark.parametrize("rc", [2.5, WCA_CUTOFF])
@pytest.mark.parametrize("eps", [0.5, 2.0])
def test_two_bead_lj(rc, eps):
    lj = LJAdhesion(epsilon=eps, cutoff=rc)
    ctx = _context(2, [lj], PointModel(2))
    rs = np.linspace(0.9, 3.0, 43)
    for r in rs:
        e, f = _energy_forces(ctx, np.array([[5.0, 5, 5], [5.0 + r, 5, 5]]))
        e_ref, f_ref = lj_reference(r, eps, 1.0, rc)
        # double precision; 1e-9 absolute covers round-off of r^-12 at r = 0.9
        assert e == pytest.approx(e_ref, rel=1e-9, abs=1e-9)
        assert f[1, 0] == pytest.approx(f_ref, rel=1e-9, abs=1e-9)  # force on bead 2 along +x
        assert f[0, 0] == pytest.approx(-f_ref, rel=1e-9, abs=1e-9)
        # the analysis layer's numpy LJ is the same function
        e_an, f_an = lj.pair_energy_force(np.array([r]))
        assert e_an[0] == pytest.approx(e_ref, rel=1e-12, abs=1e-12)
        assert f_an[0] == pytest.approx(f_ref, rel=1e-12, abs=1e-12)


def test_lj_shift_zero_at_cutoff_and_sign():
    lj = LJAdhesion(epsilon=1.0, cutoff=2.5)
    e, f = lj.pair_energy_force(np.array([2.5 - 1e-9, 2.5, 2 ** (1 / 6), 1.5]))
    assert abs(e[0]) < 1e-8 and e[1] == 0.0
    assert abs(f[2]) < 1e-12       # force vanishes at the LJ minimum
    assert f[3] < 0                # attraction beyond the minimum with the 2.5 sigma cutoff
    wca = LJAdhesion(epsilon=1.0, cutoff=WCA_CUTOFF)
    e, f = wca.pair_energy_force(np.linspace(0.9, 1.12, 10))
    assert np.all(f >= 0) and np.all(e >= 0)  # purely repulsive setting


def test_strength_and_epsilon_live():
    lj = LJAdhesion(epsilon=1.0)
    ctx = _context(2, [lj], PointModel(2))
    pos = np.array([[5.0, 5, 5], [6.3, 5, 5]])
    e1, _ = _energy_forces(ctx, pos)
    lj.set_epsilon(ctx, 2.0)
    e2, _ = _energy_forces(ctx, pos)
    assert e2 == pytest.approx(2 * e1, rel=1e-12)
    lj.set_strength(ctx, 0.0)
    e0, f0 = _energy_forces(ctx, pos)
    assert e0 == 0.0 and np.all(f0 == 0.0)  # "effect off" is exactly zero


def test_exclusion_removes_pair():
    lj = LJAdhesion()
    ctx = _context(3, [lj], PointModel(3, excluded=[(0, 1)]))
    e, _ = _energy_forces(ctx, np.array([[5.0, 5, 5], [6.0, 5, 5], [5.0, 6.2, 5]]))
    ref = lj_reference(1.2, 1, 1, 2.5)[0] + lj_reference(np.hypot(1.0, 1.2), 1, 1, 2.5)[0]
    assert e == pytest.approx(ref, rel=1e-9)


def test_soft_repulsion_two_beads():
    soft = SoftRepulsion(A=7.0)
    ctx = _context(2, [soft], PointModel(2))
    rc = soft.cutoff
    for r in np.linspace(0.05, 1.3, 11):
        e, f = _energy_forces(ctx, np.array([[5.0, 5, 5], [5.0 + r, 5, 5]]))
        ref_e = 7.0 * (1 - r / rc) ** 2 if r < rc else 0.0
        ref_f = 2 * 7.0 * (1 - r / rc) / rc if r < rc else 0.0
        assert e == pytest.approx(ref_e, rel=1e-9, abs=1e-12)
        assert f[1, 0] == pytest.approx(ref_f, rel=1e-9, abs=1e-12)


def angle_reference(x, theta0, k):
    """U = k/2 (theta - theta0)^2 and its forces by central finite differences of an independent U."""
    def u(p):
        a, b = p[0] - p[1], p[2] - p[1]
        th = np.arctan2(np.linalg.norm(np.cross(a, b)), a @ b)
        return 0.5 * k * (th - theta0) ** 2
    h = 1e-6
    f = np.zeros_like(x)
    for i in range(3):
        for d in range(3):
            xp, xm = x.copy(), x.copy()
            xp[i, d] += h
            xm[i, d] -= h
            f[i, d] = -(u(xp) - u(xm)) / (2 * h)
    return u(x), f


@pytest.mark.parametrize("theta0_deg", [60.0, 120.0, 180.0])
def test_three_bead_angle(theta0_deg):
    k = 100.0
    th0 = np.radians(theta0_deg)
    hard = GrainHardness(K=k)
    ctx = _context(3, [hard], PointModel(3, angles=[(0, 1, 2, th0)]))
    rng = np.random.default_rng(7)
    for _ in range(5):
        x = np.array([[5.0, 5, 5], [6.0, 5, 5], [6.0, 6.0, 5]]) + rng.normal(scale=0.2, size=(3, 3))
        e, f = _energy_forces(ctx, x)
        e_ref, f_ref = angle_reference(x, th0, k)
        assert e == pytest.approx(e_ref, rel=1e-9)
        # FD error ~h^2 * U''' : 1e-6 absolute on forces of order 10-100
        np.testing.assert_allclose(f, f_ref, atol=1e-5 * max(1.0, np.abs(f_ref).max()))
    hard.set_strength(ctx, 0.5)
    e_half, _ = _energy_forces(ctx, x)
    assert e_half == pytest.approx(0.5 * e_ref, rel=1e-9)


def test_three_bead_grain_core():
    """GrainCore: WCA(sigma_c = 0.85) between the outer beads of a triplet only, zero beyond 2^(1/6) sigma_c."""
    from riceomm.effects import GrainCore

    core = GrainCore()
    ctx = _context(3, [core], PointModel(3, angles=[(0, 1, 2, np.radians(60.0))]))
    sc, rc = 0.85, 2 ** (1 / 6) * 0.85
    for r in (0.75, 0.85, 0.9, 0.95, 1.0):  # 1-3 distance [sigma]; the middle bead is far from both
        x = np.array([[5.0, 5, 5], [5.0 + r / 2, 8.0, 5], [5.0 + r, 5, 5]])
        e, f = _energy_forces(ctx, x)
        sr6 = (sc / r) ** 6
        e_ref = 4 * (sr6 * sr6 - sr6 + 0.25) if r < rc else 0.0
        fr = 24 * (2 * sr6 * sr6 - sr6) / r if r < rc else 0.0  # -dU/dr, repulsive
        assert e == pytest.approx(e_ref, rel=1e-9, abs=1e-12)
        np.testing.assert_allclose(f[0], [-fr, 0, 0], atol=1e-9 * max(1, fr))
        np.testing.assert_allclose(f[2], [fr, 0, 0], atol=1e-9 * max(1, fr))
        np.testing.assert_allclose(f[1], 0, atol=1e-12)  # the vertex bead feels nothing


def test_effects_round_trip_and_validation():
    for e in (GrainHardness(K=42.0), LJAdhesion(epsilon=1.5, cutoff=WCA_CUTOFF), SoftRepulsion(A=3.0)):
        again = effect_from_dict(e.to_dict())
        assert type(again) is type(e) and again.params == e.params
    with pytest.raises(ValueError, match=r"K=-1"):
        GrainHardness(K=-1)
    with pytest.raises(ValueError, match=r"epsilon=-0.5"):
        LJAdhesion(epsilon=-0.5)
    with pytest.raises(ValueError, match=r"cutoff=0.5"):
        LJAdhesion(cutoff=0.5)
    with pytest.raises(ValueError, match="unknown parameter"):
        LJAdhesion(eps=1.0)
    with pytest.raises(ValueError, match="effect type"):
        effect_from_dict({"type": "Nope"})
