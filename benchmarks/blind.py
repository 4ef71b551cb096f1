"""The diagnosis loop blind, on synthetic data sets with hidden effects drawn at random.

    python benchmarks/blind.py [--effects MoistureHardness,CapillaryBridge,LoadHistoryAdhesion]
        [--outside tests/plugins/wet_stiffening.py:WetStiffening] [--nulls 1] [--strengths 0.5,2.0]
        [--targets modulus,grain_curve,adhesion] [--seeds 2] [--draw-seed 2026] [--workers N]
        [--sets-per-effect 1] [--only NAME,...] [--firm-up 0]
        [--work runs/blind] [--results benchmarks/results/blind-DATE]

Per in-library effect ``--sets-per-effect`` data sets (each strength drawn uniformly from --strengths
with --draw-seed), as many times ``--nulls`` null sets, and one set per --outside plugin effect (not
among the candidates); each is
written by ``synth`` (truth kept apart), diagnosed blind by ``blind`` with every library effect as a
candidate, then scored against its truth. Writes ``blind.json`` (every case: effect named vs truth,
strength recovered vs true, chi^2/dof before and after; identification accuracy, false-alarm rate,
outside-library flag rate; the command and the wall time) and ``blind.png`` to --results (the data
sets and runs stay in --work; rerun to reuse them).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from riceomm.bench.core import cpu_model
from riceomm.compare.cli import loop_workers
from riceomm.diagnose.loop import candidate_names
from riceomm.diagnose.synth import blind, score_case, summarize_cases, synth
from riceomm.effects import Model, load_plugins
from riceomm.engine import EngineSettings
from riceomm.sweeps.runner import local_client


def plot(summary: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = summary["cases"]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    labels = [f"{c['kind']}\n{(c['hidden'] or {}).get('type', 'none')}" for c in cases]
    x = np.arange(len(cases))
    before = [c["chi2_per_dof_before"] for c in cases]
    after = [c["chi2_per_dof_after"] if c["chi2_per_dof_after"] is not None else np.nan for c in cases]
    a.bar(x - 0.2, before, 0.4, label="base model")
    a.bar(x + 0.2, after, 0.4, label="the best candidate refitted")
    a.set_yscale("log")
    a.set_xticks(x, labels, fontsize=7)
    a.set_ylabel("chi^2 / dof [1]")
    for k, c in enumerate(cases):
        a.text(k, max(before[k], 1e-3) * 1.3, "right" if c["correct"] else "WRONG", ha="center", fontsize=7)
    a.axhline(1, color="grey", lw=0.8)
    a.legend(fontsize=7)
    a.set_title("misfit before and after, verdict vs truth", fontsize=9)
    named = [c for c in cases if c["strength_recovered"] is not None]
    if named:
        b.errorbar([c["strength_true"] for c in named], [c["strength_recovered"] for c in named],
                   yerr=[c["strength_sd"] or 0 for c in named], fmt="o")
        for c in named:
            b.annotate(c["named"], (c["strength_true"], c["strength_recovered"]), fontsize=7)
        top = max(max(c["strength_true"] for c in named), max(c["strength_recovered"] for c in named)) * 1.15
        b.plot([0, top], [0, top], color="grey", lw=0.8)
    b.set_xlabel("true strength [x defaults]")
    b.set_ylabel("recovered strength [x defaults]")
    b.set_title("strength recovered (+- its sd)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--effects", default="MoistureHardness,CapillaryBridge,LoadHistoryAdhesion")
    ap.add_argument("--outside", action="append", default=None, metavar="FILE.py:EFFECT",
                    help="an outside-library effect (repeatable; 'none': no such set)")
    ap.add_argument("--nulls", type=int, default=1)
    ap.add_argument("--sets-per-effect", type=int, default=1,
                    help="data sets per library effect (each its own drawn strength) and per null")
    ap.add_argument("--strengths", default="0.5,2.0", help="range of the drawn strengths [x defaults]")
    ap.add_argument("--targets", default="modulus,grain_curve,adhesion")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--draw-seed", type=int, default=2026)
    ap.add_argument("--workers", type=int, default=None, help="default: one per core; 0: in this process")
    ap.add_argument("--only", default=None, metavar="NAME,...",
                    help="diagnose only these sets (names as in --work/data, e.g. out-StarchGlue,null-0); each "
                         "keeps the strength and data seed it has in the whole benchmark")
    ap.add_argument("--rescore", action="store_true",
                    help="score the sets already diagnosed in --work (an interrupted run) without simulating")
    ap.add_argument("--firm-up", type=int, default=0, metavar="N",
                    help="each diagnosis' --firm-up (N more seeds for the contenders where the ranking is not firm)")
    ap.add_argument("--work", default="runs/blind", help="data sets, diagnoses and runs (reused on a rerun)")
    ap.add_argument("--results", default=f"benchmarks/results/blind-{time.strftime('%Y-%m-%d')}",
                    help="stem of the .json and .png written")
    a = ap.parse_args()
    t0 = time.perf_counter()
    outside = a.outside if a.outside is not None else ["tests/plugins/wet_stiffening.py:WetStiffening"]
    outside = [o for o in outside if o != "none"]  # --outside none: no outside-library set
    load_plugins([o.split(":")[0] for o in outside])
    if a.sets_per_effect < 1 or a.nulls < 0 or a.firm_up < 0:
        raise ValueError(f"--sets-per-effect {a.sets_per_effect} must be >= 1, --nulls {a.nulls} >= 0 and "
                         f"--firm-up {a.firm_up} >= 0")
    lo, hi = (float(v) for v in a.strengths.split(","))
    rng = np.random.default_rng(a.draw_seed)
    targets = a.targets.split(",")
    seeds = list(range(1, a.seeds + 1))
    out = Path(a.work)
    workers = loop_workers(a.workers)
    engine = EngineSettings(threads=1 if workers else None)
    truths = [(f"in-{e}", Model().with_effects({"type": e, "strength": round(float(rng.uniform(lo, hi)), 3)}))
              for e in a.effects.split(",")]
    truths += [(f"null-{k}", Model()) for k in range(a.nulls)]
    truths += [(f"out-{o.split(':')[1]}", Model().with_effects({"type": o.split(":")[1], "strength": 1.0}))
               for o in outside]
    # further sets per library effect and nulls after the first ones, so the first sets keep their seeds
    for k in range(1, a.sets_per_effect):
        truths += [(f"in-{e}-{k}", Model().with_effects({"type": e, "strength": round(float(rng.uniform(lo, hi)), 3)}))
                   for e in a.effects.split(",")]
        truths += [(f"null-{a.nulls + (k - 1) * a.nulls + j}", Model()) for j in range(a.nulls)]
    seeded = [(name, truth, 100 + k) for k, (name, truth) in enumerate(truths)]
    if a.only:
        keep = a.only.split(",")
        unknown = sorted(set(keep) - {n for n, _, _ in seeded})
        if unknown:
            raise ValueError(f"--only: no set named {', '.join(unknown)}; the sets: {', '.join(n for n, _, _ in seeded)}")
        seeded = [x for x in seeded if x[0] in keep]
    outside_names = {o.split(":")[1] for o in outside}
    candidates = [c for c in candidate_names("all") if c not in outside_names]  # the library only
    with local_client(0 if a.rescore else workers) as client:
        datasets = []
        for name, truth, data_seed in seeded:
            d = out / "data" / name
            if not (d / "truth.json").is_file():
                synth(truth, targets, seeds, d, engine, data_seed=data_seed, log=lambda *x: None, client=client)
            datasets.append(d)
            print(f"data set {name}: {time.perf_counter() - t0:.0f} s", flush=True)
        if a.rescore:
            done = [(d, out / "diagnoses" / f"set{k}" / "diagnosis.json") for k, d in enumerate(datasets)]
            cases = [score_case(d, json.loads(f.read_text()), candidates) for d, f in done if f.is_file()]
            s = summarize_cases(cases, candidates, "auto", seeds)
            s["sets_not_diagnosed"] = [str(d) for d, f in done if not f.is_file()]
        else:
            s = blind(datasets, candidates, "auto", seeds, out / "diagnoses", engine, client=client, firm_up=a.firm_up)
    s["command"] = "python " + " ".join(sys.argv)
    s["wall_s"] = time.perf_counter() - t0
    s["machine"] = f"{cpu_model()}, {os.cpu_count()} cores, platform auto, {workers} worker(s)"
    res = Path(a.results)
    res.parent.mkdir(parents=True, exist_ok=True)
    res.with_suffix(".json").write_text(json.dumps(s, indent=1, default=float) + "\n")
    plot(s, res.with_suffix(".png"))
    for c in s["cases"]:
        print(f"{c['kind']:16s} {str((c['hidden'] or {}).get('type')):20s} true {c['strength_true']:.3g} -> "
              f"{c['verdict']} [{'right' if c['correct'] else 'WRONG'}]")
    print(f"identification {s['identification_accuracy']} (alone, no alternative beside it: "
          f"{s['identification_unambiguous']}), false alarms {s['false_alarm_rate']}, "
          f"outside flagged {s['outside_library_flagged']}; {s['wall_s']:.0f} s; wrote {res}.json and .png")


if __name__ == "__main__":
    try:
        main()
    except ValueError as exc:  # a bad name or value: the message, no traceback
        raise SystemExit(f"benchmarks/blind.py: error: {exc}") from None
