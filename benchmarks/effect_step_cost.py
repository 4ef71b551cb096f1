"""ms/step of the base model and of the base + each named effect, one thread, side by side:
``python benchmarks/effect_step_cost.py full|quick [EFFECT,...]`` (default MoistureHardness).

The packing of Simulation 1 (seed 1, K = 100) from /tmp/riceomm-packcache; 200 warm-up steps, then
the best of 3 x 1000 steps (no reporters, no box rescale). Run two trees alternately
(``PYTHONPATH=TREE python benchmarks/effect_step_cost.py``) to compare a kernel change.
"""

import sys

from riceomm.effects import Model, available
from riceomm.engine import make_simulation
from step_rate import best_steps_per_s, sim1_packing  # benchmarks/ is the script's own folder

scale = sys.argv[1] if len(sys.argv) > 1 else "full"
names = (sys.argv[2] if len(sys.argv) > 2 else "MoistureHardness").split(",")
if scale not in ("full", "quick") or set(names) - set(available()):
    sys.exit(f"usage: effect_step_cost.py full|quick [EFFECT,...]; known effects: {', '.join(available())}")
cfg, single = sim1_packing(scale, 1)
out = []
for label, model in [("base", Model())] + [(n, Model().with_effects({"type": n})) for n in names]:
    best = best_steps_per_s(make_simulation(single, model.effects(), cfg.engine, 1), 1000)
    out.append(f"{label} {1e3 / best:.3f} ms/step")
print(f"{scale} ({single.n_grains} grains), 1 thread: " + "; ".join(out))
