"""What the one-thread rule for OpenMM's kernels costs: ``python benchmarks/effect_thread_rule.py
[--threads 2] [--repeats 2] [--scale full|quick]``.

A model with an effect on OpenMM custom forces (SoftSurfaceLayer, LoadHistoryAdhesion) on the CPU
platform at ``--threads``: the Context as riceomm makes it now (OpenMM's kernels on one thread,
riceomm's on ``--threads``: the run independent of the thread count) against the Context the CPU
platform would make by itself (Threads = ``--threads`` for both; sums that depend on it),
interleaved ``--repeats`` times, the best of 3 x 1000 steps each [steps/s]. Prints one line per
effect and rule.
"""

import argparse

import openmm

from riceomm.effects import Model
from riceomm.engine import EngineSettings, make_integrator
from riceomm.kernels import plugin
from riceomm.model.assembly import build_system
from riceomm.platforms import get_platform
from step_rate import best_steps_per_s, sim1_packing


class _Steps:
    """The minimum of a Simulation that best_steps_per_s needs."""

    def __init__(self, context, integrator):
        self.context, self.integrator = context, integrator

    def step(self, n):
        self.integrator.step(n)


def context(asm, effect: str, threads: int, rule: bool):
    eng = EngineSettings(platform="CPU", threads=threads)
    system = build_system(asm, Model(K=100.0, epsilon=1.0, effects=[{"type": effect, "strength": 1.0}]).effects(),
                          bonds=eng.bonds, bond_k=eng.bond_k, lj=eng.lj_kernel(), bonded=eng.bonded_kernel())
    integ = make_integrator(eng, eng.friction, seed=1)
    plat, props = get_platform("CPU", threads, system)  # the rule: Threads 1, riceomm's kernels on `threads`
    if not rule:
        props["Threads"] = str(threads)
        plugin.set_threads(threads)
    ctx = openmm.Context(system, integ, plat, props)
    ctx.setPositions(asm.positions)
    ctx.setVelocitiesToTemperature(300.0, 1)
    return _Steps(ctx, integ)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--scale", default="full", choices=("full", "quick"))
    a = ap.parse_args()
    _, asm = sim1_packing(a.scale, a.threads)
    print("scale effect threads rule steps_per_s")
    for _ in range(a.repeats):
        for effect in ("SoftSurfaceLayer", "LoadHistoryAdhesion"):
            for rule in (True, False):
                s = context(asm, effect, a.threads, rule)
                r = best_steps_per_s(s, 1000)
                print(a.scale, effect, a.threads, "openmm-1-thread" if rule else "openmm-n-threads", f"{r:.0f}",
                      flush=True)
