"""The C++ GrainLangevinIntegrator (riceomm.kernels): OpenMM's LangevinMiddle step (same trajectory
at T = 0), its Gaussian noise (distribution, independence), equipartition, seeds, thread-count
independence, checkpoints, serialisation and errors."""

from __future__ import annotations

import os

import numpy as np
import openmm
import pytest
from scipy import stats

from riceomm.effects import GrainCore, GrainHardness, LJAdhesion
from riceomm.engine import EngineSettings, make_simulation
from riceomm.kernels import plugin
from riceomm.model.assembly import build_system
from riceomm.platforms import make_context

from conftest import PLATFORMS, requires_plugin

pytestmark = requires_plugin

BOLTZ = 0.0083144626181532  # kJ/(mol K), OpenMM's


def _free_particles(n, mass=1.0):
    s = openmm.System()
    for _ in range(n):
        s.addParticle(mass)
    return s


def _noise(ctx, integ, n, T, gamma, dt, mass=1.0):
    """One step from rest of force-free particles: the velocities are sqrt(1-a^2) sqrt(kT/m) R."""
    ctx.setVelocities(np.zeros((n, 3)))
    integ.step(1)
    v = ctx.getState(getVelocities=True).getVelocities(asNumpy=True)._value
    return v / (np.sqrt(1 - np.exp(-2 * gamma * dt)) * np.sqrt(BOLTZ * T / mass))


@pytest.mark.parametrize("platform", PLATFORMS)
def test_same_trajectory_as_langevin_middle_at_zero_temperature(small_packing, platform):
    """At T = 0 the noise vanishes and the step is OpenMM's LangevinMiddle operation for operation
    (velocities set half a step back, as OpenMM does for leapfrog integrators)."""
    asm, _ = small_packing
    x = {}
    for kind in ("native", "plugin"):
        s = build_system(asm, [GrainHardness(K=100.0), GrainCore(), LJAdhesion()], bonds="harmonic", lj="plugin",
                         bonded="plugin")
        integ = (openmm.LangevinMiddleIntegrator(0.0, 0.5, 0.001) if kind == "native"
                 else plugin.grain_langevin_integrator(0.0, 0.5, 0.001, seed=3))
        ctx = make_context(s, integ, platform)
        ctx.setPositions(asm.positions)
        ctx.setVelocitiesToTemperature(300.0, 1)  # same seed: same start; the offset by -dt/2 F/m applies
        integ.step(150)
        st = ctx.getState(getPositions=True, getVelocities=True)
        x[kind] = (st.getPositions(asNumpy=True)._value, st.getVelocities(asNumpy=True)._value)
    assert np.abs(x["plugin"][0] - x["native"][0]).max() < 1e-10
    assert np.abs(x["plugin"][1] - x["native"][1]).max() < 1e-8


def test_noise_is_standard_normal_and_independent():
    n, T, gamma, dt = 40000, 300.0, 2.0, 0.002
    integ = plugin.grain_langevin_integrator(T, gamma, dt, seed=7)
    ctx = make_context(_free_particles(n, mass=3.0), integ, "CPU")
    ctx.setPositions(np.zeros((n, 3)))
    r1 = _noise(ctx, integ, n, T, gamma, dt, mass=3.0)
    r2 = _noise(ctx, integ, n, T, gamma, dt, mass=3.0)
    for r in (r1, r2):
        z = r.ravel()
        assert abs(z.mean()) < 5 / np.sqrt(z.size) and abs(z.var() - 1) < 5 * np.sqrt(2 / z.size)
        assert stats.kstest(z, "norm").pvalue > 1e-3  # the shape, tails included (ziggurat wedges and tail)
        assert abs(stats.kurtosis(z)) < 5 * np.sqrt(24 / z.size)
        assert (np.abs(z) > 3.5).mean() == pytest.approx(2 * stats.norm.sf(3.5), rel=0.35)
    bound = 5 / np.sqrt(n)
    assert abs(np.corrcoef(r1[:, 0], r2[:, 0])[0, 1]) < bound  # step to step
    assert abs(np.corrcoef(r1[:-1, 1], r1[1:, 1])[0, 1]) < bound  # particle to particle
    assert abs(np.corrcoef(r1[:, 0], r1[:, 2])[0, 1]) < bound  # component to component


def test_equipartition_in_harmonic_wells():
    """Independent 3-D oscillators: <KE> and <U> per degree of freedom equal kT/2 (2 %)."""
    n, T, k, gamma, dt = 500, 250.0, 400.0, 5.0, 0.004
    s = _free_particles(n, mass=2.0)
    well = openmm.CustomExternalForce("0.5*kw*(x*x + y*y + z*z)")
    well.addGlobalParameter("kw", k)
    for i in range(n):
        well.addParticle(i, [])
    s.addForce(well)
    integ = plugin.grain_langevin_integrator(T, gamma, dt, seed=11)
    ctx = make_context(s, integ, "CPU")
    ctx.setPositions(np.zeros((n, 3)))
    integ.step(2000)  # equilibrate: 8 / gamma
    ke, pe = [], []
    for _ in range(200):
        integ.step(20)
        st = ctx.getState(getEnergy=True)
        ke.append(st.getKineticEnergy()._value)
        pe.append(st.getPotentialEnergy()._value)
    half_kT = 0.5 * BOLTZ * T * 3 * n
    assert np.mean(ke) == pytest.approx(half_kT, rel=0.02)
    assert np.mean(pe) == pytest.approx(half_kT, rel=0.02)


def test_seed_reproduces_and_thread_count_does_not_matter():
    n = 3000

    def run(seed, threads):
        integ = plugin.grain_langevin_integrator(300.0, 1.0, 0.002, seed=seed)
        ctx = make_context(_free_particles(n), integ, "CPU", threads)
        ctx.setPositions(np.zeros((n, 3)))
        ctx.setVelocities(np.zeros((n, 3)))
        integ.step(25)
        return ctx.getState(getPositions=True).getPositions(asNumpy=True)._value

    a = run(5, 1)
    assert np.array_equal(a, run(5, 2))  # counter-based stream: the same numbers whatever the split
    assert np.array_equal(a, run(5, 1))
    assert np.abs(a - run(6, 2)).max() > 1e-3


def test_checkpoint_continues_the_same_stream(small_packing):
    asm, _ = small_packing
    sim = make_simulation(asm, [GrainHardness(K=100.0), GrainCore(), LJAdhesion()],
                          EngineSettings(platform="Reference", integrator="plugin"), seed=9)
    sim.step(30)
    chk = sim.context.createCheckpoint()
    sim.step(40)
    x_a = sim.context.getState(getPositions=True).getPositions(asNumpy=True)._value
    sim.context.loadCheckpoint(chk)
    sim.step(40)
    x_b = sim.context.getState(getPositions=True).getPositions(asNumpy=True)._value
    assert np.array_equal(x_a, x_b)
    # a run resumed in a new Context made with another seed continues the checkpointed stream
    other = make_simulation(asm, [GrainHardness(K=100.0), GrainCore(), LJAdhesion()],
                            EngineSettings(platform="Reference", integrator="plugin"), seed=1234)
    other.context.loadCheckpoint(chk)
    other.step(40)
    assert np.array_equal(other.context.getState(getPositions=True).getPositions(asNumpy=True)._value, x_a)


def test_xml_round_trip_and_errors(small_packing):
    asm, _ = small_packing
    integ = plugin.grain_langevin_integrator(300.0, 0.5, 0.002, seed=4)
    xml = openmm.XmlSerializer.serialize(integ)
    assert 'type="RiceommGrainLangevinIntegrator"' in xml and 'seed="4"' in xml
    copy = openmm.XmlSerializer.deserialize(xml)
    assert copy.getStepSize()._value == pytest.approx(0.002)
    # constraints: refused with the reason, engine falls back
    s = build_system(asm, [GrainHardness(K=100.0)], bonds="constraints")
    with pytest.raises(openmm.OpenMMException, match=r"constraints; use OpenMM's LangevinMiddleIntegrator"):
        make_context(s, plugin.grain_langevin_integrator(300.0, 0.5, 0.002, seed=1), "Reference")
    with pytest.raises(ValueError, match="step_size_ps=0.0 must be > 0"):
        plugin.grain_langevin_integrator(300.0, 0.5, 0.0, seed=1)
    with pytest.raises(ValueError, match="temperature_k=-1.0"):
        plugin.grain_langevin_integrator(-1.0, 0.5, 0.001, seed=1)
    assert EngineSettings(platform="Reference").integrator_kernel() == "plugin"
    assert EngineSettings(platform="Reference", bonds="constraints").integrator_kernel() == "native"
    assert "integrator" not in EngineSettings(platform="Reference").to_dict()
    with pytest.raises(ValueError, match="integrator='plugin' cannot hold constraints"):
        EngineSettings(integrator="plugin", bonds="constraints")
    with pytest.raises(ValueError, match="integrator='verlet'"):
        EngineSettings(integrator="verlet")


@pytest.mark.parametrize("threads", [2, 3, 9])
def test_spinning_thread_pool_gives_the_same_run_as_one_thread_bit_for_bit(small_packing, threads):
    """riceomm's kernels on their spinning pool: forces, energy and a 300-step run on `threads`
    threads are the bytes of one thread (work slices are fixed, not per thread; 9 threads is more
    than the kernels' slices, so some idle)."""
    from conftest import final_positions
    from riceomm.effects import Model
    from riceomm.engine import make_simulation

    asm, effects = small_packing[0], Model(K=100.0, epsilon=1.0).effects()
    x = asm.positions + np.random.default_rng(3).normal(0, 0.03, asm.positions.shape)
    states = []
    for th in (1, threads):
        sim = make_simulation(asm, effects, EngineSettings(platform="CPU", threads=th), seed=5)
        sim.context.setPositions(x)
        st = sim.context.getState(getForces=True, getEnergy=True)
        states.append((st.getForces(asNumpy=True)._value, st.getPotentialEnergy()._value))
    assert np.array_equal(states[0][0], states[1][0])
    assert states[0][1] == states[1][1]
    one = final_positions(asm, effects, EngineSettings(platform="CPU", threads=1), 5, 300)
    many = final_positions(asm, effects, EngineSettings(platform="CPU", threads=threads), 5, 300)
    assert np.array_equal(one, many)


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_the_reference_platform_runs_riceomms_kernels_on_the_threads_it_is_given(small_packing, threads):
    """Reference has no thread property; riceomm's kernels take the count from EngineSettings.threads
    there (riceomm_set_threads) and give the CPU platform's one-thread run bit for bit (the CPU
    platform only adds its per-step bookkeeping: benchmarks/step_rate.py ... Reference)."""
    from conftest import final_positions
    from riceomm.effects import Model
    from riceomm.kernels import plugin

    asm, effects = small_packing[0], Model(K=100.0, epsilon=1.0).effects()
    cpu = final_positions(asm, effects, EngineSettings(platform="CPU", threads=1), 5, 300)
    ref = final_positions(asm, effects, EngineSettings(platform="Reference", threads=threads), 5, 300)
    assert plugin._state["threads"] == threads
    assert np.array_equal(cpu, ref)
    final_positions(asm, effects, EngineSettings(platform="CPU", threads=2), 5, 10)
    assert plugin._state["threads"] == 2  # one count per process, the last Context's, on either platform
    final_positions(asm, effects, EngineSettings(platform="CPU"), 5, 10)
    assert plugin._state["threads"] == os.cpu_count()  # unset: one per core (riceomm's kernels take the count)
