"""Bare steps/s of the default model (no reporters):
``python benchmarks/step_rate.py THREADS [quick|full] [CPU|Reference|auto] [COPIES]``.

The packing of Simulation 1 (seed 1; quick: 8 grains, full: 27 grains x 125 beads) is built once
into /tmp/riceomm-packcache; the Simulation steps 200 steps to warm up, then 3 x 2000 steps; the
best rate is printed, with the time per bead-step [ns]; COPIES (default 1) stacks that many copies of
the packing along z (the quick moulding's 16 grains: quick auto 2). Use it side by side (same machine, same minute) to compare kernel changes.
``sim1_packing`` and ``best_steps_per_s`` also serve ``effect_step_cost.py``.
"""

import sys
import time

from riceomm.engine import EngineSettings, make_simulation
from riceomm.protocols.compression import get_packing
from riceomm.protocols.sweep import Protocol


def sim1_packing(scale: str, threads: int, platform: str = "CPU"):
    """(config, packing) of Simulation 1 at K = 100, seed 1, on ``platform`` at ``threads``."""
    cfg = Protocol("sim1", scale=scale).configs(EngineSettings(platform=platform, threads=threads))[2]
    single, _ = get_packing(cfg, "/tmp/riceomm-packcache", log=lambda *a: None)
    return cfg, single


def best_steps_per_s(sim, steps: int, rounds: int = 3) -> float:
    """200 warm-up steps, then the best of ``rounds`` x ``steps`` steps [steps/s]."""
    sim.step(200)
    best = 0.0
    for _ in range(rounds):
        t = time.perf_counter()
        sim.step(steps)
        best = max(best, steps / (time.perf_counter() - t))
    return best


if __name__ == "__main__":
    threads = int(sys.argv[1]) if len(sys.argv) > 1 else 1
    scale = sys.argv[2] if len(sys.argv) > 2 else "full"
    platform = sys.argv[3] if len(sys.argv) > 3 else "CPU"
    copies = sys.argv[4] if len(sys.argv) > 4 else "1"
    if not copies.isdigit() or int(copies) < 1:
        sys.exit(f"step_rate.py: COPIES={copies!r} must be a whole number >= 1")
    copies = int(copies)
    cfg, single = sim1_packing(scale, threads, platform)
    asm = single.replicated(1, 1, copies)
    sim = make_simulation(asm, cfg.effects(), cfg.engine, 1)
    best = best_steps_per_s(sim, 2000)
    print(f"{scale} ({asm.n_grains} grains, {asm.n_particles} beads), {platform} "
          f"({sim.context.getPlatform().getName()}), {threads} thread(s): {best:.0f} steps/s "
          f"({1e3 / best:.3f} ms/step, {1e9 / best / asm.n_particles:.0f} ns per bead-step)")
