"""Steps/s of the default model on the CPU and Reference platforms side by side (riceomm's kernels
serve both; the same run bit for bit): ``python benchmarks/platform_step_rate.py [--repeats 2]``.

quick8 and paper27 packings of Simulation 1 (K = 100, seed 1), Reference at threads None/2/1 and CPU
at 2/1, interleaved ``--repeats`` times in one process; the best of 3 x 2000 steps each.
"""

import argparse

from riceomm.engine import make_simulation
from riceomm.kernels import plugin
from step_rate import best_steps_per_s, sim1_packing

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2)
    a = ap.parse_args()
    print("scale platform threads kernel_threads steps_per_s")
    for scale in ("quick", "full"):
        for plat, th in (("Reference", None), ("Reference", 2), ("Reference", 1), ("CPU", 2), ("CPU", 1)) * a.repeats:
            cfg, single = sim1_packing(scale, th, plat)
            sim = make_simulation(single, cfg.effects(), cfg.engine, 1)
            print(scale, plat, th, plugin._state.get("threads"), f"{best_steps_per_s(sim, 2000):.0f}", flush=True)
