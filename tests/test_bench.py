"""The benchmark's correctness (no timings): the fast LJ kernel is the same potential, the LAMMPS
files describe the same model, the bench CLI parses."""

from __future__ import annotations

import argparse
import re

import numpy as np
import openmm
import pytest

from riceomm import units
from riceomm.analysis.pairs import interacting_pairs
from riceomm.bench import lammps as blmp
from riceomm.bench.cli import register
from riceomm.bench.core import REPRESENTATIONS, engine_settings, paper_run_steps, sized_assembly
from riceomm.effects import FastLJAdhesion, GrainCore, GrainHardness, LJAdhesion
from riceomm.effects.fast_lj import ENERGY_ONLY_GROUP
from riceomm.engine import EngineSettings, make_simulation
from riceomm.model.assembly import build_system
from riceomm.platforms import make_context


@pytest.fixture(scope="module")
def small_packing(small_grain):
    """8 small grains on a 2x2x2 grid, random orientations, 1.5 sigma gaps (no dynamics needed:
    inter-grain pairs lie within the 2.5 sigma cutoff, far intra-grain pairs too)."""
    from riceomm.model.packing import loose_assembly

    asm = loose_assembly(small_grain, (2, 2, 2), seed=3)
    x = asm.positions.reshape(asm.n_grains, asm.n_beads, 3)
    f = 0.7  # grain centres closer: some inter-grain pairs inside the WCA range too
    x = x + x.mean(axis=1, keepdims=True) * (f - 1)
    return type(asm)(asm.grain, x.reshape(-1, 3), asm.box * f), {}


def _energy_forces(system, pos, groups=-1):
    ctx = make_context(system, openmm.VerletIntegrator(0.001), "Reference")
    ctx.setPositions(pos)
    st = ctx.getState(getEnergy=True, getForces=True, groups=groups)
    return st.getPotentialEnergy()._value, st.getForces(asNumpy=True)._value


@pytest.mark.parametrize("eps,rc", [(1.0, 2.5), (0.5, 2.0 ** (1 / 6))])
def test_fast_lj_same_energy_and_forces(small_packing, eps, rc):
    asm, _ = small_packing
    ref = build_system(asm, [LJAdhesion(epsilon=eps, cutoff=rc)])
    fast = build_system(asm, [LJAdhesion(epsilon=eps, cutoff=rc)], lj="nonbonded")
    assert {f.getName() for f in fast.getForces()} >= {"FastLJAdhesion", "FastLJAdhesionShift"}
    e_ref, f_ref = _energy_forces(ref, asm.positions)
    e_fast, f_fast = _energy_forces(fast, asm.positions)
    assert e_fast == pytest.approx(e_ref, rel=1e-10, abs=1e-9)
    np.testing.assert_allclose(f_fast, f_ref, rtol=1e-9, atol=1e-9)
    # the NonbondedForce alone is the truncated LJ: it differs by the shift constant per pair inside rc
    e_nb, f_nb = _energy_forces(fast, asm.positions, groups={LJAdhesion.group})
    i, _, _ = interacting_pairs(asm.positions, asm.box, rc, asm.excluded_pairs())
    lj = LJAdhesion(epsilon=eps, cutoff=rc)
    assert len(i) > 0
    assert e_nb - e_ref == pytest.approx(4 * eps * lj._shift() * len(i), rel=1e-9, abs=1e-9)
    np.testing.assert_allclose(f_nb, f_ref, rtol=1e-9, atol=1e-9)
    # the shift term has no force
    _, f_shift = _energy_forces(fast, asm.positions, groups={ENERGY_ONLY_GROUP})
    assert np.abs(f_shift).max() == 0.0


def test_fast_lj_live_strength_and_epsilon(small_packing):
    asm, _ = small_packing
    pos = asm.positions
    fast = FastLJAdhesion(epsilon=1.0)
    system = build_system(asm, [fast])
    ctx = make_context(system, openmm.VerletIntegrator(0.001), "Reference")
    ctx.setPositions(pos)
    e1 = ctx.getState(getEnergy=True).getPotentialEnergy()._value
    fast.set_epsilon(ctx, 2.0)
    e2 = ctx.getState(getEnergy=True).getPotentialEnergy()._value
    assert e2 == pytest.approx(2 * e1, rel=1e-10)
    fast.set_strength(ctx, 0.0)
    st = ctx.getState(getEnergy=True, getForces=True)
    assert st.getPotentialEnergy()._value == 0.0
    assert np.abs(st.getForces(asNumpy=True)._value).max() == 0.0

    # a plain LJAdhesion built with lj="nonbonded": set_strength works, set_epsilon fails loudly
    plain = LJAdhesion(epsilon=1.0)
    ctx2 = make_context(build_system(asm, [plain], lj="nonbonded"), openmm.VerletIntegrator(0.001), "Reference")
    ctx2.setPositions(pos)
    assert ctx2.getState(getEnergy=True).getPotentialEnergy()._value == pytest.approx(e1, rel=1e-10)
    plain.set_strength(ctx2, 0.5)
    assert ctx2.getState(getEnergy=True).getPotentialEnergy()._value == pytest.approx(0.5 * e1, rel=1e-10)
    with pytest.raises(Exception, match="adhesion_epsilon"):
        plain.set_epsilon(ctx2, 2.0)


def test_engine_lj_setting(small_packing):
    asm, _ = small_packing
    with pytest.raises(ValueError, match="lj="):
        EngineSettings(lj="fancy")
    with pytest.raises(ValueError, match="lj="):
        build_system(asm, [LJAdhesion()], lj="fancy")
    # the default (native kernel) is left out of the dict (packing-cache keys and run.json as before)
    assert "lj" not in EngineSettings().to_dict() and EngineSettings().lj == "auto"
    assert EngineSettings(lj="custom").to_dict()["lj"] == "custom"
    assert EngineSettings(**EngineSettings(lj="custom").to_dict()).lj == "custom"
    sim = make_simulation(asm, [GrainHardness(K=100), LJAdhesion()],
                          EngineSettings(platform="Reference", lj="nonbonded", bonds="harmonic"), seed=1)
    mask = sim.integrator.getIntegrationForceGroups() & 0xFFFFFFFF
    assert not mask & (1 << ENERGY_ONLY_GROUP) and all(mask & (1 << g) for g in (0, 1, 2, 4))
    # without an energy-only term the integrator is left exactly as before (all groups)
    plain = make_simulation(asm, [GrainHardness(K=100), LJAdhesion()],
                            EngineSettings(platform="Reference", lj="custom"), seed=1)
    assert plain.integrator.getIntegrationForceGroups() & 0xFFFFFFFF == 0xFFFFFFFF
    sim.step(5)  # integrates without the energy-only term
    assert np.isfinite(sim.context.getState(getEnergy=True).getPotentialEnergy()._value)


def test_harmonic_bonds_at_rest_equal_reference_energy(small_grain):
    """At the reference geometry the stiff bonds are at rest: the harmonic and constrained
    representations have the same potential energy and the same non-bond forces."""
    from riceomm.model.packing import loose_assembly

    asm = loose_assembly(small_grain, (1, 1, 2), seed=2)
    eff = [GrainHardness(K=100), LJAdhesion()]
    e_c, _ = _energy_forces(build_system(asm, eff), asm.positions)
    e_h, _ = _energy_forces(build_system(asm, eff, bonds="harmonic"), asm.positions)
    assert e_h == pytest.approx(e_c, abs=1e-9)


def _data_counts(text):
    head = {}
    for key in ("atoms", "bonds", "angles", "atom types", "bond types", "angle types"):
        m = re.search(rf"^(\d+) {key}$", text, re.M)
        head[key] = int(m.group(1))
    box = [tuple(map(float, re.search(rf"^(\S+) (\S+) {a}lo {a}hi$", text, re.M).groups())) for a in "xyz"]
    return head, box


def _section(text, name, ncol):
    block = text.split(f"\n{name}")[1].split("\n\n", 2)[1]
    return np.array([list(map(float, ln.split()[:ncol])) for ln in block.strip().splitlines()])


def test_lammps_data_file(small_packing, tmp_path):
    asm, _ = small_packing
    g = asm.grain
    counts = blmp.write_lammps(asm, tmp_path, K=150.0, bond_k=4000.0, n_steps=10)
    text = (tmp_path / "data.riceomm").read_text()
    head, box = _data_counts(text)
    n_excl_bonds = len(g.excluded_pairs) - len(g.bonds)
    core_pairs = {(min(i, k), max(i, k)) for i, _j, k in g.angles.tolist()} - {tuple(sorted(b)) for b in g.bonds.tolist()}
    assert head["atoms"] == asm.n_particles
    assert head["bonds"] == asm.n_grains * (len(g.bonds) + n_excl_bonds)
    assert counts["bonds"] == asm.n_grains * len(g.bonds)
    assert counts["core_bonds"] == asm.n_grains * len(core_pairs)
    assert head["angles"] == asm.n_grains * len(g.angles)
    assert head["atom types"] == 1 and head["bond types"] == 3
    assert head["angle types"] == len(np.unique(np.round(np.degrees(g.theta0), 6)))
    np.testing.assert_allclose([b[1] - b[0] for b in box], asm.box, rtol=0, atol=1e-12)

    atoms = _section(text, "Atoms", 9)
    assert np.array_equal(atoms[:, 0], np.arange(1, asm.n_particles + 1))
    assert np.array_equal(atoms[:, 1], asm.grain_index + 1)  # molecule = grain
    unwrapped = atoms[:, 3:6] + atoms[:, 6:9] * asm.box
    np.testing.assert_allclose(unwrapped, asm.positions, atol=1e-9)
    assert np.all((atoms[:, 3:6] >= 0) & (atoms[:, 3:6] < asm.box))

    bonds = _section(text, "Bonds", 4).astype(int)
    real = bonds[bonds[:, 1] == 1][:, 2:] - 1
    np.testing.assert_array_equal(np.sort(real, axis=1), np.sort(asm.bonds(), axis=1))
    # 1-2 neighbours (real + zero-style bonds) = exactly riceomm's excluded pairs
    pairs = {tuple(sorted(p)) for p in (bonds[:, 2:] - 1).tolist()}
    assert pairs == {tuple(sorted(p)) for p in asm.excluded_pairs().tolist()}
    # the GrainCore bonds (type 3) are exactly the 1-3 pairs of the angles that are not bonds
    core = {tuple(sorted(p)) for p in (bonds[bonds[:, 1] == 3][:, 2:] - 1).tolist()}
    assert core == {(min(i, k), max(i, k)) for i, _j, k in asm._tile(g.angles).tolist()} - \
        {tuple(sorted(b)) for b in asm.bonds().tolist()}

    angles = _section(text, "Angles", 5).astype(int)
    tdeg = np.array(counts["angle_types_deg"])
    np.testing.assert_array_equal(angles[:, 2:] - 1, asm._tile(g.angles))
    np.testing.assert_allclose(tdeg[angles[:, 1] - 1], np.tile(np.degrees(g.theta0), asm.n_grains), atol=1e-5)

    inp = (tmp_path / "in.riceomm").read_text()
    assert "pair_modify shift yes" in inp and "special_bonds lj 0.0 1.0 1.0" in inp
    assert "bond_coeff 1 harmonic 2000.0 1.0" in inp        # LAMMPS K = k/2
    assert "bond_coeff 3 fene 0.0 50.0 1.0 0.85" in inp     # GrainCore: WCA, FENE spring K = 0
    assert re.search(r"angle_coeff \d+ 75\.0 ", inp)       # LAMMPS K = K/2
    kt = f"{units.PAPER_REDUCED_TEMPERATURE!r}"
    assert f"fix 2 all langevin {kt} {kt} 2.0 " in inp  # damp = 1/friction
    assert "fix 3 all deform 10 x trate 0.001 y trate 0.001 z trate -0.005 remap x" in inp


@pytest.mark.skipif(not blmp.lammps_status()["available"], reason="lammps not installed (optional)")
def test_lammps_energy_equals_riceomm(small_packing, tmp_path):
    """The LAMMPS input is the same potential: its initial energy equals riceomm's harmonic-bond System's."""
    from lammps import lammps

    asm, _ = small_packing
    K, bond_k, core_sigma = 120.0, 5000.0, 0.89  # core range 0.999 sigma: some 60-degree pairs inside
    x = asm.positions.copy()
    x += np.random.default_rng(0).normal(0, 0.02, x.shape)  # stretch bonds and bend angles a little
    asm2 = type(asm)(asm.grain, x, asm.box)
    blmp.write_lammps(asm2, tmp_path, K=K, bond_k=bond_k, n_steps=0, core_sigma=core_sigma)
    inp = (tmp_path / "in.riceomm").read_text().replace("thermo 0", "thermo_modify norm no\nthermo 1")
    (tmp_path / "in.riceomm").write_text(inp)
    lmp = lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    import os
    cwd = os.getcwd()
    try:
        os.chdir(tmp_path)
        lmp.file("in.riceomm")
        pe = lmp.get_thermo("pe")
    finally:
        os.chdir(cwd)
        lmp.close()
    core = GrainCore(sigma=core_sigma)
    e, _ = _energy_forces(build_system(asm2, [GrainHardness(K=K), core, LJAdhesion()], bonds="harmonic",
                                       bond_k=bond_k), x)
    e_core, _ = _energy_forces(build_system(asm2, [core], bonds="harmonic", bond_k=bond_k), x)
    e_bonds, _ = _energy_forces(build_system(asm2, [], bonds="harmonic", bond_k=bond_k), x)
    assert e_core - e_bonds > 1e-3  # the core term is really exercised
    assert pe == pytest.approx(e, rel=1e-7)


def test_bench_cli_and_helpers(small_packing):
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    register(sub)
    args = parser.parse_args(["bench", "--quick", "--sizes", "8,27", "--threads", "2", "--no-lammps",
                              "--out", "x.json"])
    assert args.quick and not args.lammps and args.sizes == "8,27" and args.out == "x.json" and callable(args.func)
    assert parser.parse_args(["bench"]).lammps is True
    bad = parser.parse_args(["bench", "--sizes", "8,x"])
    with pytest.raises(ValueError, match="--sizes"):
        bad.func(bad)
    # Simulation 1: strain 0.8 at true rate 0.005/tau = 321.9 tau -> 322 frames of 1 tau
    assert paper_run_steps(0.001) == 322_000 and paper_run_steps(0.002) == 161_000
    assert engine_settings("reference").bonds == "constraints" and REPRESENTATIONS["reference"]["dt"] == 0.001
    asm, _ = small_packing
    big = sized_assembly(64, {8: asm})
    assert big.n_grains == 64 and np.allclose(big.box, 2 * asm.box)
    assert sized_assembly(16, {8: asm}).n_grains == 16


def test_paper_run_estimate_stacks_when_the_box_needs_it():
    """27 grains until the box (17.86 sigma, rate 0.005/tau) reaches 2 x 2.5 sigma at 254.6 tau, then 54."""
    from riceomm.bench.core import time_to_solution

    t = time_to_solution(100.0, 50.0, 0.001, setup_s=2.0, box_z=17.86)
    assert t["steps"] == 322_000 and t["stacked_at_step"] == 254_000
    assert t["wall_s"] == pytest.approx(2.0 + 254_000 / 100.0 + 68_000 / 50.0)
    assert time_to_solution(100.0, 50.0, 0.001, 0.0)["wall_s"] == pytest.approx(322_000 / 50.0)  # no stacking info
    images = time_to_solution(100.0, 50.0, 0.001, setup_s=2.0, box_z=17.86, stacks=False)  # the pair kernel
    assert images["stacked_at_step"] == 322_000 and images["wall_s"] == pytest.approx(2.0 + 322_000 / 100.0)
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers(dest="command"))
    bad = parser.parse_args(["bench", "--paper-run", "nope"])
    with pytest.raises(ValueError, match="--paper-run"):
        bad.func(bad)


def test_steal_fraction_is_the_stolen_share_of_the_cpu_time_between_two_readings():
    from riceomm.bench.core import cpu_ticks, steal_fraction

    before = dict(user=100, nice=0, system=10, idle=50, iowait=0, irq=0, softirq=0, steal=40)
    after = dict(user=160, nice=0, system=20, idle=50, iowait=0, irq=0, softirq=0, steal=70)  # 100 ticks, 30 stolen
    assert steal_fraction(before, after) == 0.3
    assert steal_fraction(before, before) is None and steal_fraction(None, after) is None
    now = cpu_ticks()
    assert now is None or (set(now) >= {"user", "idle", "steal"} and all(v >= 0 for v in now.values()))
