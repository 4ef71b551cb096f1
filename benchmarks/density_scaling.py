"""Steps/s along a compression: how the cost of a step grows as the packing densifies.

Takes a finished (or running) run folder, rebuilds the System on trajectory frames at a few
strains and times MD steps there (no output; ``--rescale``: with the run's box rescale), as the
single packing and, past the stacking strain of a run that stacked its copies, as the stacked one
(a run on image shifts, ``replicated_at_step`` null, stays one cell). With riceomm's pair kernel
the Verlet-list builds per 1000 steps and the pairs in the list come with each figure::

    python benchmarks/density_scaling.py RUN_DIR [--strains 0,0.4,0.7,0.8] [--rep fast] [--steps 300] [--rescale]

RUN_DIR is e.g. the folder written by ``python -m riceomm bench --paper-run fast``. Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    import mdtraj as md
    import pandas as pd

    from riceomm.bench.core import engine_settings, model_effects
    from riceomm.engine import make_simulation
    from riceomm.kernels import plugin
    from riceomm.model.assembly import GrainAssembly
    from riceomm.protocols.schedule import Periodic, UniaxialTrueStrain
    from riceomm.protocols.updaters import BoxResize
    from riceomm.model.grain import build_grain
    from riceomm.protocols.compression import RunConfig

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir")
    ap.add_argument("--strains", default="0,0.4,0.7,0.8")
    ap.add_argument("--rep", default="fast")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--rescale", action="store_true", help="time with the run's box rescale (every "
                    "rescale_interval steps at its rate), as a run steps")
    ap.add_argument("--cpu-time", action="store_true", help="steps per CPU second of this process instead "
                    "of per wall second (with --threads 1: a kernel change compared on a busy machine)")
    a = ap.parse_args(argv)
    d = Path(a.run_dir)
    if not (d / "run.json").is_file() or not (d / "trajectory.h5").is_file():
        ap.error(f"{d}: not a run folder (run.json and trajectory.h5 expected)")
    info = json.loads((d / "run.json").read_text())
    cfg = RunConfig.from_dict(info["config"])
    grain = build_grain(cfg.grain)
    traj = md.load(str(d / "trajectory.h5"))
    df = pd.read_csv(d / "frames.csv")
    nz, stacked_at = info["replicate_z"], info.get("replicated_at_step", 0)
    stacked_at = float("inf") if stacked_at is None else stacked_at  # one cell to the end (image shifts)
    st = engine_settings(a.rep, threads=a.threads)
    out = []
    for target in (float(x) for x in a.strains.split(",")):
        k = int(np.argmin(np.abs(df["strain"].to_numpy() - target)))
        single = df["step"][k] <= stacked_at and nz > 1
        copies = 1 if single else nz
        n = traj.n_atoms // nz * copies
        box = traj.unitcell_lengths[k].astype(float) * np.array([1.0, 1.0, copies / nz])
        sim = make_simulation(GrainAssembly(grain, traj.xyz[k, :n].astype(float), box), model_effects(cfg.K),
                              st, 1)
        comp = cfg.compression
        if a.rescale:
            sim.reporters[:] = [BoxResize(Periodic(comp.rescale_interval), UniaxialTrueStrain(
                tuple(box), comp.compression_rate, comp.poisson_ratio), st.dt, grain.n_beads, cfg.model.max_cutoff,
                images=copies < nz)]
        counted = st.lj_kernel() == "plugin"
        sim.step(20)
        b0 = plugin.pair_list_builds() if counted else 0
        t0 = time.perf_counter() if not a.cpu_time else time.process_time()
        sim.step(a.steps)
        rate = a.steps / ((time.perf_counter() if not a.cpu_time else time.process_time()) - t0)
        out.append({"strain": float(df["strain"][k]), "n_grains": copies * info["n_grains"] // nz,
                    "box [sigma]": box.tolist(), "steps_per_s": rate,
                    "builds_per_1000_steps": 1000 * (plugin.pair_list_builds() - b0) / a.steps if counted else None,
                    "pairs_in_list": plugin.pair_list_size() if counted else None})
        print(f"strain {out[-1]['strain']:.2f}, {out[-1]['n_grains']} grains: {rate:.0f} steps/s, "
              f"{out[-1]['builds_per_1000_steps']} list builds / 1000 steps, {out[-1]['pairs_in_list']} pairs",
              file=sys.stderr, flush=True)
    print(json.dumps({"run_dir": str(d), "representation": a.rep, "rescale": a.rescale, "points": out}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
