"""Is one cell on image shifts the same model as its stacked copies? The tail of a paper run.

Below a box height of twice the cut-off a run either stacks its two copies and simulates both
(``replicate_when="needed"``: 54 grains for 27, each copy with its own noise) or keeps the one
packing with the pair kernel's image shifts (``"auto"``, the default since 2026-12-20: the paper's
27 grains to the end, as LAMMPS runs it). Both are the same up to the stacking frame (strain 0.72
in Simulation 1); this benchmark compares what comes after: per seed (packing and noise) one run
of each, Simulation 1 at K = 100 on the paper's 27-grain packing, to strain 0.8. On a strain grid
over the tail, for

* the stress-strain curve (stress_zz [epsilon/sigma^3]),
* the coordination number,
* the free-volume fraction (trajectory frames),

the RMS over strain of (images mean - stacked mean) is held against two standard errors of a
difference of means, 2 * noise * sqrt(2 / n_seeds), noise = RMS over strain of the stacked runs'
seed-to-seed standard deviation (``equivalence.compare``: reference = stacked, variant = images).
Wall times of both are printed too.

    python benchmarks/tail_equivalence.py --seeds 1,2,3 --dt 0.004 --workers 2 --out /work/tail-eq \\
        --results benchmarks/results/tail-equivalence-DATE.json
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from equivalence import compare  # benchmarks/equivalence.py: RMS difference of means vs two standard errors
from riceomm.engine import EngineSettings
from riceomm.protocols.compression import run_compression
from riceomm.protocols.sweep import Protocol

MODES = ("needed", "auto")  # the stacked copies (reference), one cell on image shifts
GRID = np.round(np.arange(0.72, 0.8001, 0.01), 3)  # strain, the tail
FREE_VOLUME_STRAINS = (0.74, 0.77, 0.8)


def config(seed: int, mode: str, dt: float, threads: int):
    cfg = [c for c in Protocol("sim1").configs(EngineSettings(dt=dt, threads=threads), seed=seed) if c.K == 100.0][0]
    return replace(cfg, name=f"K100-s{seed}-{mode}", compression=replace(cfg.compression, replicate_when=mode))


def run_one(args) -> dict:
    seed, mode, dt, threads, out = args
    cfg = config(seed, mode, dt, threads)
    t0 = time.perf_counter()
    run_compression(cfg, Path(out) / cfg.name, packing_cache=Path(out) / "packings", log=lambda *a: None,
                    progress=False)
    return {"seed": seed, "mode": mode, "wall_s": time.perf_counter() - t0, "dir": str(Path(out) / cfg.name)}


def tail_rows(run_dir: str) -> dict:
    from riceomm.analysis.freevolume import free_volume_fraction
    import mdtraj as md

    df = pd.read_csv(Path(run_dir) / "frames.csv")
    x = df["strain"].to_numpy()
    traj = md.load(str(Path(run_dir) / "trajectory.h5"))
    fv = []
    for s in FREE_VOLUME_STRAINS:
        k = int(np.argmin(np.abs(x - s)))
        fv.append(free_volume_fraction(traj.xyz[k].astype(float), traj.unitcell_lengths[k].astype(float)))
    info = json.loads((Path(run_dir) / "run.json").read_text())
    return {"stress_zz [epsilon/sigma^3]": np.interp(GRID, x, df["stress_zz [epsilon/sigma^3]"]),
            "coordination_number": np.interp(GRID, x, df["coordination_number"]),
            "free_volume_fraction": np.array(fv), "simulated_grains": info["simulated_grains"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--dt", type=float, default=0.004, help="[tau]; 0.004 is validated at K = 100")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--threads", type=int, default=1, help="threads per run")
    ap.add_argument("--out", required=True, help="run folders (resumable)")
    ap.add_argument("--results", default=None, help="JSON summary")
    a = ap.parse_args(argv)
    try:
        seeds = [int(s) for s in a.seeds.split(",")]
    except ValueError:
        ap.error(f"--seeds {a.seeds!r}: comma-separated integers, e.g. 1,2,3")
    jobs = [(s, m, a.dt, a.threads, a.out) for s in seeds for m in MODES]
    with ProcessPoolExecutor(a.workers) as pool:
        runs = list(pool.map(run_one, jobs))
    rows = {r["mode"]: [] for r in runs}
    for r in runs:
        rows[r["mode"]].append(tail_rows(r["dir"]))
    summary = {"benchmark": "tail_equivalence", "dt_tau": a.dt, "seeds": seeds, "strain_grid": GRID.tolist(),
               "free_volume_strains": list(FREE_VOLUME_STRAINS), "runs": runs,
               "simulated_grains": {m: [x["simulated_grains"] for x in v] for m, v in rows.items()},
               "observables": {}}
    for obs in ("stress_zz [epsilon/sigma^3]", "coordination_number", "free_volume_fraction"):
        ref = np.array([x[obs] for x in rows["needed"]])
        var = np.array([x[obs] for x in rows["auto"]])
        summary["observables"][obs] = c = compare(ref, var)
        print(f"{obs:28s} RMS diff of means {c['rms_difference_of_means']:.4g}  bound {c['bound_2se']:.4g}  "
              f"ratio {c['ratio']:.2f}  {'equivalent' if c['equivalent'] else 'NOT equivalent'}")
    for m in MODES:
        w = [r["wall_s"] for r in runs if r["mode"] == m]
        print(f"wall per run, {m:6s}: {np.mean(w):.0f} s (mean of {len(w)}; {a.workers} runs at a time)")
    if a.results:
        Path(a.results).write_text(json.dumps(summary, indent=1))
    return 0 if all(c["equivalent"] for c in summary["observables"].values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
