"""Timings of the riceomm engine: representations, set-up cost vs size, and where a step's time goes.

Everything here measures; nothing asserts a time. All numbers are best-of-N over interleaved
repeats (the representations are timed in turn, N rounds), so a load that comes and goes on a
shared machine disturbs every representation alike and the best round is the least disturbed.

Representations (``REPRESENTATIONS``) are named engine settings of one model:

=================  ============  ==========  =======  ==========  ========  =================================
name               bonds         LJ kernel   bonded   integrator  dt [tau]  status
=================  ============  ==========  =======  ==========  ========  =================================
reference          constraints   custom      native   native      0.001     the physical reference
reference-nb       constraints   nonbonded   native   native      0.001     identical forces, faster LJ
harmonic           harmonic      custom      native   native      0.001     stiff bonds (k = 5000)
harmonic-nb        harmonic      nonbonded   native   native      0.001     + native LJ kernel
bonded-plugin      harmonic      nonbonded   plugin   native      0.001     + C++ GrainBondedForce
pairs-plugin       harmonic      plugin      plugin   native      0.001     + C++ GrainPairForce
default            harmonic      plugin      plugin   plugin      0.001     + C++ GrainLangevinIntegrator
fast               harmonic      plugin      plugin   plugin      0.004     the default at dt 0.004
=================  ============  ==========  =======  ==========  ========  =================================

``default`` is ``EngineSettings()``; ``fast`` the default at dt 0.004 (see benchmarks/).

"bonded" is the kernel of the grain's bonds, angles and GrainCore: OpenMM's own forces
("native") or riceomm's C++ ``GrainBondedForce`` ("plugin", identical energies and forces).
LJ "plugin" is riceomm's C++ ``GrainPairForce`` (a Verlet list without the excluded pairs);
integrator "plugin" riceomm's ``GrainLangevinIntegrator`` (OpenMM's LangevinMiddle step, threaded
random numbers), "native" OpenMM's ``LangevinMiddleIntegrator``.
"""

from __future__ import annotations

import json
import math
import os
import platform as _platform
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import openmm

from .. import __version__, units
from ..analysis.contacts import coordination_number, grain_contacts
from ..analysis.stress import grain_stress
from ..effects import LIBRARY, FastLJAdhesion, GrainCore, GrainHardness, LJAdhesion, Model
from ..effects.fast_lj import INTEGRATION_GROUPS
from ..engine import EngineSettings, make_integrator, make_simulation
from ..io import CsvTable, Hdf5Trajectory, atomic_write_bytes
from ..kernels import plugin
from ..model.assembly import GrainAssembly, _add_grain_bonded, _add_grain_pairs, build_system, set_box
from ..platforms import choose_platform, get_platform, kernel_platform
from ..protocols.compression import RunConfig, get_packing, replication_step, run_compression
from ..protocols.schedule import Periodic, UniaxialTrueStrain
from ..protocols.sweep import Protocol, load_system
from ..protocols.updaters import BoxResize
from .lammps import lammps_bench, lammps_paper_run
from .paper_run import PAPER_RUN, paper_run_steps

DEFAULT_CACHE = Path(os.environ.get("RICEOMM_BENCH_CACHE", Path(tempfile.gettempdir()) / "bench-packings"))

#: name -> EngineSettings overrides (see module docstring).
_NATIVE = dict(bonded="native", integrator="native")
REPRESENTATIONS = {
    "reference": dict(bonds="constraints", lj="custom", **_NATIVE, dt=0.001),
    "reference-nb": dict(bonds="constraints", lj="nonbonded", **_NATIVE, dt=0.001),
    "harmonic": dict(bonds="harmonic", lj="custom", **_NATIVE, dt=0.001),
    "harmonic-nb": dict(bonds="harmonic", lj="nonbonded", **_NATIVE, dt=0.001),
    "bonded-plugin": dict(bonds="harmonic", lj="nonbonded", bonded="plugin", integrator="native", dt=0.001),
    "pairs-plugin": dict(bonds="harmonic", lj="plugin", bonded="plugin", integrator="native", dt=0.001),
    "default": dict(bonds="harmonic", lj="plugin", bonded="plugin", integrator="plugin", dt=0.001),
    "fast": dict(bonds="harmonic", lj="plugin", bonded="plugin", integrator="plugin", dt=0.004),
}
#: default is the engine's default (EngineSettings()); fast is the default at dt = 0.004, the
#: largest time step benchmarks/equivalence.py shows within seed noise of the constrained reference
#: at K = 100 (at K = 1000 only dt = 0.001 passed).

def engine_settings(rep: str, platform: str = "CPU", threads: int | None = None) -> EngineSettings:
    if rep not in REPRESENTATIONS:
        raise ValueError(f"representation {rep!r} is unknown; known: {', '.join(REPRESENTATIONS)}")
    return EngineSettings(platform=platform, threads=threads, **REPRESENTATIONS[rep])


def model_effects(K: float = 100.0, epsilon: float = 1.0, cutoff: float = 2.5, effects=()):
    """The run's effects, exactly as a compression run builds them (``Model.effects``)."""
    return Model(K=K, epsilon=epsilon, cutoff=cutoff, effects=effects).effects()


def load_packing(system: str = "paper27", cache_dir=DEFAULT_CACHE, log=print) -> GrainAssembly:
    """The system's default packing (30 % free volume, seed 1), built once and cached."""

    grain, packing = load_system(system)
    asm, _ = get_packing(RunConfig(grain=grain, packing=packing, engine=EngineSettings(platform="CPU")),
                         cache_dir, log=log)
    return asm


def sized_assembly(n_grains: int, packings: dict) -> GrainAssembly:
    """An assembly of ``n_grains`` tiled from a cached packing (``packings``: n -> assembly).

    8 and 27 are packings; 64 = 8 x (2,2,2), 216 = 27 x (2,2,2); other cubes n = m^3 tile the 8
    or 27 packing when they divide it, and 54 = 27 x (1,1,2) (the paper's replicated run).
    """
    if n_grains in packings:
        return packings[n_grains]
    for base in (27, 8):
        if base in packings and n_grains % base == 0:
            k = n_grains // base
            m = round(k ** (1 / 3))
            if m**3 == k:
                return packings[base].replicated(m, m, m)
            if k <= 4:
                return packings[base].replicated(1, 1, k)
    raise ValueError(f"no packing tiles to {n_grains} grains (have {sorted(packings)})")


# --------------------------------------------------------------------------- set-up timing

def time_setup(asm: GrainAssembly, settings: EngineSettings, effects=None) -> dict:
    """Seconds to build the System and to create the Context (with positions) of one assembly."""
    effects = model_effects() if effects is None else effects
    t0 = time.perf_counter()
    system = build_system(asm, effects, bonds=settings.bonds, bond_k=settings.bond_k, lj=settings.lj_kernel(),
                          bonded=settings.bonded_kernel())
    t1 = time.perf_counter()
    integ = make_integrator(settings, settings.friction, seed=1)
    plat, props = get_platform(settings.platform, settings.threads, system)
    ctx = openmm.Context(system, integ, plat, props)
    ctx.setPositions(asm.positions)
    ctx.getState(getEnergy=True)  # first force evaluation: lazy set-up included
    t2 = time.perf_counter()
    del ctx, integ
    return {"system_s": t1 - t0, "context_s": t2 - t1, "total_s": t2 - t0}


def setup_scaling(packings: dict, sizes, reps, platform="CPU", threads=None, max_predicted_s=120.0,
                  log=print) -> dict:
    """Set-up time per representation and size; a size whose linear-or-worse extrapolation from
    the previous one exceeds ``max_predicted_s`` is skipped (reported as such)."""
    out = {}
    for rep in reps:
        st = engine_settings(rep, platform, threads)
        rows, prev = [], None
        for n in sizes:
            asm = sized_assembly(n, packings)
            if prev is not None:
                exp = max(1.0, prev["growth_exponent"] if prev.get("growth_exponent") else 1.0)
                pred = prev["total_s"] * (n / prev["n_grains"]) ** exp
                if pred > max_predicted_s:
                    rows.append({"n_grains": n, "skipped": f"predicted {pred:.0f} s > {max_predicted_s:.0f} s"})
                    log(f"  setup {rep:13s} {n:4d} grains: skipped (predicted {pred:.0f} s)")
                    continue
            t = time_setup(asm, st)
            row = {"n_grains": n, "n_particles": asm.n_particles, **t}
            if prev is not None:
                row["growth_exponent"] = math.log(t["total_s"] / prev["total_s"]) / math.log(n / prev["n_grains"])
            rows.append(row)
            prev = row
            log(f"  setup {rep:13s} {n:4d} grains: system {t['system_s']:.2f} s, context {t['context_s']:.2f} s"
                + (f", growth exponent {row['growth_exponent']:.2f}" if "growth_exponent" in row else ""))
        out[rep] = rows
    return out


# --------------------------------------------------------------------------- step timing

@dataclass
class Timed:
    """A Simulation ready to be timed, with an optional box-rescale reporter (as in a run)."""

    name: str
    sim: object
    dt: float
    rescale: object = None


def make_timed(name: str, asm: GrainAssembly, settings: EngineSettings, effects=None, seed: int = 1,
               rescale_interval: int | None = None, compression_rate: float = 0.005) -> Timed:

    effects = model_effects() if effects is None else effects
    sim = make_simulation(asm, effects, settings, seed)
    openmm.LocalEnergyMinimizer.minimize(sim.context, 1e-3, 2000)  # as run_compression does
    rescale = None
    if rescale_interval:
        # a gentle compression (box shrinks 0.5 %/tau) so that the rescale does real work
        cutoff = max(e.cutoff for e in effects if e.cutoff is not None)
        rescale = BoxResize(Periodic(rescale_interval), UniaxialTrueStrain(tuple(asm.box), compression_rate),
                            settings.dt, asm.n_beads, cutoff)
    return Timed(name, sim, settings.dt, rescale)


def _run_steps(t: Timed, n: int, with_rescale: bool) -> float:
    updaters = getattr(t.sim, "updaters", [])  # stateful effects' updaters are part of a step
    if (with_rescale and t.rescale is not None) or updaters:
        t.sim.reporters[:] = updaters + ([t.rescale] if with_rescale and t.rescale is not None else [])
        t0 = time.perf_counter()
        t.sim.step(n)
        return time.perf_counter() - t0
    t.sim.reporters[:] = []
    t0 = time.perf_counter()
    t.sim.context.getIntegrator().step(n)
    t.sim.context.getState(getEnergy=False)  # sync
    return time.perf_counter() - t0


def time_steps(items, n_steps: int, repeats: int, with_rescale: bool = False, warmup: int = 20) -> dict:
    """Best-of-``repeats`` steps/s of each Timed, interleaved round by round."""
    failed = {}

    def run(t, n):
        try:
            return _run_steps(t, n, with_rescale)
        except openmm.OpenMMException as exc:  # a blow-up is reported, not fatal to the benchmark
            failed[t.name] = str(exc).split(".")[0]
            return None

    for t in items:
        run(t, warmup)
    best = {t.name: math.inf for t in items}
    all_rounds = {t.name: [] for t in items}
    for _ in range(repeats):
        for t in items:
            if t.name in failed:
                continue
            s = run(t, n_steps)
            if s is not None:
                all_rounds[t.name].append(n_steps / s)
                best[t.name] = min(best[t.name], s)
    return {t.name: ({"steps_per_s": float("nan"), "dt_tau": t.dt, "tau_per_wall_hour": float("nan"),
                      "blew_up": failed[t.name]} if t.name in failed else
                     {"steps_per_s": n_steps / best[t.name], "dt_tau": t.dt,
                      "tau_per_wall_hour": n_steps / best[t.name] * t.dt * 3600.0,
                      "rounds_steps_per_s": [round(x, 1) for x in all_rounds[t.name]]}) for t in items}


def effect_costs(asm: GrainAssembly, settings: EngineSettings, n_steps: int, repeats: int, log=print) -> dict:
    """Cost per step [ms] of each library effect added to the base model, with the run's box rescale and
    the effect's updaters, measured side by side with the base model (interleaved rounds)."""

    timed = [make_timed("base", asm, settings, rescale_interval=10)]
    timed += [make_timed(name, asm, settings, effects=model_effects(effects=[{"type": name}]), rescale_interval=10)
              for name in LIBRARY]
    got = time_steps(timed, n_steps, repeats, with_rescale=True)
    base_ms = 1e3 / got["base"]["steps_per_s"]
    out = {"base": {"steps_per_s": got["base"]["steps_per_s"], "ms_per_step": base_ms}}
    for name in LIBRARY:
        ms = 1e3 / got[name]["steps_per_s"]
        out[name] = {"steps_per_s": got[name]["steps_per_s"], "ms_per_step": ms, "extra_ms_per_step": ms - base_ms}
        log(f"  {name:20s} {ms:7.3f} ms/step ({ms - base_ms:+.3f} vs the base model's {base_ms:.3f})")
    return out


# --------------------------------------------------------------------------- profile

def _component_system(asm: GrainAssembly, component: str, K=100.0, bond_k=5000.0) -> openmm.System:
    """A System with the particles, the box, and one part of the model only."""

    s = openmm.System()
    for _ in range(asm.n_particles):
        s.addParticle(units.mass(1.0))
    set_box(s, asm.box)
    b = asm.grain.spec.bond_length
    if component == "constraints":
        for i, j in asm.bonds():
            s.addConstraint(int(i), int(j), b)
        # CCMA builds its coupling matrix from the System's HarmonicAngleForce; without one the rigid
        # network diverges at once. The angles come with k = 0; profile_components subtracts their cost.
        GrainHardness(K=0.0).add_to(s, asm)
        return s
    if component in ("integrator", "integrator_plugin"):
        return s
    if component in ("grain_bonded_plugin", "lj_plugin"):  # bonds + angles + GrainCore in the C++ kernel
        _add_grain_bonded(s, asm, [GrainHardness(K=K), GrainCore()], bond_k)
        if component == "lj_plugin":  # on whole grains: without angles they crumple, and the list rebuilds every step
            _add_grain_pairs(s, asm, LJAdhesion())
        return s
    # every other part sits on the stiff bonds (angles alone are singular at 180 degrees)
    hb = openmm.HarmonicBondForce()
    for i, j in asm.bonds():
        hb.addBond(int(i), int(j), b, bond_k)
    s.addForce(hb)
    if component == "harmonic_bonds":
        pass
    elif component == "angles":
        GrainHardness(K=K).add_to(s, asm)
    elif component == "grain_core":
        GrainCore().add_to(s, asm)
    elif component == "lj_custom":
        LJAdhesion().add_to(s, asm)
    elif component == "lj_nonbonded":
        FastLJAdhesion().add_to(s, asm)
    else:
        raise ValueError(component)
    return s


PROFILE_COMPONENTS = ("integrator", "constraints", "harmonic_bonds", "angles", "grain_core", "lj_custom",
                      "lj_nonbonded", "grain_bonded_plugin", "lj_plugin", "integrator_plugin")
PLUGIN_COMPONENTS = ("grain_bonded_plugin", "lj_plugin", "integrator_plugin")


def profile_components(asm: GrainAssembly, platform="CPU", threads=None, n_steps=200, repeats=3,
                       dt=0.001) -> dict:
    """Per-step cost [ms] of each part of the model, from separate Contexts (one part each).

    ``integrator`` is a Langevin step with no force at all (``integrator_plugin`` the same with
    riceomm's GrainLangevinIntegrator); ``constraints`` and ``harmonic_bonds``
    are reported as their Context's step time minus that baseline; angles and the two LJ kernels
    are timed on top of the harmonic bonds (angle terms alone are singular at 180 degrees) and
    reported minus the harmonic-bond Context: the time each part adds to a step.
    ``constraints`` carries a k = 0 HarmonicAngleForce (the constraint solver needs it) whose cost,
    ``angles``, is subtracted. ``grain_bonded_plugin`` (bonds + angles + GrainCore in the C++ kernel) is reported minus the
    integrator baseline: compare it with harmonic_bonds + angles + grain_core; ``lj_plugin`` (the C++
    GrainPairForce, list builds included) compares with ``lj_nonbonded``; it is timed on top of
    ``grain_bonded_plugin`` and reported minus it (whole grains: without angles the grains crumple
    and its Verlet list would be rebuilt every few steps). Both are left out when the plugin is not
    available or the platform is not Reference/CPU.
    """

    items = []
    comps = [c for c in PROFILE_COMPONENTS if c not in PLUGIN_COMPONENTS or plugin.usable(platform)]
    for comp in comps:
        s = _component_system(asm, comp)
        integ = make_integrator(EngineSettings(platform=platform, dt=dt, constraint_tolerance=1e-6,
                                               integrator="plugin" if comp == "integrator_plugin" else "native"),
                                0.5, seed=1)
        if comp == "lj_nonbonded":
            integ.setIntegrationForceGroups(set(INTEGRATION_GROUPS))
        plat, props = get_platform(platform, threads)
        ctx = openmm.Context(s, integ, plat, props)
        ctx.setPositions(asm.positions)
        if comp == "constraints":
            ctx.applyConstraints(1e-6)
        ctx.setVelocitiesToTemperature(units.temperature(units.PAPER_REDUCED_TEMPERATURE), 1)

        class _Sim:  # the attributes _run_steps needs
            context = ctx
            reporters = []
        items.append(Timed(comp, _Sim(), dt))
    res = time_steps(items, n_steps, repeats)
    base_ms = 1000.0 / res["integrator"]["steps_per_s"]
    out = {"integrator_ms": base_ms}
    hb_ms = 1000.0 / res["harmonic_bonds"]["steps_per_s"]
    for comp in comps[1:]:
        ref = base_ms if comp in ("constraints", "harmonic_bonds", "grain_bonded_plugin") else hb_ms
        if comp == "lj_plugin":
            ref = 1000.0 / res["grain_bonded_plugin"]["steps_per_s"]
        if comp == "integrator_plugin":  # a whole step with no force, like "integrator"
            ref = 0.0
        out[f"{comp}_ms"] = 1000.0 / res[comp]["steps_per_s"] - ref
    out["constraints_ms"] -= out["angles_ms"]  # its Context also evaluates the (k = 0) angles
    return out


def profile_run_overheads(asm: GrainAssembly, settings: EngineSettings, n_steps=200, repeats=3,
                          rescale_interval=10, output_interval=1000) -> dict:
    """Costs outside the force/constraint kernels, per step [ms]: box rescale (every
    ``rescale_interval`` steps, as in a compression run), stress + contacts analysis and
    output (CSV row, HDF5 frame, checkpoint) each ``output_interval`` steps."""

    effects = model_effects()
    t = make_timed("run", asm, settings, effects, rescale_interval=rescale_interval)
    plain = time_steps([t], n_steps, repeats, with_rescale=False)["run"]["steps_per_s"]
    resc = time_steps([t], n_steps, repeats, with_rescale=True)["run"]["steps_per_s"]
    ctx = t.sim.context
    st = ctx.getState(getPositions=True, getVelocities=True, getEnergy=True)
    pos = st.getPositions(asNumpy=True).value_in_unit(units.LENGTH)
    vel = st.getVelocities(asNumpy=True).value_in_unit(units.LENGTH / units.TIME)
    box = np.asarray(asm.box)
    pair_effects = [e for e in effects if e.pairwise]
    excl = asm.excluded_pairs()

    def best(fn, n=3):
        b = math.inf
        for _ in range(n):
            t0 = time.perf_counter()
            fn()
            b = min(b, time.perf_counter() - t0)
        return b

    def state():
        ctx.getState(getPositions=True, getVelocities=True, getEnergy=True)

    def analysis():
        grain_stress(pos, box, asm.n_beads, pair_effects, excl, vel)
        coordination_number(grain_contacts(pos, box, asm.n_beads), asm.n_grains)

    with tempfile.TemporaryDirectory() as d:
        table = CsvTable(Path(d) / "f.csv", ["a", "b"])
        traj = Hdf5Trajectory(Path(d) / "t.h5", t.sim.topology)

        def io():
            table.write({"a": 1.0, "b": 2.0})
            traj.write(pos.astype(np.float32), vel.astype(np.float32), box, 0.0, 0.0, 0.0)
            atomic_write_bytes(Path(d) / "c.chk", ctx.createCheckpoint())
        t_state, t_an, t_io = best(state), best(analysis), best(io)
        table.close()
        traj.close()
    return {
        "md_steps_per_s": plain, "md_with_rescale_steps_per_s": resc,
        "step_ms": 1000.0 / plain,
        "box_rescale_ms_per_step": 1000.0 / resc - 1000.0 / plain,
        "frame_state_ms_per_step": 1000.0 * t_state / output_interval,
        "stress_analysis_ms_per_step": 1000.0 * t_an / output_interval,
        "io_ms_per_step": 1000.0 * t_io / output_interval,
        "per_frame_s": {"state": t_state, "stress_contacts": t_an, "csv_hdf5_checkpoint": t_io},
        "rescale_interval": rescale_interval, "output_interval": output_interval,
    }


# --------------------------------------------------------------------------- time to solution

def time_to_solution(steps_per_s_27: float, steps_per_s_54: float, dt: float, setup_s: float,
                     overhead_ms_per_step: float = 0.0, box_z: float = None, stacks: bool = True) -> dict:
    """Wall time [s] of the paper run: steps on the 27-grain packing until run_compression stacks
    it (box ``box_z`` [sigma] reaching twice the cut-off), the rest on 54 grains; ``stacks`` False
    (riceomm's pair kernel, image shifts): 27 grains to the end."""

    p = PAPER_RUN
    n = paper_run_steps(dt)
    frame = int(round(p["output_interval_tau"] / dt))
    if not stacks:
        n27 = n
    else:
        n27 = 0 if box_z is None else min(n, replication_step(box_z, p["cutoff"], p["compression_rate"], dt, frame))
    wall = setup_s + n27 / steps_per_s_27 + (n - n27) / steps_per_s_54 + n * overhead_ms_per_step / 1000.0
    return {"steps": n, "stacked_at_step": n27, "dt_tau": dt, "wall_s": wall, "wall_min": wall / 60.0}


def measured_paper_run(rep: str, out_dir, platform: str = "CPU", threads: int | None = None,
                       cache_dir=DEFAULT_CACHE, log=print) -> dict:
    """Run Simulation 1 at K = 100 for real (``python -m riceomm protocol sim1 --only K=100`` with the
    representation's settings) and time it; the packing is built or loaded first and not timed."""

    # Protocol.configs converts the file's step counts to the representation's dt (frames every
    # 1 tau, rescales every 0.01 tau); the run ends at strain 0.8, step paper_run_steps(dt)
    cfg = [c for c in Protocol("sim1").configs(engine_settings(rep, platform, threads)) if c.K == PAPER_RUN["K"]][0]
    get_packing(cfg, cache_dir, log=log)
    out = Path(out_dir) / f"paper-run-{rep}"
    counted = cfg.engine.lj_kernel() == "plugin"
    builds0 = plugin.pair_list_builds() if counted else 0
    t0 = time.perf_counter()
    df = run_compression(cfg, out, packing_cache=cache_dir, log=log, progress=False)
    wall = time.perf_counter() - t0
    builds = plugin.pair_list_builds() - builds0 if counted else None
    info = json.loads((out / "run.json").read_text())
    last = df.iloc[-1]
    return {"representation": rep, "engine": REPRESENTATIONS[rep], "steps": int(last["step"]),
            "stacked_at_step": info.get("replicated_at_step"), "n_grains": info["n_grains"],  # as the frames report
            "n_grains_simulated": info.get("simulated_grains", info["n_grains"]),  # 27 where image shifts kept one cell
            "wall_s": wall, "wall_min": wall / 60, "final_strain": float(last["strain"]),
            "pair_list_builds": builds,
            "final_stress_zz [epsilon/sigma^3]": float(last["stress_zz [epsilon/sigma^3]"]),
            "stress_zz_at_strain [epsilon/sigma^3]": {
                f"{e:.1f}": float(np.interp(e, df["strain"], df["stress_zz [epsilon/sigma^3]"]))
                for e in (0.2, 0.4, 0.6, 0.8) if e <= df["strain"].max() + 1e-9},
            "out_dir": str(out), "stop_reason": info.get("stop_reason")}


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo), else what the platform module says, else 'unknown'."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return _platform.processor() or "unknown"


def cpu_ticks() -> dict | None:
    """The machine's CPU time counters since boot [clock ticks], all CPUs together (/proc/stat's
    ``cpu`` line: user, nice, system, idle, iowait, irq, softirq, steal), or None where there is none."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()
    except (OSError, IndexError):
        return None
    if fields[0] != "cpu" or len(fields) < 9:
        return None
    return dict(zip(("user", "nice", "system", "idle", "iowait", "irq", "softirq", "steal"), map(int, fields[1:9])))


def steal_fraction(before: dict | None, after: dict | None) -> float | None:
    """The share [1] of the CPUs' time between two :func:`cpu_ticks` readings that the hypervisor gave
    to other guests (steal): a timing on a virtual machine is an idle-machine timing only where this
    is near 0. None where the counters are missing or did not move."""
    if not before or not after:
        return None
    total = sum(after[k] - before[k] for k in before)
    return round((after["steal"] - before["steal"]) / total, 4) if total > 0 else None


def environment(platform: str, threads: int | None) -> dict:
    plat, props = get_platform(platform, threads)
    return {"riceomm_version": __version__, "openmm_version": openmm.__version__, "platform": platform,
            "threads": int(props["Threads"]) if "Threads" in props else None,
            "platform_properties": props, "cpu_count": os.cpu_count(), "machine": _platform.machine(),
            "processor": _platform.processor() or _platform.platform(),
            "load_average": os.getloadavg() if hasattr(os, "getloadavg") else None}


# --------------------------------------------------------------------------- the benchmark

def run_bench(quick: bool = False, sizes=None, platform: str = "CPU", threads: int | None = None,
              lammps: bool = True, cache_dir=DEFAULT_CACHE, reps=None, log=print, paper_run_reps=(),
              paper_run_out=None, effects_cost: bool = False) -> dict:
    """The whole benchmark as one JSON-able dict (see ``benchmarks/README.md`` for the fields)."""
    t_start = time.perf_counter()
    reps = list(reps or REPRESENTATIONS)
    if not plugin.usable(kernel_platform(platform)):
        dropped = [r for r in reps if "plugin" in (REPRESENTATIONS[r].get(k) for k in ("bonded", "lj", "integrator"))]
        if dropped:
            log(f"riceomm's C++ plugin unavailable on {platform} ({plugin.unavailable_reason() or 'platform'}); "
                f"skipping {dropped}")
        reps = [r for r in reps if r not in dropped]
    sizes = list(sizes or ((8, 27) if quick else (8, 27, 64, 216)))
    n_steps, repeats = (100, 2) if quick else (300, 3)
    result = {"benchmark": "riceomm bench", "quick": quick, "environment": environment(platform, threads),
              "method": f"best of {repeats} interleaved rounds of {n_steps} steps; a shared machine's load "
                        "can only slow a round, so the best round is reported (all rounds are listed)",
              "representations": {k: dict(v) for k, v in REPRESENTATIONS.items() if k in reps}}
    packings = {8: load_packing("quick8", cache_dir, log)}
    if not quick or 27 in sizes or True:
        packings[27] = load_packing("paper27", cache_dir, log)
    main = packings[27]

    # set-up scaling: the constrained reference and the fast representation
    setup_reps = [r for r in ("reference", "fast") if r in reps] or reps[:1]
    log("set-up time vs grain count")
    result["setup"] = setup_scaling(packings, sizes, setup_reps, platform, threads,
                                    max_predicted_s=30.0 if quick else 150.0, log=log)

    # steps/s per representation, 27 grains, bare MD loop and with the run's box rescale
    log(f"steps/s, 27 grains ({main.n_particles} beads), {len(reps)} representations")
    timed = [make_timed(r, main, engine_settings(r, platform, threads), rescale_interval=10) for r in reps]
    md = time_steps(timed, n_steps, repeats)
    md_r = time_steps(timed, n_steps, repeats, with_rescale=True)
    result["steps_27"] = {r: {**md[r], "with_rescale_steps_per_s": md_r[r]["steps_per_s"],
                              "with_rescale_tau_per_wall_hour": md_r[r]["tau_per_wall_hour"]} for r in reps}
    for r in reps:
        log(f"  {r:13s} {md[r]['steps_per_s']:7.1f} steps/s ({md_r[r]['steps_per_s']:.1f} with rescale), "
            f"{md_r[r]['tau_per_wall_hour']:.0f} tau/h")
    del timed
    # the loop's quick system (8 grains, 1000 beads), where a step's fixed part weighs most
    small = [r for r in ("default", "fast") if r in reps]
    if small:
        timed = [make_timed(r, packings[8], engine_settings(r, platform, threads), rescale_interval=10) for r in small]
        md8 = time_steps(timed, 2 * n_steps, repeats, with_rescale=True)
        result["steps_8"] = {r: {"with_rescale_steps_per_s": md8[r]["steps_per_s"], "dt_tau": md8[r]["dt_tau"],
                                 "rounds_steps_per_s": md8[r].get("rounds_steps_per_s")} for r in small}
        for r in small:
            log(f"  8 grains: {r:13s} {md8[r]['steps_per_s']:7.1f} steps/s with rescale")
        del timed

    if effects_cost:
        log("cost per step of each library effect (27 grains, default representation, with rescale and updaters)")
        result["effect_costs_27"] = effect_costs(main, engine_settings("default", platform, threads), n_steps,
                                                 repeats, log)

    # profile: where a step goes (27 grains)
    # one platform for every part (each is timed minus a baseline): "auto" resolved for the default model
    eng = engine_settings("default", platform, threads)
    prof_platform = choose_platform(platform, build_system(main, model_effects(), bonds=eng.bonds, bond_k=eng.bond_k,
                                                           lj=eng.lj_kernel(), bonded=eng.bonded_kernel()))
    log(f"profile (27 grains): per-step cost of each part, separate Contexts, platform {prof_platform}")
    result["profile_27"] = {"platform": prof_platform,
                            "components_ms_per_step": profile_components(main, prof_platform, threads, n_steps, repeats)}
    result["profile_8"] = {"platform": prof_platform, "components_ms_per_step": profile_components(
        packings[8], prof_platform, threads, 2 * n_steps, repeats)}
    log(f"  8 grains: a step with no force (riceomm's integrator) "
        f"{result['profile_8']['components_ms_per_step'].get('integrator_plugin_ms', float('nan')):.3f} ms")
    for r in [x for x in ("reference", "fast") if x in reps]:
        result["profile_27"][r] = profile_run_overheads(main, engine_settings(r, platform, threads),
                                                        n_steps, repeats)
    for k, v in result["profile_27"]["components_ms_per_step"].items():
        log(f"  {k:22s} {v:7.3f} ms/step")

    # the paper's Simulation 1 at K = 100: 27 grains until the box reaches twice the cut-off
    # (strain ~0.72), then the packing stacked twice along z (54 grains), as run_compression does
    log("time to solution, Simulation 1 at K = 100 (27 grains; 54 after stacking where the pair kernel is not riceomm's)")
    run_asm = main.replicated(1, 1, 2)
    tts_reps = [r for r in ("reference", "reference-nb", "harmonic-nb", "default", "fast") if r in reps]
    timed = [make_timed(r, run_asm, engine_settings(r, platform, threads), rescale_interval=10) for r in tts_reps]
    md54 = time_steps(timed, max(50, n_steps // 2), repeats, with_rescale=True)
    tts = {}
    for r in tts_reps:
        st = engine_settings(r, platform, threads)
        setup = time_setup(run_asm, st)["total_s"] if r != "reference" or not quick else float("nan")
        ov = result["profile_27"].get(r, result["profile_27"].get("fast", {}))
        frame_ms = 2 * (ov.get("stress_analysis_ms_per_step", 0) + ov.get("io_ms_per_step", 0)
                        + ov.get("frame_state_ms_per_step", 0))  # 54 grains: twice the 27-grain analysis
        frame_ms *= 0.001 / st.dt  # frames every 1 tau
        tts[r] = {"steps_per_s_27": result["steps_27"][r]["with_rescale_steps_per_s"],
                  "steps_per_s_54": md54[r]["steps_per_s"], "setup_s": setup,
                  **time_to_solution(result["steps_27"][r]["with_rescale_steps_per_s"], md54[r]["steps_per_s"],
                                     st.dt, 0.0 if math.isnan(setup) else setup, frame_ms, main.box[2],
                                     stacks=st.lj_kernel() != "plugin")}
        log(f"  {r:13s} {tts[r]['steps_per_s_27']:.1f} / {md54[r]['steps_per_s']:.1f} steps/s on 27 / 54 grains, "
            + (f"stacking at step {tts[r]['stacked_at_step']}" if tts[r]['stacked_at_step'] < tts[r]['steps']
               else "27 grains to the end") + f" -> {tts[r]['wall_min']:.1f} min")
    result["paper_run"] = {"run": "Simulation 1, K = 100, 322 tau to strain 0.8: 27 grains to the end on riceomm's "
                                  "pair kernel (image shifts), else stacked to 54 (27 x 2 along z) when the box "
                                  "reaches twice the cut-off",
                           **{r: v for r, v in tts.items()}}
    del timed

    if lammps:
        log("LAMMPS, same configuration (27 grains, harmonic bonds)")
        result["lammps"] = lammps_bench(main, n_steps=max(n_steps, 500), repeats=repeats, log=log,
                                        paper_asm=run_asm, small_asm=packings[8])
        if result["lammps"].get("available"):
            result["lammps_ratio"] = compare_lammps(result)
    else:
        result["lammps"] = {"available": False, "reason": "--no-lammps"}
    if paper_run_reps:
        result["paper_run_measured"] = {}
        root = Path(paper_run_out or tempfile.mkdtemp(prefix="riceomm-paper-run-"))
        for r in paper_run_reps:
            if r == "lammps":
                lcfg = (result.get("lammps", {}).get("best") or {}).get("config")
                if not lcfg:
                    log("paper run in LAMMPS skipped: LAMMPS did not run (install with pip install -e '.[bench]')")
                    continue
                log(f"paper run for real in LAMMPS ({lcfg}), 27 grains to the end")
                result["lammps"]["paper_run_measured"] = m = lammps_paper_run(
                    main, lcfg, paper_run_steps(0.001), workdir=root, log=log)
                log(f"  LAMMPS: {m['wall_min']:.1f} min")
                continue
            log(f"paper run for real: Simulation 1, K = 100, representation {r} -> {root}")
            result["paper_run_measured"][r] = m = measured_paper_run(r, root, platform, threads, cache_dir, log)
            log(f"  {r}: {m['wall_min']:.1f} min, {m['steps']} steps, {m['n_grains_simulated']} grains simulated, "
                + ("never stacked" if m["stacked_at_step"] is None else f"stacked at step {m['stacked_at_step']}"))
        if result.get("lammps", {}).get("available"):
            result["lammps_ratio"] = compare_lammps(result)
    result["targets"] = targets(result)
    result["bench_wall_s"] = time.perf_counter() - t_start
    return result


def compare_lammps(result: dict) -> dict:
    """riceomm/LAMMPS ratios, steps/s (27 grains, with rescale) and time to solution (54 grains)."""
    lmp = result["lammps"]
    lbest = lmp["best"]
    out = {"lammps_best_config": lbest["config"], "lammps_steps_per_s_27": lbest["steps_per_s"],
           "lammps_dt_tau": lmp["dt_tau"]}
    for r, v in result["steps_27"].items():
        out[r] = {"steps_per_s_ratio": v["with_rescale_steps_per_s"] / lbest["steps_per_s"],
                  "tau_per_wall_ratio": (v["with_rescale_steps_per_s"] * v["dt_tau"])
                  / (lbest["steps_per_s"] * lmp["dt_tau"])}
    if "best_8" in lmp:
        out["lammps_best_config_8"], out["lammps_steps_per_s_8"] = lmp["best_8"]["config"], lmp["best_8"]["steps_per_s"]
        for r, v in (result.get("steps_8") or {}).items():
            out[r]["steps_per_s_ratio_8"] = v["with_rescale_steps_per_s"] / lmp["best_8"]["steps_per_s"]
    if "paper_run" in lmp:
        lp = lmp["paper_run"]
        for r, v in result["paper_run"].items():
            if isinstance(v, dict) and "wall_s" in v:
                out[r]["time_to_solution_ratio_lammps_over_riceomm"] = lp["wall_s"] / v["wall_s"]
                # LAMMPS at this representation's dt (same steps/s, fewer steps): the like-for-like ratio
                same_dt = lp["setup_s"] + paper_run_steps(v["dt_tau"]) / lbest["steps_per_s"]
                out[r]["time_to_solution_ratio_lammps_same_dt_over_riceomm"] = same_dt / v["wall_s"]
        lm = lmp.get("paper_run_measured")
        for r, v in (result.get("paper_run_measured") or {}).items():
            out.setdefault(r, {})["estimated_lammps_over_measured_riceomm"] = lp["wall_s"] / v["wall_s"]
            if lm:  # both measured, in this run
                out[r]["measured_time_to_solution_ratio_lammps_over_riceomm"] = lm["wall_s"] / v["wall_s"]
    return out


def targets(result: dict) -> dict:
    """The issue's targets, met or not, from this run's numbers."""
    t = {}
    s27 = result["steps_27"]
    best_rep = max(s27, key=lambda r: s27[r]["with_rescale_tau_per_wall_hour"])
    eq = s27[best_rep]["with_rescale_tau_per_wall_hour"] / 3.6  # tau/h -> equivalent dt=0.001 steps/s
    t["steps_per_s_670"] = {"best_representation": best_rep, "equivalent_steps_per_s_dt0.001": eq, "met": eq >= 670}
    ref = s27.get("reference")
    if ref:
        t["steps_per_s_670"]["reference_steps_per_s"] = ref["with_rescale_steps_per_s"]
    pr = {r: v for r, v in result["paper_run"].items() if isinstance(v, dict) and "wall_s" in v}
    if pr:
        b = min(pr, key=lambda r: pr[r]["wall_s"])
        t["paper_run_10_min"] = {"best_representation": b, "wall_min": pr[b]["wall_min"], "met": pr[b]["wall_min"] <= 10,
                                 "how": "estimated from steps/s"}
    pm = result.get("paper_run_measured") or {}
    if pm:
        b = min(pm, key=lambda r: pm[r]["wall_s"])
        t["paper_run_10_min"] = {"best_representation": b, "wall_min": pm[b]["wall_min"],
                                 "met": pm[b]["wall_min"] <= 10, "how": "measured: a real run_compression"}
    for rep, rows in result["setup"].items():
        r27 = [r for r in rows if r.get("n_grains") == 27 and "total_s" in r]
        exps = [r["growth_exponent"] for r in rows if "growth_exponent" in r]
        t[f"setup_{rep}"] = {"total_s_27": r27[0]["total_s"] if r27 else None,
                             "under_2s": bool(r27 and r27[0]["total_s"] < 2.0),
                             "max_growth_exponent": max(exps) if exps else None,
                             "at_most_linear": bool(exps) and max(exps) <= 1.15,
                             "skipped_sizes": [r["n_grains"] for r in rows if "skipped" in r]}
    if "lammps_ratio" in result:
        lr = result["lammps_ratio"]
        t["ahead_of_lammps"] = {r: {k: v for k, v in lr[r].items()} for r in s27 if r in lr}
    return t
