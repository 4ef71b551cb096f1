"""Sweep throughput: runs per hour of quick compression runs with 1 and 2 Dask workers (one thread
each), and one run at a time on 2 threads; the driver's overhead per run (catalog, scheduling,
result transfer). Run on an otherwise idle machine:

    python benchmarks/sweep_scaling.py [--runs 4] [--steps 1000] [--json OUT.json]

The runs are the quick system (8 grains x 125 beads) at the quick rate, all from one packing built
before the timing; each configuration runs the same runs into a fresh sweep folder.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from riceomm.bench.core import cpu_model
from riceomm.engine import EngineSettings
from riceomm.protocols import compression as C
from riceomm.protocols.sweep import Protocol
from riceomm.sweeps import Catalog, run_sweep
from riceomm.sweeps.runner import close_client, make_client

PROTOCOL = """name = "bench_sweep"
system = "quick8"
[run]
K = 100.0
epsilon = 1.0
cutoff = 2.5
free_volume = 0.30
compression_rate = 0.2
total_steps = {steps}
output_interval = 250
max_strain = 0.5
packing_seed = 1
[sweep]
K = {ks}
"""


def _warm_up():
    import riceomm.sweeps.tasks  # noqa: F401
    from riceomm.kernels import plugin

    plugin.load()


def one(proto: Path, tmp: Path, name: str, packings: Path, workers: int, threads: int) -> dict:
    out = tmp / name
    shutil.copytree(packings, out / "packings")
    client = make_client(None, workers)  # started before the clock: a sweep's fixed cost, a few s
    client.run(_warm_up)  # imports and the C++ kernels loaded in every worker before the clock
    t0 = time.perf_counter()
    run_sweep(str(proto), out, engine=EngineSettings(platform="CPU"), threads_per_run=threads, client=client,
              progress=False, log=lambda *a: None)
    wall = time.perf_counter() - t0
    close_client(client)
    table = Catalog(out).table()
    assert (table["status"] == "done").all(), table[["label", "status", "error"]]
    run_walls = table["wall_time [s]"].to_numpy()
    n = len(table)
    # the engine's own cost: on each worker (host/pid), the gaps between one run's end and the next
    # one's start, and before the first; the imbalance between workers is not counted as overhead
    gaps = []
    for _w, g in table.sort_values("started_at").groupby("host"):
        ends = g["finished_at"].to_numpy()
        starts = g["started_at"].to_numpy()
        gaps += list(starts[1:] - ends[:-1])
    overhead = float(np.mean(gaps)) if gaps else float("nan")
    return {"workers": workers, "threads_per_run": threads, "runs": n, "wall_s": wall,
            "run_walls_s": [round(float(x), 3) for x in run_walls],
            "runs_per_hour": 3600 * n / wall, "mean_run_s": float(run_walls.mean()),
            "overhead_per_run_s": overhead, "overhead_fraction_of_a_run": overhead / float(run_walls.mean()),
            "imbalance_s": float(wall - run_walls.sum() / workers)}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=4)
    ap.add_argument("--steps", type=int, default=1000, help="steps per run (dt 0.001 tau)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="riceomm-sweep-bench-"))
    ks = [50.0 + 25.0 * i for i in range(a.runs)]
    proto = tmp / "bench_sweep.toml"
    proto.write_text(PROTOCOL.format(steps=a.steps, ks=ks))
    packings = tmp / "packings"
    C.get_packing(Protocol(str(proto)).configs(EngineSettings(platform="CPU"))[0], packings, log=lambda *a: None)
    res = {"cpu": cpu_model(), "cores": os.cpu_count(), "steps_per_run": a.steps,
           "system": "quick8 (8 grains x 125 beads)", "configs": []}
    for name, workers, threads in (("w1t1", 1, 1), ("w2t1", 2, 1), ("w1t2", 1, 2)):
        r = one(proto, tmp, name, packings, workers, threads)
        res["configs"].append(r)
        print(f"{workers} worker(s) x {threads} thread(s): {r['runs']} runs in {r['wall_s']:.1f} s = "
              f"{r['runs_per_hour']:.0f} runs/h; mean run {r['mean_run_s']:.1f} s; driver overhead "
              f"{r['overhead_per_run_s']:.3f} s/run between runs on a worker ({100 * r['overhead_fraction_of_a_run']:.1f} % "
              f"of a run); wall minus busy time per worker {r['imbalance_s']:.2f} s")
    by = {(c["workers"], c["threads_per_run"]): c for c in res["configs"]}
    res["parallel_efficiency_2_workers"] = by[(2, 1)]["runs_per_hour"] / (2 * by[(1, 1)]["runs_per_hour"])
    res["two_workers_vs_one_run_on_two_threads"] = by[(2, 1)]["runs_per_hour"] / by[(1, 2)]["runs_per_hour"]
    print(f"parallel efficiency, 2 workers vs 1: {res['parallel_efficiency_2_workers']:.2f} of ideal; "
          f"2 workers x 1 thread vs 1 run on 2 threads: {res['two_workers_vs_one_run_on_two_threads']:.2f}x runs/h")
    print(f"CPU: {res['cpu']}, {res['cores']} cores")
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=2) + "\n")
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
