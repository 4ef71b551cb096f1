"""Steps/s of a compression run at chosen strains, from a finished run's own frames:
``python benchmarks/step_rate_vs_strain.py RUN_DIR [--strains 0,0.2,...] [--steps N] [--threads N]``.

Where a paper run's time goes along the run: the step rate at strain 0 (what ``bench`` measures)
is not the rate at strain 0.6, where grains touch everywhere. For each strain the frame of
``RUN_DIR/trajectory.h5`` nearest to it is loaded into a Context of the run's model (27 grains
before the run stacked its copies, all of them after; velocities drawn at the set temperature), and
``--steps`` steps are timed with the run's box rescale (every ``rescale_interval`` steps, at the
run's rate), after 200 warm-up steps; ``--single-cell`` times the first copy alone after the
run stacked them (as a run with image shifts simulates it). Printed per strain: steps/s, the Verlet-list builds per
1000 steps and the pairs in the list (riceomm's pair kernel).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import mdtraj
import numpy as np

from riceomm.engine import make_simulation
from riceomm.kernels import plugin
from riceomm.model.assembly import set_box
from riceomm.protocols.compression import RunConfig, get_packing
from riceomm.protocols.schedule import Periodic, UniaxialTrueStrain
from riceomm.protocols.updaters import BoxResize


def rate_at(cfg: RunConfig, single, info: dict, frame: mdtraj.Trajectory, steps: int,
            single_cell: bool = False) -> dict:
    """Time ``steps`` steps from one trajectory frame (positions [sigma], box [sigma])."""
    box = frame.unitcell_lengths[0].astype(float)
    pos = frame.xyz[0].astype(float)
    stacked = info.get("replicated_at_step") or 0
    copies = info["replicate_z"]
    n = single.positions.shape[0]
    if pos.shape[0] // n > 1 and (single_cell or box[2] / copies >= 2 * cfg.model.max_cutoff):
        # before stacking the frame is exact images of one copy; after it (single_cell) the first
        # copy's beads in one cell, as a run on image shifts would simulate them
        pos, box, copies = pos[:n], box / np.array([1.0, 1.0, copies]), 1
    asm = single.replicated(1, 1, copies)
    sim = make_simulation(asm, cfg.effects(), cfg.engine, cfg.seed)
    set_box(sim.context, box)
    sim.context.setPositions(pos)
    comp = cfg.compression
    sim.reporters[:] = sim.updaters + [BoxResize(Periodic(comp.rescale_interval),
                                                 UniaxialTrueStrain(tuple(box), comp.compression_rate,
                                                                    comp.poisson_ratio),
                                                 cfg.engine.dt, asm.n_beads, cfg.model.max_cutoff,
                                                 images=copies == 1)]
    sim.step(200)
    b0 = plugin.pair_list_builds()
    t0 = time.perf_counter()
    sim.step(steps)
    wall = time.perf_counter() - t0
    return {"n_grains": asm.n_grains, "box_z [sigma]": float(box[2]), "steps_per_s": steps / wall,
            "builds_per_1000_steps": 1000.0 * (plugin.pair_list_builds() - b0) / steps,
            "pairs_in_list": plugin.pair_list_size(), "stacked_at_step": stacked}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dir")
    p.add_argument("--strains", default="0,0.2,0.4,0.5,0.6,0.7,0.75,0.8")
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--single-cell", action="store_true",
                   help="after the run stacked its copies, time the first copy alone in one cell (image shifts)")
    p.add_argument("--out", default=None, help="write the table as JSON here")
    a = p.parse_args(argv)
    run = Path(a.run_dir)
    info = json.loads((run / "run.json").read_text())
    cfg = RunConfig.from_dict(info["config"])
    if a.threads:
        from dataclasses import replace
        cfg = replace(cfg, engine=replace(cfg.engine, threads=a.threads))
    single, _ = get_packing(cfg, "/tmp/riceomm-packcache", log=lambda *x: None)
    frames = __import__("pandas").read_csv(run / "frames.csv")
    traj = mdtraj.load(str(run / "trajectory.h5"))
    rows = []
    for e in [float(s) for s in a.strains.split(",")]:
        k = int(np.argmin(np.abs(frames["strain"].to_numpy() - e)))
        r = {"strain": float(frames["strain"].iloc[k]), **rate_at(cfg, single, info, traj[k], a.steps, a.single_cell)}
        rows.append(r)
        print(f"strain {r['strain']:.3f}  {r['n_grains']:3d} grains  box z {r['box_z [sigma]']:7.3f} sigma  "
              f"{r['steps_per_s']:7.0f} steps/s  {r['builds_per_1000_steps']:5.1f} builds/1000 steps  "
              f"{r['pairs_in_list']:7d} pairs", flush=True)
    if a.out:
        Path(a.out).write_text(json.dumps({"run_dir": str(run), "threads": a.threads, "steps": a.steps,
                                           "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
