"""Rigid bonds (bonds="constraints") on a compressed soft grain (K = 10).

OpenMM's constraint solver (CCMA) builds its coupling matrix once per Context from the angles of a
HarmonicAngleForce; built from the reference angles theta0 it stops converging once a soft grain has
bent far from them (its contraction rate passes 1, benchmarks/constraints_soft.py) and the run ends in
NaN. riceomm.engine.ConstraintCouplingRefresh rebuilds it from the current angles.
"""

from __future__ import annotations

import numpy as np
import openmm
import pytest

from riceomm import units
from riceomm.effects import Model
from riceomm.engine import ConstraintCouplingRefresh, EngineSettings, make_simulation, read_state
from riceomm.model.assembly import CONSTRAINT_COUPLING, GrainAssembly, bond_angles
from riceomm.model.grain import GrainSpec, build_grain
from riceomm.model.packing import loose_assembly
from riceomm.protocols.schedule import UniaxialTrueStrain
from riceomm.protocols.updaters import rescale_grains

CONSTRAINED = EngineSettings(platform="Reference", bonds="constraints")


def bond_error(pos, asm):
    b = asm.bonds()
    return float(np.abs(np.linalg.norm(pos[b[:, 0]] - pos[b[:, 1]], axis=1) - 1.0).max())


def squeeze(asm, settings, steps, rate=1.0, sim=None, seed=1):
    """``steps`` Langevin steps of a K = 10 grain while its periodic box shrinks along z at true rate
    ``rate`` [1/tau] (the protocol's box rescale every 10 steps); returns the Simulation."""
    sim = sim or make_simulation(asm, Model(K=10.0).effects(), settings, seed)
    box0 = read_state(sim.context)["box"]
    sched = UniaxialTrueStrain(tuple(box0), rate, 0.2)
    for c in range(0, steps, 10):
        if c:
            st = read_state(sim.context)
            rescale_grains(sim.context, st["positions"], st["box"], sched(c * settings.dt), asm.n_beads)
        sim.step(10)
    return sim


@pytest.fixture(scope="module")
def squeezed():
    """One 125-bead grain, K = 10, squeezed by its own periodic images (stiff harmonic bonds, fast) until
    its angles are 40+ degrees from theta0; then its bonds are set rigid (constrained Context)."""
    grain = build_grain(GrainSpec())
    asm = loose_assembly(grain, (1, 1, 1), seed=1)
    sim = squeeze(asm, EngineSettings(platform="Reference"), 900)
    st = read_state(sim.context, velocities=True)
    return GrainAssembly(grain, st["positions"], st["box"]), st["velocities"]


def test_squeezed_grain_is_beyond_the_solver_matrix_of_theta0(squeezed):
    """The premise: at this geometry CCMA with the matrix of theta0 diverges (rate > 1) and fails on its
    own (applyConstraints from the same positions), with the matrix of the current angles it converges."""
    asm, _ = squeezed
    sim = make_simulation(asm, Model(K=10.0).effects(), CONSTRAINED, seed=1)
    force = next(f for f in sim.system.getForces() if f.getName() == CONSTRAINT_COUPLING)
    model = ConstraintCouplingRefresh(force, asm)
    theta = bond_angles(asm.positions, model.triplets, asm.box)
    assert np.degrees(np.abs(theta - model.theta).max()) > 40
    assert model.rate(theta, iterations=60) > 1.2
    left = {}
    for name, angles in (("theta0", model.theta), ("current", theta)):
        for n, ((i, j, k), t) in enumerate(zip(model.triplets, angles)):
            force.setAngleParameters(n, int(i), int(j), int(k), float(t), 0.0)
        ctx = openmm.Context(sim.system, openmm.VerletIntegrator(0.001), openmm.Platform.getPlatformByName("Reference"))
        ctx.setPeriodicBoxVectors(*sim.context.getState().getPeriodicBoxVectors())
        ctx.setPositions(asm.positions * units.LENGTH)
        ctx.applyConstraints(1e-6)
        left[name] = bond_error(ctx.getState(getPositions=True).getPositions(asNumpy=True)._value, asm)
    assert not left["theta0"] < 1e-3  # unconverged (or NaN)
    assert left["current"] < 2e-6


def test_constrained_soft_grain_survives_further_compression(squeezed):
    """Before the fix this Context took CCMA's matrix from theta0 and the first steps ended in NaN
    (bond error 1e-1 and up, then an OpenMMException); now it is rebuilt before the first step and
    whenever the solver would converge slower than rate 0.5."""
    asm, vel = squeezed
    sim = make_simulation(asm, Model(K=10.0).effects(), CONSTRAINED, seed=2, velocities=vel)
    sim = squeeze(asm, CONSTRAINED, 300, sim=sim)
    st = read_state(sim.context, energy=True)
    assert np.isfinite(st["potential"]) and np.all(np.isfinite(st["positions"]))
    assert bond_error(st["positions"], asm) < 2e-6
    refresh = next(r for r in sim.reporters if isinstance(r, ConstraintCouplingRefresh))
    assert refresh.refreshes >= 1


def test_stiff_grain_is_unchanged():
    """K = 100 at rest: the solver keeps the matrix of theta0 (no rebuild) and the run is the run
    without the ConstraintCoupling force bit for bit; a forced rebuild keeps the state (positions,
    velocities, step, random numbers): the trajectory moves by the solver's tolerance only."""
    grain = build_grain(GrainSpec())
    asm = loose_assembly(grain, (1, 1, 1), seed=3)
    effects = Model(K=100.0).effects()
    runs = {}
    for kind in ("with", "without", "forced"):
        sim = make_simulation(asm, effects, CONSTRAINED, seed=4)
        refresh = next(r for r in sim.reporters if isinstance(r, ConstraintCouplingRefresh))
        if kind == "without":  # the System of before the fix: the solver reads the hardness' theta0
            sim.reporters.remove(refresh)
            names = [f.getName() for f in sim.system.getForces()]
            sim.system.removeForce(names.index(CONSTRAINT_COUPLING))
            sim.context.reinitialize(preserveState=True)
        if kind == "forced":
            refresh.max_rate = -1.0  # rebuild at every check
        sim.step(100)
        runs[kind] = read_state(sim.context, velocities=True)["positions"]
        if kind == "with":
            assert refresh.refreshes == 0 and refresh.last_rate < 0.3
        if kind == "forced":
            assert refresh.refreshes == 10
    assert np.array_equal(runs["with"], runs["without"])
    assert 0 < np.abs(runs["forced"] - runs["with"]).max() < 1e-4
