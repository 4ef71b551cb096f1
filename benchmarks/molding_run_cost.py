"""Wall time of one quick moulding per model, and the share its effects' updaters take.

    python benchmarks/molding_run_cost.py [--models base,ContactDamping,...] [--mass 20] [--seed 1]
        [--threads 1] [--work runs/molding-run-cost] [--json OUT.json]

The loop's moulding target (8 grains stacked to 16, 10 mm/s at tau = 0.1 s, W/R 1.4, the moulding
stress of 3.5 kPa through the base model's stress unit, every other test parameter its default) is
two thirds of a diagnosis with it. Each model (``base``, or an effect name at strength 1, the score
test's step) runs the same moulding one after another in this process, from one packing (built
once, not timed). Printed per model: wall time [s], the time in ``Integrator.step`` [s] and in the
updaters (the stateful effects' Python side) [s], the pair-list builds of the effects' own lists,
and the void fraction [1] (one seed: a check, not a level). Run it on an idle machine; compare
rows of one run only.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import openmm

from riceomm.compare.calibration import calibrate
from riceomm.diagnose.loop import candidate_names
from riceomm.effects import Model
from riceomm.engine import EngineSettings
from riceomm.protocols.compression import RunConfig, get_packing
from riceomm.protocols.sweep import load_system
from riceomm.virtual import molding

NAME = "molding_run_cost.py"


def timed_model_run(model: Model, params: dict, out: Path, engine, cache: Path) -> dict:
    """One moulding of ``model``; its wall time [s], integrator and updater times [s], void fraction."""
    spent = {"step": 0.0, "updaters": 0.0}
    made = molding.make_simulation

    def make(*a, **kw):
        sim = made(*a, **kw)
        for u in sim.updaters:
            report = u.report

            def timed(s, st, report=report):
                t = time.perf_counter()
                report(s, st)
                spent["updaters"] += time.perf_counter() - t
            u.report = timed
        integrator_step = sim.integrator.step

        def step(n):
            t = time.perf_counter()
            integrator_step(n)
            spent["step"] += time.perf_counter() - t
        sim.integrator.step = step
        return sim

    molding.make_simulation = make
    try:
        t0 = time.perf_counter()
        rows = molding.molding_test(params, out, engine, log=lambda *a: None, packing_cache=cache, model=model)
        wall = time.perf_counter() - t0
    finally:
        molding.make_simulation = made
    void = {r["observable"]: r["value"] for r in rows}["void_fraction"]
    return {"wall [s]": wall, "integrator [s]": spent["step"], "updaters [s]": spent["updaters"],
            "void_fraction [1]": void}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog=NAME, description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", default="base," + ",".join(candidate_names()))
    ap.add_argument("--mass", type=float, default=20.0, help="fill mass [g] (paper: 20-28)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--work", type=Path, default=Path("runs/molding-run-cost"))
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    names = [n.strip() for n in args.models.split(",") if n.strip()]
    known = set(candidate_names()) | {"base"}
    bad = [n for n in names if n not in known]
    if bad or not names:
        ap.error(f"--models: unknown {bad or names}; known: {', '.join(sorted(known))}")
    if not 20.0 <= args.mass <= 40.0:
        ap.error(f"--mass {args.mass:g} g: the quick moulding is made for 20-40 g")
    if args.threads < 1:
        ap.error(f"--threads {args.threads}: at least 1")
    engine = EngineSettings(threads=args.threads)
    scale = calibrate(Model(), tau_s=0.1, engine=engine)
    params = {"fill_mass_g": args.mass, "speed_mm_s": 10.0, "tau_s": 0.1, "water_ratio": 1.4, "seed": args.seed,
              "molding_stress": float(scale.stress_reduced(3.5))}
    cache = args.work / "packings"
    grain, packing = load_system("quick8")
    get_packing(RunConfig(name="packing", model=Model(), seed=args.seed, grain=replace(grain, water_ratio=1.4),
                          packing=replace(packing, free_volume=round(molding.initial_free_volume(args.mass), 6),
                                          seed=args.seed), engine=engine), cache, log=lambda *a: None)
    made = sorted(cache.rglob("*"))
    out = []
    for n in names:
        model = Model() if n == "base" else Model(effects=[{"type": n, "strength": 1.0}])
        r = {"model": n, **timed_model_run(model, params, args.work / n, engine, cache)}
        r["updater share"] = r["updaters [s]"] / r["wall [s]"]
        r["packing built in this run"] = sorted(cache.rglob("*")) != made  # then its time is in the wall time
        made = sorted(cache.rglob("*"))
        print(f"{n:22s} wall {r['wall [s]']:6.1f} s  integrator {r['integrator [s]']:6.1f} s  updaters "
              f"{r['updaters [s]']:5.1f} s ({100 * r['updater share']:.0f} %)  void {r['void_fraction [1]']:.3f}"
              + ("  (packing built in it)" if r["packing built in this run"] else ""),
              flush=True)
        out.append(r)
    if args.json:
        args.json.write_text(json.dumps({"command": "python benchmarks/" + NAME + " " + " ".join(argv or sys.argv[1:]),
                                         "openmm": openmm.__version__, "params": params, "rows": out}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
