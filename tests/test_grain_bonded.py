"""The C++ GrainBondedForce (riceomm.kernels): analytic three-bead references, finite differences,
identity with OpenMM's native bonded forces, live strengths, serialisation, platform agreement."""

from __future__ import annotations

import numpy as np
import openmm
import pytest

from riceomm.effects import GrainCore, GrainHardness, LJAdhesion
from riceomm.engine import EngineSettings, make_simulation
from riceomm.kernels import plugin
from riceomm.model.assembly import build_system
from riceomm.platforms import make_context

from conftest import PLATFORMS, assert_finite_difference_forces, energy_forces as _ef, final_positions, force_context as _ctx, requires_plugin

pytestmark = requires_plugin


@pytest.mark.parametrize("platform", PLATFORMS)
def test_three_bead_angle_energy_and_finite_difference_forces(platform):
    K, t0 = 80.0, 2.0
    ctx = _ctx(plugin.grain_bonded_force(angles=[[0, 1, 2, t0, K]]), 3, platform)
    rng = np.random.default_rng(4)
    for theta in (0.7, 1.5, 2.0, 2.6, 3.0):
        x = np.array([[1.3 * np.cos(theta), 1.3 * np.sin(theta), 0.0], [0.0, 0.0, 0.0], [0.8, 0.0, 0.0]])
        x = x @ np.linalg.qr(rng.normal(size=(3, 3)))[0] + 5.0  # arbitrary orientation and origin
        e, f = _ef(ctx, x)
        assert e == pytest.approx(0.5 * K * (theta - t0) ** 2, rel=1e-10, abs=1e-12)
        assert_finite_difference_forces(ctx, x, f)
        assert np.abs(f.sum(axis=0)).max() < 1e-9  # no net force
        torque = np.cross(x - x.mean(axis=0), f).sum(axis=0)
        assert np.abs(torque).max() < 1e-9  # no net torque


@pytest.mark.parametrize("t0", [np.pi / 3, 2 * np.pi / 3, np.pi, 1.1])
def test_angle_energy_over_the_whole_range(t0):
    """Every angle in (0, pi) against 1/2 K (theta - theta0)^2: both branches of the kernel's angle
    difference (the rational atan for |tan d| <= 0.66, atan2 beyond) and the switch between them."""
    K = 50.0
    ctx = _ctx(plugin.grain_bonded_force(angles=[[0, 1, 2, t0, K]]), 3)
    sw = np.arctan(0.66)  # |theta - theta0| where the kernel switches branch
    edges = t0 + sw * np.array([-1 - 1e-9, -1 + 1e-9, 1 - 1e-9, 1 + 1e-9])
    thetas = np.concatenate([np.linspace(0.02, np.pi - 0.02, 301), edges])
    for theta in thetas[(thetas > 0.01) & (thetas < np.pi - 0.01)]:
        x = [[1.2 * np.cos(theta), 1.2 * np.sin(theta), 0.3], [0.0, 0.0, 0.3], [0.9, 0.0, 0.3]]
        e, _ = _ef(ctx, x)
        assert e == pytest.approx(0.5 * K * (theta - t0) ** 2, rel=1e-12, abs=1e-14)


@pytest.mark.parametrize("platform", PLATFORMS)
def test_angle_blocks_match_native_angles(platform):
    """Many angles in one force (the kernel's four-at-a-time path, where the build has AVX2), with
    blocks mixing mild, strongly bent (the atan2 branch) and collinear angles, against OpenMM's
    HarmonicAngleForce to 1e-10."""
    rng = np.random.default_rng(21)
    n, n_angles = 90, 83  # not a multiple of four: the scalar remainder runs too
    x = rng.uniform(0, 6, (n, 3))
    tri = np.array([rng.choice(n, 3, replace=False) for _ in range(n_angles)])
    x[tri[5, 2]] = 2 * x[tri[5, 1]] - x[tri[5, 0]]  # one exactly collinear angle (theta = pi)
    a, c = x[tri[:, 0]] - x[tri[:, 1]], x[tri[:, 2]] - x[tri[:, 1]]
    theta = np.arccos(np.clip((a * c).sum(1) / np.linalg.norm(a, axis=1) / np.linalg.norm(c, axis=1), -1, 1))
    theta0 = np.clip(theta + rng.choice([-0.3, 0.1, 0.5, 1.2], n_angles), 0.2, np.pi)  # mild and strong bends
    K = rng.uniform(10, 200, n_angles)
    rows = np.column_stack([tri, theta0, K])
    native = openmm.HarmonicAngleForce()
    for (i, j, k), t0, kk in zip(tri, theta0, K):
        native.addAngle(int(i), int(j), int(k), float(t0), float(kk))
    e_p, f_p = _ef(_ctx(plugin.grain_bonded_force(angles=rows), n, platform), x)
    e_n, f_n = _ef(_ctx(native, n, platform), x)
    assert e_p == pytest.approx(e_n, rel=1e-10)
    assert e_p == pytest.approx((0.5 * K * (theta - theta0) ** 2).sum(), rel=1e-9)
    assert np.abs(f_p - f_n).max() <= 1e-10 * np.abs(f_n).max()


def test_collinear_angle_is_finite_and_at_rest():
    ctx = _ctx(plugin.grain_bonded_force(angles=[[0, 1, 2, np.pi, 100.0]]), 3)
    e, f = _ef(ctx, [[0, 0, 0], [1, 0, 0], [2, 0, 0]])
    assert e == pytest.approx(0.0, abs=1e-20) and np.all(np.isfinite(f)) and np.abs(f).max() < 1e-12
    # slightly bent: restoring, magnitude K (pi - theta) / |a| on the end bead
    d = 1e-3
    e, f = _ef(ctx, [[-1, 0, 0], [0, 0, 0], [np.cos(d), np.sin(d), 0]])
    assert e == pytest.approx(0.5 * 100.0 * d**2, rel=1e-6)
    assert np.linalg.norm(f[2]) == pytest.approx(100.0 * d, rel=1e-5) and f[2, 1] < 0


def test_two_bead_bond_and_core_against_analytic():
    b, k, sc, ec = 1.0, 5000.0, 0.85, 1.3
    ctx = _ctx(plugin.grain_bonded_force(bonds=[[0, 1, b, k]], cores=[[0, 1, sc, ec]]), 2)
    rc = 2 ** (1 / 6) * sc
    for r in np.linspace(0.8, 1.1, 31):
        e, f = _ef(ctx, [[3, 3, 3], [3 + r, 3, 3]])
        wca = np.where(r < rc, 4 * ec * ((sc / r) ** 12 - (sc / r) ** 6 + 0.25), 0.0)
        fw = np.where(r < rc, 4 * ec * (12 * sc**12 / r**13 - 6 * sc**6 / r**7), 0.0)
        assert e == pytest.approx(0.5 * k * (r - b) ** 2 + wca, rel=1e-10, abs=1e-10)
        assert f[1, 0] == pytest.approx(-k * (r - b) + fw, rel=1e-9, abs=1e-9)
        assert f[0, 0] == pytest.approx(-f[1, 0], rel=1e-12, abs=1e-12)


def _native_and_plugin(asm, effects_factory, platform):
    out = {}
    for kind in ("native", "plugin"):
        s = build_system(asm, effects_factory(), bonds="harmonic", bonded=kind)
        out[kind] = make_context(s, openmm.VerletIntegrator(0.001), platform)
    return out


@pytest.mark.parametrize("platform", PLATFORMS)
def test_identical_to_native_forces_on_a_deformed_packing(small_packing, platform):
    asm, _ = small_packing
    x = asm.positions + np.random.default_rng(7).normal(0, 0.05, asm.positions.shape)
    # bonded terms alone: both kernels are double precision
    ctxs = _native_and_plugin(asm, lambda: [GrainHardness(K=250.0), GrainCore()], platform)
    (e_n, f_n), (e_p, f_p) = (_ef(ctxs[k], x) for k in ("native", "plugin"))
    assert e_p == pytest.approx(e_n, rel=1e-10)
    assert np.abs(f_p - f_n).max() <= 1e-10 * np.abs(f_n).max()
    # the whole model: the CPU platform's LJ kernel sums in single precision over threads, so two
    # Contexts differ there by ~1e-8 of the largest force whatever the bonded kernel
    ctxs = _native_and_plugin(asm, lambda: [GrainHardness(K=250.0), GrainCore(), LJAdhesion()], platform)
    (e_n, f_n), (e_p, f_p) = (_ef(ctxs[k], x) for k in ("native", "plugin"))
    tol = 1e-10 if platform == "Reference" else 1e-6
    assert e_p == pytest.approx(e_n, rel=tol)
    assert np.abs(f_p - f_n).max() <= tol * np.abs(f_n).max()
    names = [f.getName() for f in ctxs["plugin"].getSystem().getForces()]
    assert "GrainBonded" in names and not {"StiffBonds", "GrainHardness", "GrainCore"} & set(names)


def test_live_strengths_through_the_effects(small_packing):
    asm, _ = small_packing
    x = asm.positions + np.random.default_rng(8).normal(0, 0.04, asm.positions.shape)
    energies = {}
    for kind in ("native", "plugin"):
        hard, core = GrainHardness(K=100.0), GrainCore()
        s = build_system(asm, [hard, core], bonds="harmonic", bonded=kind)
        ctx = make_context(s, openmm.VerletIntegrator(0.001), "Reference")
        row = [_ef(ctx, x)[0]]
        hard.set_strength(ctx, 0.5)
        row.append(_ef(ctx, x)[0])
        core.set_strength(ctx, 0.0)
        row.append(_ef(ctx, x)[0])
        hard.set_strength(ctx, 0.0)
        row.append(_ef(ctx, x)[0])
        energies[kind] = row
    np.testing.assert_allclose(energies["plugin"], energies["native"], rtol=1e-10)
    assert energies["plugin"][0] > energies["plugin"][1] > energies["plugin"][3] > 0  # bonds remain


def test_xml_round_trip_and_constraints_variant(small_packing):
    asm, _ = small_packing
    x = asm.positions + np.random.default_rng(9).normal(0, 0.03, asm.positions.shape)
    for bonds in ("harmonic", "constraints"):
        s = build_system(asm, [GrainHardness(K=100.0), GrainCore()], bonds=bonds, bonded="plugin")
        s2 = openmm.XmlSerializer.deserialize(openmm.XmlSerializer.serialize(s))
        e1 = _ef(make_context(s, openmm.VerletIntegrator(0.001), "Reference"), x)[0]
        e2 = _ef(make_context(s2, openmm.VerletIntegrator(0.001), "Reference"), x)[0]
        assert e1 == e2
        nat = build_system(asm, [GrainHardness(K=100.0), GrainCore()], bonds=bonds, bonded="native")
        assert e1 == pytest.approx(_ef(make_context(nat, openmm.VerletIntegrator(0.001), "Reference"), x)[0],
                                   rel=1e-10)


def test_dynamics_follow_the_native_trajectory(small_packing):
    """Same start, same seed: plugin and native Langevin runs stay together to round-off (Reference)."""
    asm, _ = small_packing
    pos = {kind: final_positions(asm, [GrainHardness(K=100.0), GrainCore(), LJAdhesion()],
                                 EngineSettings(platform="Reference", bonded=kind), seed=5, steps=200)
           for kind in ("native", "plugin")}
    assert np.abs(pos["plugin"] - pos["native"]).max() < 1e-6


def test_engine_default_uses_the_plugin_and_keeps_run_keys():
    st = EngineSettings(platform="Reference")
    assert st.bonded == "auto" and st.bonded_kernel() == "plugin"
    assert "bonded" not in st.to_dict()  # packing cache keys and run.json as before the plugin
    assert EngineSettings(platform="Reference", bonded="native").to_dict()["bonded"] == "native"
    with pytest.raises(ValueError, match="bonded='fused'"):
        EngineSettings(bonded="fused")
    with pytest.raises(ValueError, match="bonded"):
        build_system(None, [], bonded="fused")


def test_constrained_grains_keep_their_angle_force_for_the_constraint_solver(small_packing):
    """CCMA builds its coupling matrix from the System's HarmonicAngleForce; without it the rigid
    network diverged in one step (bond lengths 1e90). With constraints the plugin takes GrainCore only."""
    asm, _ = small_packing
    sim = make_simulation(asm, [GrainHardness(K=100.0), GrainCore(), LJAdhesion()],
                          EngineSettings(platform="Reference", bonds="constraints", bonded="plugin"), seed=2)
    names = [f.getName() for f in sim.system.getForces()]
    assert "GrainHardness" in names and "GrainBonded" in names and "GrainCore" not in names
    sim.step(50)
    x = sim.context.getState(getPositions=True).getPositions(asNumpy=True)._value
    b = asm.bonds()
    assert np.abs(np.linalg.norm(x[b[:, 0]] - x[b[:, 1]], axis=1) - 1.0).max() < 1e-5


@pytest.mark.parametrize("platform", PLATFORMS)
def test_moisture_hardness_runs_as_its_own_cpp_angle_force(small_packing, platform):
    """MoistureHardness' extra stiffness (w_ref 1.7: Delta K > 0 at w = 1.4; 1.2: < 0) as a C++
    GrainBondedForce of angles alone gives the native HarmonicAngleForce's energies and forces, in its
    own force group, live strengths included (its own and the hardness' apart), and survives an XML
    round trip."""
    from riceomm.effects import MoistureHardness

    asm, _ = small_packing
    x = asm.positions + np.random.default_rng(11).normal(0, 0.04, asm.positions.shape)
    for w_ref in (1.7, 1.2):
        out = {}
        for kind in ("native", "plugin"):
            hard, mh = GrainHardness(K=100.0), MoistureHardness(w_ref=w_ref, strength=1.5)
            mh.group = 7
            s = build_system(asm, [hard, GrainCore(), mh], bonds="harmonic", bonded=kind)
            ctx = make_context(s, openmm.VerletIntegrator(0.001), platform)
            rows = [_ef(ctx, x), _ef(ctx, x, {7})]
            mh.set_strength(ctx, 0.4)
            rows.append(_ef(ctx, x, {7}))
            hard.set_strength(ctx, 0.7)
            rows += [_ef(ctx, x), _ef(ctx, x, {7})]
            out[kind] = (rows, s)
        for (e_n, f_n), (e_p, f_p) in zip(out["native"][0], out["plugin"][0]):
            assert e_p == pytest.approx(e_n, rel=1e-10)
            assert np.abs(f_p - f_n).max() <= 1e-10 * np.abs(f_n).max()
        rows = out["plugin"][0]
        assert rows[2][0] == pytest.approx(rows[1][0] * 0.4 / 1.5, rel=1e-12)  # its strength scales its group
        assert rows[4][0] == pytest.approx(rows[2][0], rel=1e-12)  # the hardness' does not
        types = {f.getName(): type(f).__name__ for f in out["plugin"][1].getForces()}
        assert "MoistureHardness" in types and types["MoistureHardness"] != "HarmonicAngleForce"
        s2 = openmm.XmlSerializer.deserialize(openmm.XmlSerializer.serialize(out["plugin"][1]))
        ctx2 = make_context(s2, openmm.VerletIntegrator(0.001), platform)
        assert _ef(ctx2, x)[0] == pytest.approx(out["plugin"][0][0][0], rel=1e-12)


@pytest.mark.parametrize("platform", PLATFORMS)
def test_plastic_creep_runs_as_its_own_cpp_angle_force(small_packing, platform):
    """PlasticCreep's term s k_p/2 [(theta - theta0 - p)^2 - (theta - theta0)^2] as the linear angle terms
    of a C++ GrainBondedForce of angles alone gives its CustomAngleForce's energies and forces for
    random plastic shifts p, live strength included; shifts pushed live (set_angle_linear) are the
    kernel's at the next evaluation, exactly those of a System built with them; XML round trip; a
    force without linear terms refuses them."""
    from riceomm.effects import PlasticCreep

    asm, _ = small_packing
    rng = np.random.default_rng(12)
    x = asm.positions + rng.normal(0, 0.04, asm.positions.shape)
    n = len(asm.angle_table()[1])
    p1, p2 = rng.normal(0, 0.1, n), rng.normal(0, 0.1, n)
    some = np.sort(rng.choice(n, n // 3, replace=False))
    out = {}
    for kind in ("native", "plugin"):
        pc = PlasticCreep(k_p=80.0, strength=1.3)
        pc.group = 7
        pc.state = {"p": p1.copy()}
        s = build_system(asm, [GrainHardness(K=100.0), GrainCore(), pc], bonds="harmonic", bonded=kind)
        ctx = make_context(s, openmm.VerletIntegrator(0.001), platform)
        rows = [_ef(ctx, x, {7})]
        pc.set_strength(ctx, 0.6)
        rows.append(_ef(ctx, x, {7}))
        pc.state["p"][some] = p2[some]
        pc.push_state(ctx, some)
        rows.append(_ef(ctx, x, {7}))
        out[kind] = (rows, s, pc, ctx)
    for (e_n, f_n), (e_p, f_p) in zip(out["native"][0], out["plugin"][0]):
        assert e_p == pytest.approx(e_n, rel=1e-10)
        assert np.abs(f_p - f_n).max() <= 1e-10 * np.abs(f_n).max()
    rows, s, pc, ctx = out["plugin"]
    assert pc._plugin and type(pc._forces[0]).__name__ != "CustomAngleForce"
    assert rows[1][0] == pytest.approx(rows[0][0] * 0.6 / 1.3, rel=1e-12)
    # the analytic form: s k_p (p^2/2 - p (theta - theta0)) summed over the angles
    from riceomm.effects.plastic import bond_angles
    idx, th = asm.angle_table()
    d = bond_angles(x, np.asarray(idx)) - np.asarray(th)
    p = pc.state["p"]
    assert rows[2][0] == pytest.approx(0.6 * 80.0 * np.sum(0.5 * p ** 2 - p * d), rel=1e-9)
    # a System built with the pushed shifts, and its XML round trip
    fresh = PlasticCreep(k_p=80.0, strength=0.6)
    fresh.group = 7
    fresh.state = {"p": p.copy()}
    s2 = build_system(asm, [GrainHardness(K=100.0), GrainCore(), fresh], bonds="harmonic", bonded="plugin")
    for system in (s2, openmm.XmlSerializer.deserialize(openmm.XmlSerializer.serialize(s))):
        c = make_context(system, openmm.VerletIntegrator(0.001), platform)
        c.setParameter(fresh.strength_name, 0.6)
        e, f = _ef(c, x, {7})
        assert e == pytest.approx(rows[2][0], rel=1e-12) and np.abs(f - rows[2][1]).max() <= 1e-12 * np.abs(f).max()
    with pytest.raises(ValueError, match="no GrainBondedForce"):
        plugin.set_angle_linear(pc._forces[0], [n], [1.0], [0.0])  # a row out of range
    plain = plugin.grain_bonded_force(angles=[[0, 1, 2, 2.0, 80.0]])
    with pytest.raises(ValueError, match="no GrainBondedForce with linear"):
        plugin.set_angle_linear(plain, [0], [1.0], [0.0])
    bad = openmm.XmlSerializer.serialize(plain).replace('K="80', 'L="1.0" K="80')  # L without linear="1"
    with pytest.raises(Exception, match="without linear"):
        openmm.XmlSerializer.deserialize(bad)
    empty = plugin.grain_bonded_force(angles=np.zeros((0, 7)), hardness_name="plastic_strength")  # no angles
    c = _ctx(empty, 3)
    c.setParameter("plastic_strength", 0.5)  # its strength is declared all the same
    plugin.set_angle_linear(empty, [], [], [])


def test_linear_angle_term_three_beads_and_finite_differences():
    """E = K/2 d^2 + L d + C (d = theta - theta0) on three beads against the formula, forces against
    finite differences, L and C set live; without linear terms the XML is the 5-column form."""
    K, t0, L, C = 30.0, 2.0, -4.0, 0.7
    force = plugin.grain_bonded_force(angles=[[0, 1, 2, t0, K, L, C]], hardness_strength=1.5)
    assert 'linear="1"' in openmm.XmlSerializer.serialize(force)
    assert "linear" not in openmm.XmlSerializer.serialize(plugin.grain_bonded_force(angles=[[0, 1, 2, t0, K]]))
    ctx = _ctx(force, 3)
    for theta, (l, c) in zip((0.8, 1.9, 2.7), ((L, C), (L, C), (2.5, -0.3))):
        if (l, c) != (L, C):
            plugin.set_angle_linear(force, [0], [l], [c])
        x = np.array([[1.1 * np.cos(theta), 1.1 * np.sin(theta), 0.2], [0.0, 0.0, 0.2], [0.9, 0.0, 0.2]])
        e, f = _ef(ctx, x)
        d = theta - t0
        assert e == pytest.approx(1.5 * (0.5 * K * d * d + l * d + c), rel=1e-11)
        assert_finite_difference_forces(ctx, x, f)
