"""What the inter-grain effects' pair kernel saves the loop: the quick pull-off test (the loop's
commonest run, 625 beads) with LoadHistoryAdhesion, CapillaryBridge or SoftSurfaceLayer computed by riceomm's C++
GrainPairForce (the default; the run stays on the Reference platform) against the same effect as its
CustomNonbondedForce (which takes the run to the CPU platform), and the base model, side by side in
one process, one thread, alternating order. An effect of its own C++ angles (``plugin_kind``
"own_angles": PlasticCreep, MoistureHardness) is timed the same way against its OpenMM angle force
(PlasticCreep: a CustomAngleForce).

``python benchmarks/state_pair_cost.py [--effects LoadHistoryAdhesion=3.75,CapillaryBridge=1]
[--preloads 40,120] [--seeds 1] [--json benchmarks/results/state-pair-cost-DATE.json]``

Per run: wall time [s], the platform it ran on and its pull-off force [epsilon/sigma]; the two
kernels' pull-offs differ only by the chaos of the dynamics (the forces agree to 1e-11, tests/
test_state_pairs.py), so they are printed side by side, not asserted equal.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from datetime import date
from pathlib import Path

from riceomm import platforms
from riceomm.compare.calibration import calibrate
from riceomm.effects import Model, available, effect_from_dict
from riceomm.engine import EngineSettings
from riceomm.virtual.adhesion import adhesion_test


def timed_test(model: Model, preload: float, seed: int, engine) -> dict:
    """One quick pull-off test: wall time [s], platform, pull-off force [epsilon/sigma]."""
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        rows = adhesion_test({"preload": preload, "seed": seed}, d, engine, log=lambda *a: None, model=model)
        wall = time.perf_counter() - t0
    force = next(r["value"] for r in rows if r["observable"] == "pull_off_force")
    return {"wall [s]": round(wall, 2), "platform": platforms.CHOSEN[-1], "pull_off [epsilon/sigma]": force}


def kernel_switch(name: str):
    """(class, attribute, value) whose attribute set to None gives effect ``name`` its OpenMM force instead
    of riceomm's kernel: pair_kind (a GrainPairForce kind) or plugin_kind "own_angles"; None: neither."""
    cls = type(effect_from_dict({"type": name}))
    if getattr(cls, "pair_kind", None):
        return cls, "pair_kind", cls.pair_kind
    if getattr(cls, "plugin_kind", None) == "own_angles":
        return cls, "plugin_kind", "own_angles"
    return None


def parse_effects(text: str) -> list[tuple[str, float]]:
    out = []
    for item in text.split(","):
        name, _, s = item.strip().partition("=")
        if name not in available():
            sys.exit(f"state_pair_cost.py: --effects: unknown effect {name!r}")
        if kernel_switch(name) is None:
            sys.exit(f"state_pair_cost.py: --effects: {name} has no pair kernel (pair_kind) nor angles of its own")
        try:
            out.append((name, float(s or 1.0)))
        except ValueError:
            sys.exit(f"state_pair_cost.py: --effects: {item!r}: NAME=STRENGTH expected")
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--effects", default="LoadHistoryAdhesion=3.75,CapillaryBridge=1")
    p.add_argument("--preloads", default="40,120", help="preloads [mN]")
    p.add_argument("--seeds", type=int, default=1)
    p.add_argument("--json", default=f"benchmarks/results/state-pair-cost-{date.today()}.json")
    a = p.parse_args(argv)
    effects = parse_effects(a.effects)
    try:
        preloads = [float(x) for x in a.preloads.split(",") if x.strip()]
    except ValueError:
        sys.exit(f"state_pair_cost.py: --preloads {a.preloads!r}: comma-separated numbers [mN] expected")
    if not preloads or min(preloads) <= 0 or a.seeds < 1:
        sys.exit("state_pair_cost.py: --preloads must be positive [mN] and --seeds >= 1")
    engine = EngineSettings(threads=1)
    scale = calibrate(Model(), engine=engine)
    rows = []
    for name, strength in effects:
        cls, attr, kind = kernel_switch(name)
        model = Model(effects=[{"type": name, "strength": strength}])
        for mN in preloads:
            pre = float(scale.force_reduced(mN * 1e-3))
            for seed in range(1, a.seeds + 1):
                row = {"effect": name, "strength": strength, "preload [mN]": mN, "seed": seed,
                       "base": timed_test(Model(), pre, seed, engine)}
                order = ("kernel", "custom") if seed % 2 else ("custom", "kernel")
                for which in order:
                    setattr(cls, attr, kind if which == "kernel" else None)
                    try:
                        row[which] = timed_test(model, pre, seed, engine)
                    finally:
                        setattr(cls, attr, kind)
                row["custom / kernel"] = round(row["custom"]["wall [s]"] / row["kernel"]["wall [s]"], 2)
                row["kernel / base"] = round(row["kernel"]["wall [s]"] / row["base"]["wall [s]"], 2)
                print(json.dumps(row), flush=True)
                rows.append(row)
    out = {"command": " ".join(["python", "benchmarks/state_pair_cost.py", *(argv if argv is not None else sys.argv[1:])]),
           "threads": 1, "rows": rows}
    Path(a.json).parent.mkdir(parents=True, exist_ok=True)
    Path(a.json).write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
