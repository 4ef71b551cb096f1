"""What one Verlet-list build of riceomm's C++ GrainPairForce costs: the loop's fixed cost per rebuild.

``python benchmarks/pair_list_build.py [--grids 2,2,4:3,3,3] [--density 1.0] [--repeats 40]
[--json FILE]``

Per grid of grains (125 beads each, seeded orientations, centres packed to ``--density`` beads per
sigma^3): a Context holding only the pair force (LJ, cutoff 2.5 sigma, skin 0.1 sigma) on the
Reference platform, one thread. It times force evaluations after every bead moved by 0.3 sigma (each
forces a build; the build counter is checked) and after moves of 1e-6 sigma (none does); their
difference is the build [ms]. To compare two versions of the kernel run it from each checkout in turn
(``PYTHONPATH=OTHER python benchmarks/pair_list_build.py``), alternating, on an idle machine.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
import openmm

from riceomm.kernels import plugin
from riceomm.model.assembly import GrainAssembly, set_box
from riceomm.model.grain import build_grain
from riceomm.model.packing import loose_assembly
from riceomm.platforms import make_context


def packed(grid, density: float, seed: int = 1) -> GrainAssembly:
    """Grains at a lattice of seeded orientations, their centres drawn together (shapes kept) to
    ``density`` beads/sigma^3; grains may overlap (the list build does not care)."""
    loose = loose_assembly(build_grain(), grid, seed)
    n_b = loose.n_beads
    box = np.full(3, (loose.n_particles / density) ** (1 / 3)) * np.asarray(grid) / np.cbrt(np.prod(grid))
    c = loose.centres()
    shift = np.repeat(c * (box / loose.box) - c, n_b, axis=0)
    return GrainAssembly(loose.grain, loose.positions + shift, box)


def build_cost(asm: GrainAssembly, repeats: int, seed: int = 2) -> dict:
    system = openmm.System()
    for _ in range(asm.n_particles):
        system.addParticle(1.0)
    set_box(system, asm.box)
    system.addForce(plugin.grain_pair_force(asm.n_particles, asm.excluded_pairs(), epsilon=1.0, sigma=1.0, cutoff=2.5))
    ctx = make_context(system, openmm.VerletIntegrator(0.001), "Reference")
    rng = np.random.default_rng(seed)
    x0 = asm.positions

    def timed(step: float):
        walls, builds = [], []
        for _ in range(repeats):
            x = x0 + rng.normal(0.0, step, x0.shape)
            ctx.setPositions(x)
            b0 = plugin.pair_list_builds()
            t0 = time.perf_counter()
            ctx.getState(getForces=True)
            walls.append(time.perf_counter() - t0)
            builds.append(plugin.pair_list_builds() - b0)
        return float(np.median(walls)), builds

    ctx.setPositions(x0)
    ctx.getState(getForces=True)  # first build and warm-up
    small, b_small = timed(1e-6)
    big, b_big = timed(0.3)
    small2, b_small2 = timed(1e-6)  # re-anchored list after the big moves: no builds again
    if min(b_big) < 1:
        sys.exit("pair_list_build.py: a 0.3 sigma move did not rebuild the list")
    if sum(b_small2) > 1:
        sys.exit(f"pair_list_build.py: 1e-6 sigma moves rebuilt the list {sum(b_small2)} times")
    forces_ms = 1e3 * min(small, small2)
    return {"beads": asm.n_particles, "box [sigma]": [round(float(v), 3) for v in asm.box],
            "pairs in list": plugin.pair_list_size(), "forces, no build [ms]": round(forces_ms, 3),
            "forces + build [ms]": round(1e3 * big, 3), "build [ms]": round(1e3 * big - forces_ms, 3)}


def parse_grids(text: str):
    try:
        grids = [tuple(int(v) for v in g.split(",")) for g in text.split(":")]
    except ValueError:
        sys.exit(f"pair_list_build.py: --grids {text!r}: want nx,ny,nz[:nx,ny,nz...]")
    if any(len(g) != 3 or min(g) < 1 for g in grids):
        sys.exit(f"pair_list_build.py: --grids {text!r}: three positive integers per grid")
    return grids


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grids", default="2,2,4:3,3,3", help="grain grids nx,ny,nz separated by ':'")
    ap.add_argument("--density", type=float, default=1.0, help="beads per sigma^3 (default 1.0)")
    ap.add_argument("--repeats", type=int, default=40)
    ap.add_argument("--json", help="write the figures here")
    a = ap.parse_args(argv)
    if not 0.1 <= a.density <= 1.5:
        sys.exit(f"pair_list_build.py: --density {a.density}: want 0.1-1.5 beads/sigma^3")
    if a.repeats < 3:
        sys.exit(f"pair_list_build.py: --repeats {a.repeats}: want 3 or more")
    grids = parse_grids(a.grids)
    plugin.set_threads(1)
    rows = []
    for g in grids:
        r = {"grid": list(g), **build_cost(packed(g, a.density), a.repeats)}
        rows.append(r)
        print(json.dumps(r))
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"kernel source": str(plugin.SOURCES[0].parent), "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
