"""The C++ GrainPairForce (riceomm.kernels): two-bead LJ against the analytic formula, periodic
images, exclusions, identity with LJAdhesion's CustomNonbondedForce, a Verlet list that never misses a
pair while the box is compressed, live parameters, errors, serialisation."""

from __future__ import annotations

import numpy as np
import openmm
import pytest

from riceomm.effects import GrainCore, GrainHardness, LJAdhesion
from riceomm.engine import EngineSettings, make_simulation
from riceomm.kernels import plugin
from riceomm.model.assembly import build_system, set_box
from riceomm.platforms import make_context

from conftest import PLATFORMS, assert_finite_difference_forces, energy_forces as _ef, final_positions, force_context, requires_plugin

pytestmark = requires_plugin

RC = 2.5


def lj_ref(r, eps=1.0, sig=1.0, rc=RC):
    """Cut-and-shifted LJ energy [epsilon] and -dU/dr [epsilon/sigma], written out independently."""
    u = lambda x: 4 * eps * ((sig / x) ** 12 - (sig / x) ** 6)
    e = u(r) - u(rc) if r < rc else 0.0
    f = 24 * eps * (2 * (sig / r) ** 12 - (sig / r) ** 6) / r if r < rc else 0.0
    return e, f


@pytest.mark.parametrize("platform", PLATFORMS)
def test_two_beads_against_the_analytic_cut_and_shifted_lj(platform):
    box = (10.0, 11.0, 12.0)
    ctx = force_context(plugin.grain_pair_force(2, [], epsilon=1.7, sigma=1.1, cutoff=RC), 2, platform, box)
    direction = np.array([0.48, -0.6, 0.64])
    for r in (0.95, 1.1 * 2 ** (1 / 6), 1.6, 2.2, 2.4999, 2.5001, 3.0):
        for origin in ((1.0, 2.0, 3.0), (9.8, 0.2, 11.9), (-25.0, 40.0, 7.0)):  # inside, across faces, far images
            x0 = np.array(origin)
            x = np.array([x0, x0 + r * direction])
            e, f = _ef(ctx, x)
            e_ref, f_ref = lj_ref(r, eps=1.7, sig=1.1)
            assert e == pytest.approx(e_ref, rel=1e-12, abs=1e-14)
            np.testing.assert_allclose(f[1], f_ref * direction, rtol=1e-12, atol=1e-12)  # f = 0 at the minimum
            np.testing.assert_allclose(f[0], -f[1], rtol=0, atol=1e-14)  # Newton's third law
    # the minimum image: beads 1 sigma apart through the x face
    e, f = _ef(ctx, [[0.2, 5.0, 5.0], [9.2, 5.0, 5.0]])
    assert e == pytest.approx(lj_ref(1.0, eps=1.7, sig=1.1)[0], rel=1e-12)
    assert f[0, 0] > 0 and f[1, 0] < 0  # repulsive (1.0 < 2^(1/6) 1.1): pushed apart through the face


def test_finite_difference_forces_and_exclusions():
    rng = np.random.default_rng(11)
    n, box = 40, np.array([7.0, 7.5, 8.0])
    grid = np.stack(np.meshgrid(np.arange(4), np.arange(4), np.arange(3), indexing="ij"), -1).reshape(-1, 3)
    x = (grid[:n] + 0.5 + rng.normal(0, 0.12, (n, 3))) * box / (4, 4, 3)  # no overlaps, some pairs near rc
    excl = [(0, 1), (2, 5), (7, 30), (3, 39)]
    ctx = force_context(plugin.grain_pair_force(n, excl, epsilon=1.0, sigma=1.0, cutoff=RC, skin=0.0), n, box=box)
    e_ref = minimum_image_reference(x, box, excl)[0]  # every non-excluded pair at its minimum image
    e, f = _ef(ctx, x)
    assert e == pytest.approx(e_ref, rel=1e-11)
    assert_finite_difference_forces(ctx, x, f, particles=(0, 1, 17), rel=1e-5, abs=1e-5)
    assert np.abs(f.sum(axis=0)).max() < 1e-9 * max(1.0, np.abs(f).max())


@pytest.mark.parametrize("box", [(5.3, 5.3, 5.3), (12.0, 11.0, 5.2), (5.4, 8.0, 13.5), (16.0, 16.0, 16.0)])
def test_list_build_for_flat_and_small_boxes(box):
    """Boxes with 2, 3 and more cell-list cells per edge (a compressed packing ends near 2 x cutoff in
    z): energy and forces against an all-pairs minimum-image sum written out in numpy."""
    rng = np.random.default_rng(13)
    box = np.array(box)
    m = np.maximum(1, np.round(box / 1.15).astype(int))  # a jittered lattice, spacing ~1.15 sigma
    grid = np.stack(np.meshgrid(*(np.arange(k) for k in m), indexing="ij"), -1).reshape(-1, 3)
    x = (grid + 0.5 + rng.normal(0, 0.08, grid.shape)) * box / m
    n = len(x)
    excl = np.array([(i, i + 1) for i in range(0, n - 1, 3)])
    d = x[None, :, :] - x[:, None, :]
    d -= box * np.round(d / box)
    r = np.linalg.norm(d, axis=-1)
    iu = np.triu_indices(n, 1)
    keep = np.ones(len(iu[0]), bool)
    keep[np.searchsorted(iu[0] * n + iu[1], excl[:, 0] * n + excl[:, 1])] = False
    ri, rj, rr = iu[0][keep], iu[1][keep], r[iu][keep]
    inside = rr < RC
    e_ref = sum(lj_ref(v)[0] for v in rr[inside])
    f_ref = np.zeros((n, 3))
    fmag = np.array([lj_ref(v)[1] for v in rr[inside]])
    dv = d[ri[inside], rj[inside]] / rr[inside][:, None] * fmag[:, None]  # force on j
    np.add.at(f_ref, rj[inside], dv)
    np.add.at(f_ref, ri[inside], -dv)
    ctx = force_context(plugin.grain_pair_force(n, excl, epsilon=1.0, sigma=1.0, cutoff=RC), n, box=box)
    e, f = _ef(ctx, x)
    assert e == pytest.approx(e_ref, rel=1e-10)
    assert np.abs(f - f_ref).max() <= 1e-10 * np.abs(f_ref).max()


def lj_sum(n, separations, rc=RC):
    """Energy [epsilon] and forces [epsilon/sigma], shape (n, 3), of the cut-and-shifted LJ summed over
    ``separations``: (i, j, d) with d = x_j - x_i at the image counted [sigma]."""
    e, f = 0.0, np.zeros((n, 3))
    for i, j, d in separations:
        r = np.linalg.norm(d)
        if r < rc:
            ei, fi = lj_ref(r, rc=rc)
            e += ei
            f[j] += fi * d / r
            f[i] -= fi * d / r
    return e, f


def minimum_image_reference(x, box, excl, rc=RC):
    """Energy [epsilon] and forces [epsilon/sigma] of every non-excluded pair at its minimum image,
    written out in numpy: x (n, 3) [sigma], box (3,) [sigma], excl: pairs (i, j)."""
    n = len(x)
    excluded = {(min(a, b), max(a, b)) for a, b in excl}

    def separations():
        for i in range(n):
            for j in range(i + 1, n):
                if (i, j) not in excluded:
                    d = x[j] - x[i]
                    yield i, j, d - box * np.round(d / box)

    return lj_sum(n, separations(), rc)


@pytest.mark.parametrize("layout", ["contiguous", "interleaved", "runs"])
def test_list_build_skips_only_excluded_partners(layout):
    """The minimum-image build (each column's z cells as contiguous runs of the cell list, images from
    the cells' box crossings with 5+ cells per edge) leaves out excluded pairs only: grains as
    contiguous blocks of beads with all their pairs excluded, grains interleaved (i % 4), and runs of
    excluded neighbours with gaps; energy and forces against the all-pairs sum, also after moves
    that rebuild the list."""
    rng = np.random.default_rng(17)
    box = np.array([9.0, 8.0, 8.5])
    m = np.round(box / 1.1).astype(int)
    grid = np.stack(np.meshgrid(*(np.arange(k) for k in m), indexing="ij"), -1).reshape(-1, 3)
    x = (grid + 0.5 + rng.normal(0, 0.08, grid.shape)) * box / m
    n = len(x)
    if layout == "contiguous":
        grain = np.arange(n) // 40
    elif layout == "interleaved":
        grain = np.arange(n) % 4
    if layout == "runs":
        excl = [(i, i + k) for i in range(n) for k in (1, 2, 3, 5) if i + k < n and (i // 7) % 2 == 0]
    else:
        excl = [(i, j) for i in range(n) for j in range(i + 1, n) if grain[i] == grain[j]]
    ctx = force_context(plugin.grain_pair_force(n, excl, epsilon=1.0, sigma=1.0, cutoff=RC), n, box=box)
    for step in range(3):
        e_ref, f_ref = minimum_image_reference(x, box, excl)
        e, f = _ef(ctx, x)
        assert e == pytest.approx(e_ref, rel=1e-10)
        assert np.abs(f - f_ref).max() <= 1e-10 * np.abs(f_ref).max()
        x = x + rng.normal(0, 0.3, x.shape)  # past the skin: the next evaluation rebuilds


def all_images_reference(x, box, excl, rc=RC):
    """Energy [epsilon] and forces [epsilon/sigma] summed over every periodic image within rc, written
    out in numpy: x (n, 3) raw positions [sigma], box (3,) [sigma], excl (m, 2) pairs whose image
    at the raw displacement x_j - x_i (their grain's) is left out; their other images count."""
    n = len(x)
    excluded = {(min(a, b), max(a, b)) for a, b in excl}
    reach = np.ceil(rc / box).astype(int) + 1
    shifts = np.stack(np.meshgrid(*(np.arange(-k, k + 1) for k in reach), indexing="ij"), -1).reshape(-1, 3)

    def separations():
        for i in range(n):
            for j in range(i, n):
                d0 = x[j] - x[i]
                base = -np.round(d0 / box).astype(int)
                for s in shifts + base:
                    if i == j and tuple(s) <= (0, 0, 0):  # a bead's own images: each pair of them once
                        continue
                    if (i, j) in excluded and not s.any():
                        continue
                    yield i, j, d0 + s * box

    return lj_sum(n, separations(), rc)


@pytest.mark.parametrize("platform", PLATFORMS)
@pytest.mark.parametrize("box", [(6.0, 6.0, 3.0), (5.0, 7.0, 2.6), (4.0, 4.0, 4.0), (5.15, 9.0, 5.15)])
def test_boxes_below_twice_the_cutoff_hold_every_image(platform, box):
    """A box edge below 2 (cut-off + skin): the list holds image shifts. Against an all-images sum in
    numpy, raw positions scattered over several boxes, excluded pairs whose other images interact,
    and finite differences."""
    rng = np.random.default_rng(17)
    box = np.array(box)
    m = np.maximum(1, np.round(box / 1.2).astype(int))  # a jittered lattice, no overlaps
    grid = np.stack(np.meshgrid(*(np.arange(k) for k in m), indexing="ij"), -1).reshape(-1, 3)
    x = (grid + 0.5 + rng.normal(0, 0.08, grid.shape)) * box / m
    n = len(x)
    pairs = np.array([(i, j) for i in range(n) for j in range(i + 1, n)])
    d = x[pairs[:, 1]] - x[pairs[:, 0]]
    close = pairs[np.linalg.norm(d - box * np.round(d / box), axis=1) < 2.0]
    excl = close[:: 3]
    x_raw = x.copy()
    for a, b in excl:  # the excluded pair whole in raw positions (a grain), at its minimum image
        d = x_raw[b] - x_raw[a]
        x_raw[b] -= box * np.round(d / box)
    x_raw += box * rng.integers(-2, 3, (n, 3)) * ~np.isin(np.arange(n), excl)[:, None]  # far raw images
    e_ref, f_ref = all_images_reference(x_raw, box, excl)
    ctx = force_context(plugin.grain_pair_force(n, excl, epsilon=1.0, sigma=1.0, cutoff=RC), n, platform, box)
    e, f = _ef(ctx, x_raw)
    assert e == pytest.approx(e_ref, rel=1e-11)
    assert np.abs(f - f_ref).max() <= 1e-11 * np.abs(f_ref).max()
    assert_finite_difference_forces(ctx, x_raw, f, particles=(0, n // 2), rel=1e-5, abs=1e-5)


def test_a_compressed_cell_is_half_of_its_two_stacked_copies_at_every_step(small_packing):
    """Langevin dynamics of one packing while its box z shrinks through twice the cut-off (the list
    switches to image shifts) down to 1.3 cut-offs: at every check energy and forces equal half the
    energy and the forces of the two stacked copies in OpenMM's CustomNonbondedForce (minimum image
    in a box of twice the height), the list built long before."""
    from riceomm.protocols.compression import stack_z
    from riceomm.protocols.updaters import rescale_grains

    asm, _ = small_packing
    asm = asm.replicated(2, 2, 1)
    effects = [GrainHardness(K=100.0), GrainCore(), LJAdhesion()]
    sim = make_simulation(asm, effects, EngineSettings(platform="Reference", lj="plugin", temperature=0.3), seed=4)
    two = asm.replicated(1, 1, 2)
    ref = make_context(build_system(two, [LJAdhesion()], bonds="harmonic", lj="custom", bonded="native"),
                       openmm.VerletIntegrator(0.001), "Reference")
    lj_group = {LJAdhesion.group}
    box = asm.box.copy()
    z_end = 1.3 * RC
    blocks = 24
    shrink = (z_end / box[2]) ** (1 / (4 * blocks))
    builds0 = plugin.pair_list_builds()
    for block in range(blocks):
        for _ in range(4):
            sim.step(5)
            st = sim.context.getState(getPositions=True)
            new = box * np.array([1.0, 1.0, shrink])
            rescale_grains(sim.context, st.getPositions(asNumpy=True)._value, box, new, asm.n_beads)
            box = new
        st = sim.context.getState(getPositions=True, getForces=True, getEnergy=True, groups=lj_group)
        x = st.getPositions(asNumpy=True)._value
        set_box(ref, box * np.array([1.0, 1.0, 2.0]))
        e_r, f_r = _ef(ref, stack_z(x, box[2], 2), lj_group)
        f_p = st.getForces(asNumpy=True)._value
        assert st.getPotentialEnergy()._value == pytest.approx(e_r / 2, rel=1e-9), f"block {block}"
        assert np.abs(f_p - f_r[: len(x)]).max() <= 1e-9 * np.abs(f_r).max(), f"block {block}"
    assert box[2] < 2 * RC
    assert 1 <= plugin.pair_list_builds() - builds0 < 4 * 5 * blocks // 2


def _custom_and_plugin(asm, effects_factory, platform):
    out = {}
    for kind in ("custom", "plugin"):
        s = build_system(asm, effects_factory(), bonds="harmonic", lj=kind, bonded="native")
        out[kind] = make_context(s, openmm.VerletIntegrator(0.001), platform)
    return out


@pytest.mark.parametrize("platform", PLATFORMS)
@pytest.mark.parametrize("tiles", [1, 2])  # 1: 2 cells per edge (neighbour cells repeat), 2: >= 3 cells
def test_identical_to_the_custom_nonbonded_force_on_a_deformed_packing(small_packing, platform, tiles):
    asm, _ = small_packing
    asm = asm.replicated(tiles, tiles, tiles)
    x = asm.positions + np.random.default_rng(7).normal(0, 0.05, asm.positions.shape)
    ctxs = _custom_and_plugin(asm, lambda: [LJAdhesion(epsilon=1.3)], platform)
    (e_c, f_c), (e_p, f_p) = (_ef(ctxs[k], x) for k in ("custom", "plugin"))
    # the CPU platform's CustomNonbondedForce is single precision; the plugin is double on both
    tol = 1e-10 if platform == "Reference" else 2e-5  # the CPU custom force: single precision, threaded sums
    assert e_p == pytest.approx(e_c, rel=tol)
    assert np.abs(f_p - f_c).max() <= tol * np.abs(f_c).max()
    names = [f.getName() for f in ctxs["plugin"].getSystem().getForces()]
    assert names.count("LJAdhesion") == 1 and not any(isinstance(f, (openmm.CustomNonbondedForce, openmm.NonbondedForce))
                                                      for f in ctxs["plugin"].getSystem().getForces())


def test_cpu_and_reference_agree_to_double_precision(small_packing):
    asm, _ = small_packing
    asm = asm.replicated(2, 2, 2)
    x = asm.positions + np.random.default_rng(3).normal(0, 0.05, asm.positions.shape)
    res = {}
    for platform in PLATFORMS:
        s = build_system(asm, [LJAdhesion()], bonds="harmonic", lj="plugin", bonded="native")
        res[platform] = _ef(make_context(s, openmm.VerletIntegrator(0.001), platform), x, groups={2})
    (e0, f0), (e1, f1) = res["Reference"], res[PLATFORMS[-1]]
    assert e1 == pytest.approx(e0, rel=1e-12)
    assert np.abs(f1 - f0).max() <= 1e-12 * np.abs(f0).max()


def test_verlet_list_never_misses_a_pair_while_the_box_is_compressed(small_packing):
    """Langevin dynamics with the box rescaled every 5 steps (z shrinks 10 %): at every check the
    plugin's forces (its list built long before) equal those of a fresh CustomNonbondedForce Context."""
    from riceomm.protocols.updaters import rescale_grains

    asm, _ = small_packing
    asm = asm.replicated(2, 2, 2)
    effects = [GrainHardness(K=100.0), GrainCore(), LJAdhesion()]
    sim = make_simulation(asm, effects, EngineSettings(platform="CPU", lj="plugin", temperature=0.3), seed=4)
    ref = make_context(build_system(asm, [LJAdhesion()], bonds="harmonic", lj="custom", bonded="native"),
                       openmm.VerletIntegrator(0.001), "Reference")
    lj_group = {LJAdhesion.group}
    builds0 = plugin.pair_list_builds()
    box = asm.box.copy()
    for block in range(20):
        for _ in range(4):
            sim.step(5)
            st = sim.context.getState(getPositions=True)
            new = box * np.array([1.0, 1.0, 1.0 - 0.1 / 80])
            rescale_grains(sim.context, st.getPositions(asNumpy=True)._value, box, new, asm.n_beads)
            box = new
        st = sim.context.getState(getPositions=True, getForces=True, getEnergy=True, groups=lj_group)
        x = st.getPositions(asNumpy=True)._value
        set_box(ref, box)
        e_r, f_r = _ef(ref, x, lj_group)
        f_p = st.getForces(asNumpy=True)._value
        assert st.getPotentialEnergy()._value == pytest.approx(e_r, rel=1e-9), f"block {block}"
        assert np.abs(f_p - f_r).max() <= 1e-9 * np.abs(f_r).max(), f"block {block}"
    builds = plugin.pair_list_builds() - builds0
    assert 1 <= builds < 400 // 2  # rebuilt when needed, not every step


def test_live_epsilon_and_strength_through_the_effect(small_packing):
    asm, _ = small_packing
    x = asm.positions + np.random.default_rng(8).normal(0, 0.04, asm.positions.shape)
    rows = {}
    for kind in ("custom", "plugin"):
        lj = LJAdhesion(epsilon=1.0)
        ctx = make_context(build_system(asm, [lj], bonds="harmonic", lj=kind, bonded="native"),
                           openmm.VerletIntegrator(0.001), "Reference")
        row = [_ef(ctx, x, {2})[0]]
        lj.set_epsilon(ctx, 2.0)
        row.append(_ef(ctx, x, {2})[0])
        lj.set_strength(ctx, 0.25)
        row.append(_ef(ctx, x, {2})[0])
        lj.set_strength(ctx, 0.0)
        row.append(_ef(ctx, x, {2})[0])
        rows[kind] = row
    np.testing.assert_allclose(rows["plugin"], rows["custom"], rtol=1e-10, atol=1e-12)
    e = rows["plugin"]
    assert e[1] == pytest.approx(2 * e[0], rel=1e-12) and e[2] == pytest.approx(0.5 * e[0], rel=1e-12) and e[3] == 0.0


def test_box_too_small_triclinic_and_bad_input_are_named():
    ctx = force_context(plugin.grain_pair_force(2, [], epsilon=1.0, sigma=1.0, cutoff=RC), 2, box=(2.4, 10.0, 10.0))
    with pytest.raises(openmm.OpenMMException, match=r"box edge 0 = 2.4 sigma is smaller than the cut-off 2.5"):
        _ef(ctx, [[1, 1, 1], [2, 2, 2]])
    ctx = force_context(plugin.grain_pair_force(2, [], epsilon=1.0, sigma=1.0, cutoff=RC), 2, box=(10.0, 10.0, 10.0))
    ctx.setPeriodicBoxVectors((10, 0, 0), (1, 10, 0), (0, 0, 10))
    with pytest.raises(openmm.OpenMMException, match="orthorhombic"):
        _ef(ctx, [[1, 1, 1], [2, 2, 2]])
    with pytest.raises(ValueError, match="exclusions index beads outside 0..1"):
        plugin.grain_pair_force(2, [(0, 2)], epsilon=1.0, sigma=1.0, cutoff=RC)
    with pytest.raises(ValueError, match="skin=-0.1"):
        plugin.grain_pair_force(2, [], epsilon=1.0, sigma=1.0, cutoff=RC, skin=-0.1)
    with pytest.raises(ValueError, match="lj='fused'"):
        EngineSettings(lj="fused")


def test_xml_round_trip_and_dynamics_follow_the_custom_force(small_packing):
    asm, _ = small_packing
    x = asm.positions + np.random.default_rng(9).normal(0, 0.03, asm.positions.shape)
    s = build_system(asm, [GrainHardness(K=100.0), LJAdhesion()], bonds="harmonic", lj="plugin")
    s2 = openmm.XmlSerializer.deserialize(openmm.XmlSerializer.serialize(s))
    e1 = _ef(make_context(s, openmm.VerletIntegrator(0.001), "Reference"), x)[0]
    e2 = _ef(make_context(s2, openmm.VerletIntegrator(0.001), "Reference"), x)[0]
    assert e1 == e2
    # same start, same seed: plugin and CustomNonbondedForce Langevin runs stay together (Reference)
    pos = {kind: final_positions(asm, [GrainHardness(K=100.0), GrainCore(), LJAdhesion()],
                                 EngineSettings(platform="Reference", lj=kind), seed=5, steps=200)
           for kind in ("custom", "plugin")}
    assert np.abs(pos["plugin"] - pos["custom"]).max() < 1e-6


def test_engine_default_uses_the_pair_kernel_and_keeps_run_keys():
    st = EngineSettings(platform="Reference")
    assert st.lj == "auto" and st.lj_kernel() == "plugin"
    assert "lj" not in st.to_dict()  # packing cache keys and run.json as before the plugin
    assert EngineSettings(platform="Reference", lj="custom").to_dict()["lj"] == "custom"
    assert EngineSettings(**EngineSettings(platform="Reference", lj="plugin").to_dict()).lj == "plugin"


def test_only_the_pair_kernel_takes_a_box_below_twice_the_cutoff(small_packing):
    """build_system at a box of 1.5 cut-offs: accepted on riceomm's pair kernel (image shifts), refused
    on OpenMM's CustomNonbondedForce with the edge named; handles_small_boxes tells them apart."""
    from riceomm.model.assembly import BoxTooSmallError, GrainAssembly

    asm, _ = small_packing
    flat = GrainAssembly(asm.grain, asm.positions, asm.box * np.array([1.0, 1.0, 1.5 * RC / asm.box[2]]))
    s = build_system(flat, [GrainHardness(K=100.0), LJAdhesion()], bonds="harmonic", lj="plugin", bonded="plugin")
    assert plugin.handles_small_boxes(s)
    with pytest.raises(BoxTooSmallError, match=r"edge Lz=3.75 sigma is below twice the cutoff"):
        build_system(flat, [GrainHardness(K=100.0), LJAdhesion()], bonds="harmonic", lj="custom", bonded="plugin")
    assert not plugin.handles_small_boxes(build_system(asm, [LJAdhesion()], bonds="harmonic", lj="custom"))
    tiny = GrainAssembly(asm.grain, asm.positions, asm.box * np.array([1.0, 1.0, 0.9 * RC / asm.box[2]]))
    with pytest.raises(BoxTooSmallError, match=r"below 1 x the cutoff"):
        build_system(tiny, [LJAdhesion()], bonds="harmonic", lj="plugin", bonded="plugin")
