"""Synthetic measurements from a model with a hidden effect, and the blind test of the diagnosis on them.

``synth`` simulates a truth model (the base model plus one effect at a strength, or none) on the
conditions of the paper's measurements, adds measurement noise like the paper's (its relative sd per
row, scaled by ``sd_scale``, divided by sqrt(n)), and writes ``measurements.csv`` in the documented
format; the truth goes to ``truth.json``, which ``blind`` reads only after the diagnosis is made.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from ..compare.evaluate import evaluate
from ..effects import Model
from ..measurements import load_measurements, load_paper_measurements
from .loop import diagnose

MEASUREMENTS, TRUTH = "measurements.csv", "truth.json"
#: The truth is simulated with seeds 1001..1000+N: its replicate noise is independent of the model's
#: in the diagnosis (seeds 1..N), as a real sample's is; with the same seeds the null would be too easy.
TRUTH_SEED_OFFSET = 1000
CONDITIONS = ["water_ratio", "fill_mass_g", "speed_mm_s", "preload_mN"]


def synth(truth: Model, targets, seeds, out_dir, engine, quick: bool = True, sd_scale: float = 1.0,
          data_seed: int = 1, log=print) -> pd.DataFrame:
    """Write ``measurements.csv`` (the truth model's observables with noise) and ``truth.json`` into ``out_dir``."""
    out = Path(out_dir)
    seeds = [TRUTH_SEED_OFFSET + int(s) for s in seeds]  # independent of the diagnosis' seeds 1..N
    ev = evaluate(truth, load_paper_measurements(), targets, seeds, out / "truth-simulation", engine, quick=quick,
                  log=log)
    r = ev.residuals
    rel_sd = (r["sd"] / r["measured"].abs()).where(r["measured"] != 0, 0.0) * sd_scale
    sd = (rel_sd * r["simulated"].abs()).where(rel_sd * r["simulated"].abs() > 0, r["sd"] * sd_scale)
    n = r["n"].fillna(1).clip(lower=1)
    noise = np.random.default_rng(data_seed).normal(0.0, 1.0, len(r)) * sd / np.sqrt(n)
    rows = pd.DataFrame({"observable": r["observable"], "table": "", **{c: r[c] for c in CONDITIONS},
                         "mean": r["simulated"] + noise, "sd": sd, "n": n.astype(int), "unit": r["unit"],
                         "source": "riceomm synth", "dataset": "synthetic"})
    out.mkdir(parents=True, exist_ok=True)
    rows.to_csv(out / MEASUREMENTS, index=False)
    (out / TRUTH).write_text(json.dumps({"model": truth.to_dict(), "hidden": truth.extra, "targets": list(targets),
                                         "seeds": list(seeds), "sd_scale": sd_scale, "data_seed": data_seed},
                                        indent=1) + "\n")
    return rows


def blind(datasets, candidates, targets, seeds, out_dir, engine, quick: bool = True, log=print, client=None) -> dict:
    """Diagnose each dataset (its measurements only), then score against its truth: effect named, strength
    recovered, misfit before and after; identification accuracy and false-alarm rate over the sets."""
    out = Path(out_dir)
    cases = []
    for k, d in enumerate(datasets):
        d = Path(d)
        meas = load_measurements(d / MEASUREMENTS)
        result = diagnose(Model(), meas, candidates, targets, seeds, out / f"set{k}", engine, quick=quick, log=log,
                          client=client)
        truth = json.loads((d / TRUTH).read_text())  # read only now
        hidden = truth["hidden"][0] if truth["hidden"] else None
        named = result["refit"]["candidate"] if "explains it" in result["verdict"] else None
        kind = "null" if hidden is None else ("in library" if hidden["type"] in candidates else "outside library")
        correct = {"null": not result["alarm"]["alarm"], "in library": named == (hidden or {}).get("type"),
                   "outside library": result["alarm"]["alarm"] and named is None}[kind]
        cases.append({"dataset": str(d), "kind": kind, "hidden": hidden, "verdict": result["verdict"], "named": named,
                      "correct": bool(correct), "alarm": result["alarm"]["alarm"],
                      "strength_true": (hidden or {}).get("strength", 0.0) if hidden else 0.0,
                      "strength_recovered": result.get("refit", {}).get("strength") if named else None,
                      "chi2_per_dof_before": result["alarm"]["chi2_per_dof"],
                      "chi2_per_dof_after": result.get("refit", {}).get("chi2_per_dof_after")})
        log(f"blind set {k} ({kind}): {result['verdict']} -> {'right' if correct else 'WRONG'}")

    def rate(kind, key="correct"):
        sel = [c[key] for c in cases if c["kind"] == kind]
        return (sum(sel) / len(sel)) if sel else None

    summary = {"cases": cases, "identification_accuracy": rate("in library"),
               "false_alarm_rate": (1 - rate("null")) if rate("null") is not None else None,
               "outside_library_flagged": rate("outside library"),
               "candidates": list(candidates), "targets": list(targets), "seeds": list(seeds)}
    out.mkdir(parents=True, exist_ok=True)
    (out / "blind.json").write_text(json.dumps(summary, indent=1, default=float) + "\n")
    return summary
