"""Does the model object cost speed? The base model (no extra effect) of this tree against an earlier
commit, side by side: steps/s at the paper's packing (27 grains, box rescale every 10 steps, as a run)
and the wall time of a short real compression run (frames, stress analysis, checkpoints included).

    python benchmarks/model_overhead.py --base 3b08b33 [--rounds 4] [--steps 1500] [--out FILE.json]

Each round runs the two trees one after the other in fresh processes (the older one from a git
worktree); the best round of each is kept (load on a shared machine only slows a round).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# The same script runs in both trees: it only uses what both have (make_simulation, BoxResize,
# run_compression) and builds the base effects the way each tree's RunConfig does.
PROBE = r"""
import json, sys, tempfile, time
from pathlib import Path
import openmm
from riceomm.engine import EngineSettings, make_simulation
from riceomm.protocols.compression import RunConfig, get_packing, run_compression, CompressionSpec
from riceomm.protocols.schedule import Periodic, UniaxialTrueStrain
from riceomm.protocols.sweep import load_system
from riceomm.protocols.updaters import BoxResize
steps, cache = int(sys.argv[1]), sys.argv[2]
grain, packing = load_system("paper27")
cfg = RunConfig(grain=grain, packing=packing, engine=EngineSettings(platform="CPU"))
asm, _ = get_packing(cfg, cache, log=lambda *a: None)
sim = make_simulation(asm, cfg.effects(), cfg.engine, 1)
openmm.LocalEnergyMinimizer.minimize(sim.context, 1e-3, 2000)
sim.reporters.append(BoxResize(Periodic(10), UniaxialTrueStrain(tuple(asm.box), 0.005), 0.001, asm.n_beads, 2.5))
sim.step(100)
t0 = time.perf_counter(); sim.step(steps); rate = steps / (time.perf_counter() - t0)
grain8, packing8 = load_system("quick8")
run = RunConfig(grain=grain8, packing=packing8, engine=EngineSettings(platform="CPU"),
                compression=CompressionSpec(compression_rate=0.2, total_steps=2000, output_interval=250, max_strain=0.5))
get_packing(run, cache, log=lambda *a: None)
with tempfile.TemporaryDirectory() as d:
    t0 = time.perf_counter()
    run_compression(run, Path(d) / "r", packing_cache=cache, log=lambda *a: None, progress=False)
    wall = time.perf_counter() - t0
print(json.dumps({"steps_per_s_27": rate, "quick_run_s": wall}))
"""


def probe(tree: Path, steps: int, cache: str) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run([sys.executable, "-c", PROBE, str(steps), cache], env=env, cwd=tree, check=True,
                         capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", required=True, help="earlier commit to compare with (e.g. 3b08b33)")
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        old = Path(tmp) / "base"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(old), args.base], check=True,
                       capture_output=True)
        cache = str(Path(tmp) / "packings")
        rounds = {"base": [], "this": []}
        try:
            for r in range(args.rounds):
                for name, tree in (("base", old), ("this", ROOT)):
                    rounds[name].append(probe(tree, args.steps, cache))
                    print(f"round {r} {name}: {rounds[name][-1]}", file=sys.stderr, flush=True)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old)], check=False)
    best = {k: {"steps_per_s_27": max(x["steps_per_s_27"] for x in v), "quick_run_s": min(x["quick_run_s"] for x in v)}
            for k, v in rounds.items()}
    result = {"benchmark": "model overhead (base model, no extra effect)", "base_commit": args.base,
              "cpu": platform.processor() or platform.machine(), "load_average": os.getloadavg(),
              "best": best, "rounds": rounds,
              "ratio_steps_per_s": best["this"]["steps_per_s_27"] / best["base"]["steps_per_s_27"],
              "ratio_quick_run_time": best["this"]["quick_run_s"] / best["base"]["quick_run_s"]}
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
