"""Packing dynamics: a loose grid of grains compressed with a soft repulsion, then relaxed with the
real potentials until the free-volume fraction is within tolerance of the target.

The box is shrunk isotropically under Langevin dynamics (grain centres follow it affinely), the
real LJ is switched on, the energy minimised and the packing relaxed; the free-volume fraction
is measured (:func:`riceomm.analysis.free_volume_fraction`) and the box corrected.

Determinism: the soft-repulsion stage is an OpenMM CustomNonbondedForce, whose CPU kernel sums
forces in an order that depends on thread scheduling (the same seed gave packings 3 sigma apart
at 2 threads). That stage runs on one CPU thread; the relaxation that follows uses only riceomm's
fixed-order kernels at the run's thread count. So one seed gives one packing at any thread count.
"""

from __future__ import annotations

import numpy as np
import openmm

from dataclasses import replace

from ..effects import SoftRepulsion
from ..engine import make_simulation, read_state
from ..model.assembly import GrainAssembly
from ..model.grain import Grain
from ..model.packing import PackingSpec, loose_assembly, measure_free_volume
from .schedule import IsotropicRamp, Periodic
from .updaters import BoxResize, rescale_grains


def pack(grain: Grain, spec: PackingSpec, effects, settings, log=print):
    """Build and relax a packing at the target free volume.

    ``effects`` are the run's effects (hardness, adhesion, ...); a SoftRepulsion is added for the
    compression stage and switched off afterwards. Returns ``(assembly, info)`` with ``info``
    holding the measured free-volume fraction and the iterations.
    """
    asm = loose_assembly(grain, spec.grid, spec.seed)
    phi0 = measure_free_volume(asm, spec.probe_radius)
    v_occ = (1 - phi0) * np.prod(asm.box)
    target_box = asm.box * (v_occ / (1 - spec.free_volume) / np.prod(asm.box)) ** (1 / 3)

    pair_effects = [e for e in effects if e.pairwise]
    soft = SoftRepulsion(A=10.0)
    all_effects = list(effects) + [soft]
    soft_settings = replace(settings, threads=1) if settings.platform in ("CPU", "auto") else settings
    sim = make_simulation(asm, all_effects, soft_settings, spec.seed, friction=5.0)
    ctx = sim.context
    for e in pair_effects:
        e.set_strength(ctx, 0.0)
    cutoff = max(e.cutoff for e in all_effects if e.pairwise)
    steps = int(round(spec.compress_time / settings.dt))
    resize = BoxResize(Periodic(10), IsotropicRamp(tuple(asm.box), tuple(target_box), spec.compress_time),
                       settings.dt, grain.n_beads, cutoff)
    sim.reporters.append(resize)
    sim.step(steps)
    sim.reporters.remove(resize)
    st = read_state(ctx)
    rescale_grains(ctx, st["positions"], st["box"], target_box, grain.n_beads)

    # Push overlaps apart with ever stiffer soft repulsion before the r^-12 wall comes on.
    for a in (10.0, 100.0, 1000.0):
        soft.set_strength(ctx, a / soft["A"])
        openmm.LocalEnergyMinimizer.minimize(ctx, 1e-2, 1000)
    for e in pair_effects:
        e.set_strength(ctx, 1.0)
    st = read_state(ctx, velocities=True)
    sim = make_simulation(GrainAssembly(grain, st["positions"], st["box"]), effects, settings, spec.seed + 1,
                          friction=5.0, velocities=st["velocities"])  # the real model only, the run's threads
    ctx = sim.context
    relax_steps = int(round(spec.relax_time / settings.dt))
    history = []
    for it in range(spec.max_iterations):
        openmm.LocalEnergyMinimizer.minimize(ctx, 1e-3, 2000)
        sim.step(relax_steps)
        st = read_state(ctx, energy=True)
        if not np.isfinite(st["potential"]):
            raise RuntimeError(f"packing blew up (potential energy {st['potential']}) at iteration {it}")
        cur = GrainAssembly(grain, st["positions"], st["box"])
        phi = measure_free_volume(cur, spec.probe_radius)
        history.append({"iteration": it, "box_sigma": st["box"].tolist(), "free_volume": phi})
        log(f"packing: iteration {it}: box {np.round(st['box'], 3).tolist()} sigma, free volume {phi:.4f} "
            f"(target {spec.free_volume})")
        if abs(phi - spec.free_volume) <= spec.tolerance:
            info = {"free_volume_measured": phi, "free_volume_target": spec.free_volume,
                    "iterations": history, "potential_energy_epsilon": st["potential"]}
            return cur, info
        new_box = st["box"] * _volume_factor(history, spec.free_volume) ** (1 / 3)
        rescale_grains(ctx, st["positions"], st["box"], new_box, grain.n_beads)
    raise RuntimeError(f"packing did not reach free_volume={spec.free_volume} within {spec.max_iterations} "
                       f"corrections; history: {history}")


def _volume_factor(history, target: float) -> float:
    """Box-volume factor towards the target free volume: a secant step in (ln V, phi) once two
    iterations exist (free volume rises with volume), else the constant-occupied-volume guess."""
    phi = history[-1]["free_volume"]
    factor = (1 - phi) / (1 - target)
    if len(history) >= 2:
        (v1, p1), (v2, p2) = [(np.log(np.prod(h["box_sigma"])), h["free_volume"]) for h in history[-2:]]
        if v2 != v1 and (p2 - p1) / (v2 - v1) > 0:
            factor = float(np.exp((target - p2) / ((p2 - p1) / (v2 - v1))))
    return float(np.clip(factor, 0.9, 1.1))
