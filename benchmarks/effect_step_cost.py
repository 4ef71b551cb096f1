"""ms/step of the base model and of the base + each named effect, one thread, side by side:
``python benchmarks/effect_step_cost.py full|quick [EFFECT,...]`` (default MoistureHardness).

The packing of Simulation 1 (seed 1, K = 100) from /tmp/riceomm-packcache; 200 warm-up steps, then
the best of 3 x 1000 steps (no reporters, no box rescale). Run two trees alternately
(``PYTHONPATH=TREE python benchmarks/effect_step_cost.py``) to compare a kernel change.
"""

import sys
import time

from riceomm.effects import Model
from riceomm.engine import EngineSettings, make_simulation
from riceomm.protocols.compression import get_packing
from riceomm.protocols.sweep import Protocol

scale = sys.argv[1] if len(sys.argv) > 1 else "full"
names = (sys.argv[2] if len(sys.argv) > 2 else "MoistureHardness").split(",")
cfg = Protocol("sim1", scale=scale).configs(EngineSettings(platform="CPU", threads=1))[2]
single, _ = get_packing(cfg, "/tmp/riceomm-packcache", log=lambda *a: None)
out = []
for label, model in [("base", Model())] + [(n, Model().with_effects({"type": n})) for n in names]:
    sim = make_simulation(single, model.effects(), cfg.engine, 1)
    sim.step(200)
    best = 0.0
    for _ in range(3):
        t = time.perf_counter()
        sim.step(1000)
        best = max(best, 1000 / (time.perf_counter() - t))
    out.append(f"{label} {1e3 / best:.3f} ms/step")
print(f"{scale} ({single.n_grains} grains), 1 thread: " + "; ".join(out))
