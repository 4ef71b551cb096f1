"""The C++ GrainPairForce's bead-state kinds (history: LoadHistoryAdhesion, bridge: CapillaryBridge):
two beads against the formulas written out here, finite differences, identity with the effects'
CustomNonbondedForce on a deformed packing with a state (minimum image and image shifts), the live
strength and state through the effect, dynamics with the updater, serialisation and errors."""

from __future__ import annotations

import math

import numpy as np
import openmm
import pytest

from riceomm.effects import CapillaryBridge, GrainCore, GrainHardness, LJAdhesion, LoadHistoryAdhesion
from riceomm.engine import EngineSettings, make_simulation
from riceomm.kernels import plugin
from riceomm.model.assembly import GrainAssembly, build_system
from riceomm.platforms import choose_platform, make_context

from conftest import PLATFORMS, energy_forces as _ef, force_context, requires_plugin

pytestmark = requires_plugin

R0 = 2 ** (1 / 6)


def history_ref(r, hi, hj, k, rc, s=1.0):
    """Energy [epsilon] and -dU/dr [epsilon/sigma] of the history cohesion, written out."""
    c = 0.5 * (hi + hj)
    if r >= rc:
        return 0.0, 0.0
    if r <= R0:
        return -s * k * c, 0.0
    x = (r - R0) / (rc - R0)
    return -s * k * c * (1 - x * x) ** 2, s * k * c * 2 * (1 - x * x) * (-2 * x / (rc - R0))


def bridge_ref(r, wi, wj, f0, lb, rupture, s=1.0):
    """Willett's bridge: energy [epsilon] from the integral of the force law, -dU/dr [epsilon/sigma]."""
    from scipy.integrate import quad

    if r >= R0 + rupture:
        return 0.0, 0.0
    law = lambda d: 1.0 / (1 + 1.05 * d / lb + 2.5 * (d / lb) ** 2)  # F / F0 at separation d
    sep = max(0.0, r - R0)
    work = quad(law, sep, rupture, epsabs=1e-14, epsrel=1e-13)[0] + max(0.0, R0 - r)
    return -s * f0 * wi * wj * work, -s * f0 * wi * wj * (law(sep) if r > R0 else 1.0)


@pytest.mark.parametrize("platform", PLATFORMS)
def test_two_beads_of_two_grains_against_the_formulas(platform):
    box = (9.0, 10.0, 11.0)
    d = np.array([0.48, -0.6, 0.64])
    hist = plugin.grain_state_pair_force("history", 2, [], [0, 1], [0.07, 0.19], k=20.0, r0=R0, cutoff=1.5,
                                         strength=1.3, strength_name="history_strength")
    bridge = plugin.grain_state_pair_force("bridge", 2, [], [0, 1], [1.0, 0.6], k=1.7, r0=R0, cutoff=R0 + 0.5,
                                           lb=0.2, strength=0.8, strength_name="bridge_strength")
    for force, ref in ((hist, lambda r: history_ref(r, 0.07, 0.19, 20.0, 1.5, 1.3)),
                       (bridge, lambda r: bridge_ref(r, 1.0, 0.6, 1.7, 0.2, 0.5, 0.8))):
        ctx = force_context(force, 2, platform, box)
        for r in (0.9, R0 - 1e-9, R0 + 1e-9, 1.2, 1.35, 1.4999, 1.5001, R0 + 0.4999, R0 + 0.5001, 2.5):
            for origin in ((1.0, 2.0, 3.0), (8.9, 0.05, 10.95), (-20.0, 31.0, 4.0)):
                x0 = np.array(origin)
                e, f = _ef(ctx, [x0, x0 + r * d])
                e_ref, f_ref = ref(r)
                assert e == pytest.approx(e_ref, rel=1e-11, abs=1e-13), (force.getName(), r)
                np.testing.assert_allclose(f[1], f_ref * d, rtol=1e-9, atol=1e-12)  # far images: 1e-14 in r
                np.testing.assert_allclose(f[0], -f[1], rtol=0, atol=1e-14)
    # two beads of one grain never interact, whatever their state
    same = plugin.grain_state_pair_force("history", 2, [], [4, 4], [1.0, 1.0], k=20.0, r0=R0, cutoff=1.5,
                                         strength_name="history_strength")
    e, f = _ef(force_context(same, 2, platform, box), [[1, 1, 1], [1, 1, 2.1]])
    assert e == 0.0 and not f.any()


def _state_system(asm, effect, lj):
    return build_system(asm, [effect], bonds="harmonic", lj=lj, bonded="native")


@pytest.mark.parametrize("cls", [LoadHistoryAdhesion, CapillaryBridge])
@pytest.mark.parametrize("tiles", [1, 2])
def test_identical_to_the_effects_custom_force_with_a_state(small_packing, cls, tiles):
    """Random state, deformed packing: energy and forces of the kernel equal the CustomNonbondedForce's
    (Reference, double) on 8 and 64 grains, and in a box squeezed below twice the cut-off along z (image
    shifts) equal half of the two stacked copies' (where a grain meets its own image: left out)."""
    asm, _ = small_packing
    asm = asm.replicated(tiles, tiles, tiles)
    rng = np.random.default_rng(5)
    x = asm.positions + rng.normal(0, 0.06, asm.positions.shape)
    state = rng.uniform(0.0, 0.3, asm.n_particles) if cls is LoadHistoryAdhesion else \
        (rng.uniform(size=asm.n_particles) < 0.5).astype(float)
    res = {}
    for lj in ("custom", "plugin"):
        eff = cls(strength=1.7)
        system = _state_system(asm, eff, lj)
        ctx = make_context(system, openmm.VerletIntegrator(0.001), "Reference")
        eff.state = {eff.state_key: state.copy()}
        eff.push_state(ctx)
        res[lj] = _ef(ctx, x, {eff.group})
        assert eff._plugin is (lj == "plugin")
    (e_c, f_c), (e_p, f_p) = res["custom"], res["plugin"]
    assert e_c < 0 and e_p == pytest.approx(e_c, rel=1e-11)
    assert np.abs(f_p - f_c).max() <= 1e-11 * np.abs(f_c).max()
    names = [type(f).__name__ for f in _state_system(asm, cls(), "plugin").getForces()]
    assert "CustomNonbondedForce" not in names
    # image shifts: a cell 1.3 cut-offs high is half of its two stacked copies
    from riceomm.protocols.compression import stack_z

    z = 1.3 * 2.5
    flat = GrainAssembly(asm.grain, x * np.array([1, 1, z / asm.box[2]]), asm.box * np.array([1, 1, z / asm.box[2]]))
    two = GrainAssembly(asm.grain, stack_z(flat.positions, z, 2), flat.box * np.array([1, 1, 2]))
    eff = cls(strength=1.7)
    ctx = make_context(_state_system(flat, eff, "plugin"), openmm.VerletIntegrator(0.001), "Reference")
    eff.state = {eff.state_key: state.copy()}
    eff.push_state(ctx)
    e_p, f_p = _ef(ctx, flat.positions, {eff.group})
    eff2 = cls(strength=1.7)
    ctx2 = make_context(_state_system(two, eff2, "custom"), openmm.VerletIntegrator(0.001), "Reference")
    eff2.state = {eff2.state_key: np.concatenate([state, state])}
    eff2.push_state(ctx2)
    e_r, f_r = _ef(ctx2, two.positions, {eff2.group})
    assert e_p == pytest.approx(e_r / 2, rel=1e-11)
    assert np.abs(f_p - f_r[: asm.n_particles]).max() <= 1e-11 * np.abs(f_r).max()


def test_finite_differences_and_cpu_reference_agreement(small_packing):
    asm, _ = small_packing
    x = asm.positions + np.random.default_rng(2).normal(0, 0.05, asm.positions.shape)
    h = np.random.default_rng(3).uniform(0, 0.2, asm.n_particles)
    out = {}
    for platform in PLATFORMS:
        eff = LoadHistoryAdhesion()
        ctx = make_context(_state_system(asm, eff, "plugin"), openmm.VerletIntegrator(0.001), platform)
        eff.state = {"h": h}
        eff.push_state(ctx)
        out[platform] = (ctx, *_ef(ctx, x, {eff.group}))
    (ctx, e0, f0), (_, e1, f1) = out["Reference"], out[PLATFORMS[-1]]
    assert e1 == pytest.approx(e0, rel=1e-13) and np.abs(f1 - f0).max() <= 1e-13 * np.abs(f0).max()
    moved = np.argsort(-np.linalg.norm(f0, axis=1))[:3]
    step = 1e-6
    for p in moved:
        for d in range(3):
            xp, xm = x.copy(), x.copy()
            xp[p, d] += step
            xm[p, d] -= step
            fd = -(_ef(ctx, xp, {LoadHistoryAdhesion.group})[0] - _ef(ctx, xm, {LoadHistoryAdhesion.group})[0]) / (2 * step)
            assert f0[p, d] == pytest.approx(fd, rel=1e-6, abs=1e-7)


def test_live_strength_state_and_the_platform_it_runs_on(small_packing):
    asm, _ = small_packing
    x = asm.positions + np.random.default_rng(4).normal(0, 0.05, asm.positions.shape)
    eff = LoadHistoryAdhesion(strength=1.0)
    system = build_system(asm, [GrainHardness(K=100.0), GrainCore(), LJAdhesion(), eff], bonds="harmonic",
                          lj="plugin", bonded="plugin")
    assert choose_platform("auto", system) == "Reference"  # no CustomNonbondedForce left
    ctx = make_context(system, openmm.VerletIntegrator(0.001), "Reference")
    g = {eff.group}
    assert _ef(ctx, x, g)[0] == 0.0  # no history yet
    eff.state = {"h": np.full(asm.n_particles, 0.1)}
    eff.push_state(ctx)
    e1 = _ef(ctx, x, g)[0]
    eff.set_strength(ctx, 0.5)
    assert e1 < 0 and _ef(ctx, x, g)[0] == pytest.approx(0.5 * e1, rel=1e-13)
    eff.state = {"h": np.full(asm.n_particles, 0.2)}
    eff.push_state(ctx)
    assert _ef(ctx, x, g)[0] == pytest.approx(e1, rel=1e-13)  # twice the state at half the strength
    # the System written and read back carries kind, parameters and the state last set (as a
    # CustomNonbondedForce's per-particle parameters would)
    s2 = openmm.XmlSerializer.deserialize(openmm.XmlSerializer.serialize(system))
    c2 = make_context(s2, openmm.VerletIntegrator(0.001), "Reference")
    c2.setParameter(eff.strength_name, 0.5)
    assert _ef(c2, x, g)[0] == pytest.approx(e1, rel=1e-13)
    plugin.set_pair_state(next(f for f in s2.getForces() if f.getName() == "LoadHistoryAdhesion"),
                          np.zeros(asm.n_particles))
    assert _ef(c2, x, g)[0] == 0.0 and _ef(ctx, x, g)[0] == pytest.approx(e1, rel=1e-13)  # each its own


def test_dynamics_with_the_updater_follow_the_custom_force(small_packing):
    """Same packing, seed and effects on Reference: with LoadHistoryAdhesion strong and updated every
    20 steps, the kernel's run and the CustomNonbondedForce's stay together over 300 steps, with the
    same history."""
    asm, _ = small_packing
    runs = {}
    for lj in ("custom", "plugin"):
        eff = LoadHistoryAdhesion(strength=3.0, interval=20)
        sim = make_simulation(asm, [GrainHardness(K=100.0), GrainCore(), LJAdhesion(), eff],
                              EngineSettings(platform="Reference", lj=lj, temperature=0.3), seed=6)
        sim.step(300)
        runs[lj] = (sim.context.getState(getPositions=True).getPositions(asNumpy=True)._value, eff.state["h"].copy())
    assert runs["plugin"][1].max() > 0
    assert np.abs(runs["plugin"][0] - runs["custom"][0]).max() < 1e-6
    assert np.abs(runs["plugin"][1] - runs["custom"][1]).max() < 1e-6


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="kind='glue'"):
        plugin.grain_state_pair_force("glue", 2, [], [0, 1], [0, 0], k=1, r0=R0, cutoff=1.5, strength_name="s")
    with pytest.raises(ValueError, match=r"grain \(1\) and state \(2\)"):
        plugin.grain_state_pair_force("history", 2, [], [0], [0, 0], k=1, r0=R0, cutoff=1.5, strength_name="s")
    with pytest.raises(ValueError, match="need 0 < r0"):
        plugin.grain_state_pair_force("history", 2, [], [0, 1], [0, 0], k=1, r0=1.6, cutoff=1.5, strength_name="s")
    f = plugin.grain_state_pair_force("history", 2, [], [0, 1], [0, 0], k=1, r0=R0, cutoff=1.5, strength_name="s")
    with pytest.raises(ValueError, match="no history or bridge GrainPairForce of 3 particles"):
        plugin.set_pair_state(f, [0, 0, 0])
    lj = plugin.grain_pair_force(2, [], epsilon=1.0, sigma=1.0, cutoff=2.5)
    with pytest.raises(ValueError, match="no history or bridge"):
        plugin.set_pair_state(lj, [0, 0])


def test_a_subclass_with_its_own_pair_term_keeps_the_custom_force(small_packing):
    class SteeperHistory(LoadHistoryAdhesion, register=False):
        def expression(self):
            return super().expression().replace("*w;", "*w*w;", 1)

    assert SteeperHistory.pair_kind is None and LoadHistoryAdhesion.pair_kind == "history"
    asm, _ = small_packing
    eff = SteeperHistory()
    names = [type(f).__name__ for f in _state_system(asm, eff, "plugin").getForces()]
    assert "CustomNonbondedForce" in names and eff._plugin is False
    assert math.isclose(R0, 1.122462048309373)


def test_image_pairs_find_every_image_and_the_updaters_work_in_a_squeezed_cell(small_packing):
    """The effects' Python pair search (``inter_grain_pairs``) in a cell down to one cut-off, as the pair
    kernel's image shifts let a run go: every pair at every image within the cut-off exactly once
    (brute force over the images), the minimum image where the cell is twice the cut-off; the
    bead-state updaters and ContactDamping's forces in the squeezed cell equal those of its two
    stacked copies (exact periodic images)."""
    from riceomm.analysis.pairs import image_pairs, interacting_pairs
    from riceomm.effects import ContactDamping
    from riceomm.protocols.compression import stack_z

    rng = np.random.default_rng(8)
    box, rc = np.array([6.0, 5.5, 3.1]), 2.5
    x = rng.uniform(0, 1, (40, 3)) * box + rng.integers(-1, 2, (40, 3)) * box  # any image
    ii, jj = np.triu_indices(40, k=1)
    k = np.array(np.meshgrid(*[range(-4, 5)] * 3)).reshape(3, -1).T * box  # every image within reach
    d = (x[ii] - x[jj])[:, None, :] - k[None]
    near = np.linalg.norm(d, axis=2) < rc
    p_, k_ = np.nonzero(near)
    want = {(int(ii[a]), int(jj[a]), *np.round(d[a, b], 9)) for a, b in zip(p_, k_)}
    i, j, rij = image_pairs(x, box, rc)
    got = [(a, b, *np.round(d, 9)) for a, b, d in zip(i.tolist(), j.tolist(), rij)]
    assert len(got) == len(set(got)) and set(got) == want and len(want) > 40
    big = np.array([6.0, 5.5, 5.2])
    i1, j1, _ = image_pairs(x, big, rc)
    i2, j2, _ = interacting_pairs(x, big, rc)
    assert sorted(zip(i1, j1)) == sorted(zip(np.minimum(i2, j2), np.maximum(i2, j2)))
    with pytest.raises(ValueError, match="below the cutoff"):
        image_pairs(x, np.array([6.0, 5.5, 2.4]), rc)

    asm, _ = small_packing
    n = asm.n_particles
    z = 1.05 * 2.5  # below twice every effect's range (CapillaryBridge 1.62, ContactDamping 1.3)
    xs = (asm.positions + rng.normal(0, 0.05, asm.positions.shape)) * np.array([1, 1, z / asm.box[2]])
    cell = asm.box * np.array([1, 1, z / asm.box[2]])
    two, two_box = stack_z(xs, z, 2), cell * np.array([1, 1, 2])
    nb = asm.n_beads
    for eff in (CapillaryBridge(), LoadHistoryAdhesion()):
        old = rng.uniform(0, 0.2, n) if isinstance(eff, LoadHistoryAdhesion) else (rng.uniform(size=n) < 0.5) * 1.0
        one = eff.next_state(xs, cell, nb, old)
        both = eff.next_state(two, two_box, nb, np.concatenate([old, old]))
        assert np.allclose(one, both[:n], rtol=0, atol=1e-12) and np.allclose(one, both[n:], rtol=0, atol=1e-12)
        assert one.any()
    v = rng.normal(0, 0.2, xs.shape)
    damping = ContactDamping()
    f1 = damping.bead_forces(xs, v, cell, nb)
    f2 = damping.bead_forces(two, np.concatenate([v, v]), two_box, nb)
    assert np.abs(f1).max() > 0 and np.allclose(f1, f2[:n], rtol=1e-12, atol=1e-12)


def test_the_effects_pair_list_gives_the_full_search_and_skips_rebuilds(small_packing):
    """The effects' Verlet list (riceomm.effects.intergrain.PairList: ContactDamping, CapillaryBridge,
    LoadHistoryAdhesion) against the full search at every
    call, bit for bit (pairs, order, separations), over jittered beads and a box rescaled along z as a
    moulding does (affine: no rebuild for it) and a jump that must rebuild; a box below twice (range +
    skin) takes the full search."""
    from riceomm.effects.intergrain import PAIR_SKIN, PairList, inter_grain_pairs, sorted_pairs

    asm, _ = small_packing
    rng = np.random.default_rng(4)
    x, box, nb, rc = asm.positions.copy(), asm.box.copy(), asm.n_beads, 1.3
    pl, calls = PairList(rc), 0
    for k in range(40):
        x = x + rng.normal(0, 0.002, x.shape)
        if k % 2:
            new = box * np.array([1.0, 1.0, 0.995])
            x, box = x * new / box, new
        if k == 30:
            x[5] += 0.4  # one bead far beyond the skin: a rebuild
        builds = pl.builds
        got, want = pl.pairs(x, box, nb), sorted_pairs(*inter_grain_pairs(x, box, rc, nb))
        calls += 1
        for a, b in zip(got, want):
            np.testing.assert_array_equal(a, b)
        assert len(got[0]) > 50
        if k == 30:
            assert pl.builds == builds + 1
    assert 1 <= pl.builds <= 8 < calls
    small = np.array([box[0], box[1], 2 * (rc + PAIR_SKIN) - 0.1])
    xs = x * small / box
    for a, b in zip(pl.pairs(xs, small, nb), sorted_pairs(*inter_grain_pairs(xs, small, rc, nb))):
        np.testing.assert_array_equal(a, b)


def test_damping_pushes_its_held_forces_in_one_call_as_row_by_row(small_packing, monkeypatch):
    """ContactDamping's held forces set through the plugin's one call (set_external_parameters) give
    the run that setParticleParameters row by row gives, to the last bit (Reference, 300 steps,
    updates every 5)."""
    import types

    import riceomm.effects.damping as damping
    from riceomm.effects import Model

    asm, _ = small_packing
    eng = EngineSettings(platform="Reference")
    runs = []
    for bulk in (True, False):  # the damping's own use of the plugin only (the engine's kernels stay)
        monkeypatch.setattr(damping, "plugin", plugin if bulk else types.SimpleNamespace(available=lambda: False))
        model = Model(effects=[{"type": "ContactDamping", "strength": 3.0}])
        sim = make_simulation(asm, model.effects(), eng, seed=5)
        sim.step(300)
        st = sim.context.getState(getPositions=True, getVelocities=True)
        runs.append((st.getPositions(asNumpy=True)._value, st.getVelocities(asNumpy=True)._value,
                     sim.updaters[0].effect.state["force"].copy()))
    for a, b in zip(*runs):
        np.testing.assert_array_equal(a, b)
    assert np.abs(runs[0][2]).max() > 0  # the damping acted
    with pytest.raises(ValueError, match="no CustomExternalForce"):
        plugin.set_external_parameters(openmm.HarmonicBondForce(), [0], np.zeros((1, 6)))
    f = openmm.CustomExternalForce("fx*x")
    f.addPerParticleParameter("fx")
    f.addParticle(0, [0.0])
    with pytest.raises(ValueError, match=r"values of shape \(1, 2\), expected \(1, 1\)"):
        plugin.set_external_parameters(f, [0], np.zeros((1, 2)))
    with pytest.raises(ValueError, match="rows 5..5 outside the 1 particles"):
        plugin.set_external_parameters(f, [5], np.zeros((1, 1)))
    assert f.getParticleParameters(0)[1] == (0.0,)  # nothing set
