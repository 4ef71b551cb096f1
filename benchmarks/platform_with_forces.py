"""ms/step on the Reference and CPU platforms, side by side, of systems that hold OpenMM forces beside
riceomm's kernels: ``python benchmarks/platform_with_forces.py [quick,full] [--effects A,B] [--repeats 2]``.

Cases: the adhesion test's five grains with its apparatus (plunger, substrate tethers, glue: three
CustomExternalForces), and the Simulation 1 packing (seed 1, K = 100; quick: 8 grains, full: 27) with
each named effect (default: every effect of the library) at its default parameters. One thread
(the diagnosis loop's setting), 200 warm-up steps, then the best of 3 x 1000 steps, the updaters of
stateful effects included (a Simulation's step calls them); the two platforms alternate
``--repeats`` times in one process. The "auto" platform's rule (riceomm/platforms.py) rests on it.
"""

import argparse
import json
import platform as host

import openmm

from riceomm.effects import Model, available
from riceomm.engine import EngineSettings, make_simulation
from riceomm.model.assembly import GrainAssembly
from riceomm.model.grain import GrainSpec, build_grain
from riceomm.platforms import choose_platform
from riceomm.virtual import adhesion
from step_rate import best_steps_per_s, sim1_packing  # benchmarks/ is the script's own folder


def adhesion_system(model):
    """The five-grain pull-off layout of riceomm.virtual.adhesion with its three apparatus forces."""
    grain = build_grain(GrainSpec())
    pos, box = adhesion.five_grain_layout(grain, 2 ** (1 / 6), model.max_cutoff, 12.0)
    asm = GrainAssembly(grain, pos, box)
    forces = []
    for expr in ("k*max(0, z - 1e3)^2", "k*((x-x0)^2 + (y-y0)^2 + (z-z0)^2)", "0.5*k*((x-x0)^2 + (y-y0)^2 + (z-z0)^2)"):
        f = openmm.CustomExternalForce(expr)
        f.addGlobalParameter("k", 10.0)
        for p in ("x0", "y0", "z0")[: 3 if "x0" in expr else 0]:
            f.addPerParticleParameter(p)
        for i in range(0, asm.n_particles, 7):
            f.addParticle(i, [float(v) for v in pos[i]] if "x0" in expr else [])
        forces.append(f)
    return asm, forces


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scales", nargs="?", default="quick,full")
    ap.add_argument("--effects", default=",".join(available()))
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--json", default=None, help="write the table here too")
    a = ap.parse_args()
    names = [n for n in a.effects.split(",") if n]
    unknown = set(names) - set(available())
    if unknown:
        ap.error(f"--effects: unknown {sorted(unknown)}; known: {', '.join(available())}")
    scales = a.scales.split(",")
    if set(scales) - {"quick", "full"}:
        ap.error(f"scales {a.scales!r}: give quick, full or quick,full")
    if a.repeats < 1:
        ap.error(f"--repeats {a.repeats}: at least 1")
    rows = []
    cases = [("adhesion", "base", None)] + [(s, n, n) for s in scales for n in ["base"] + names]
    print(f"# {host.processor() or host.machine()}; ms/step, 1 thread")
    print("system effect auto Reference CPU CPU/Reference")
    for system, label, name in cases:
        model = Model() if name is None or name == "base" else Model().with_effects({"type": name})
        if system == "adhesion":
            asm, apparatus = adhesion_system(model)
        else:
            _, asm = sim1_packing(system, 1)
            apparatus = ()
        ms = {"Reference": [], "CPU": []}
        for _ in range(a.repeats):
            for plat in ms:
                sim = make_simulation(asm, model.effects(), EngineSettings(platform=plat, threads=1), 1,
                                      apparatus=[f.__copy__() for f in apparatus])
                ms[plat].append(1e3 / best_steps_per_s(sim, 1000))
                auto = choose_platform("auto", sim.system)
        r, c = min(ms["Reference"]), min(ms["CPU"])
        rows.append({"system": system, "effect": label, "auto": auto, "reference_ms_per_step": r,
                     "cpu_ms_per_step": c})
        print(f"{system} {label} {auto} {r:.3f} {c:.3f} {c / r:.2f}", flush=True)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=1)
