"""False-alarm rate of the diagnosis alarm on null data: the model is the truth, only noise differs.

    python benchmarks/false_alarm.py [--targets modulus,ball] [--sets 200] [--seeds 3] [--json OUT]

The truth (the base model) is simulated once with seeds 1001..1000+N (as `synth` does), the model in
the diagnosis once with seeds 1..N (common to every set); each null set draws new measurement noise
like `synth` (the paper's relative sd, sd_scale 1) around the truth. Per set the alarm is raised by
the simulated null (riceomm/diagnose/why.py) and, for comparison, by the textbook chi^2 (dof = rows)
at alpha = 0.01. Prints both rates with their binomial standard errors.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from riceomm.compare.core import compare
from riceomm.compare.evaluate import evaluate
from riceomm.diagnose.synth import CONDITIONS, TRUTH_SEED_OFFSET
from riceomm.diagnose.why import alarm_from_null
from riceomm.effects import Model
from riceomm.engine import EngineSettings
from riceomm.measurements import load_paper_measurements


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", default="modulus,ball")
    ap.add_argument("--sets", type=int, default=200)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    targets = a.targets.split(",")
    t0 = time.perf_counter()
    tmp = Path(tempfile.mkdtemp(prefix="riceomm-false-alarm-"))
    eng = EngineSettings(platform="CPU")
    meas0 = load_paper_measurements()
    seeds = list(range(1, a.seeds + 1))
    truth = evaluate(Model(), meas0, targets, [TRUTH_SEED_OFFSET + s for s in seeds], tmp / "truth", eng,
                     log=lambda *x: None)
    model = evaluate(Model(), meas0, targets, seeds, tmp / "model", eng, log=lambda *x: None)
    r = truth.residuals
    rel_sd = (r["sd"] / r["measured"].abs()).where(r["measured"] != 0, 0.0)
    sd = (rel_sd * r["simulated"].abs()).where(rel_sd * r["simulated"].abs() > 0, r["sd"])
    n = r["n"].fillna(1).clip(lower=1)
    sim = model.simulated
    alarms_sim, alarms_text = [], []
    for k in range(a.sets):
        noise = np.random.default_rng(k + 1).normal(0.0, 1.0, len(r)) * sd / np.sqrt(n)
        meas = pd.DataFrame({"observable": r["observable"], "table": 1, **{c: r[c] for c in CONDITIONS},
                             "mean": r["simulated"] + noise, "sd": sd, "n": n, "unit": r["unit"],
                             "statistic": "mean", "decimals": np.nan})
        res = compare(meas, sim)
        anchor = (res["observable"] == "grain_apparent_modulus") & (res["water_ratio"] == 1.4)
        res["role"] = np.where(anchor, "calibration", "test")
        al = alarm_from_null(res, 0.01, draws=2000, seed=k)
        alarms_sim.append(al["alarm"])
        alarms_text.append(bool(stats.chi2.sf(al["chi2"], al["dof"]) < 0.01))
    out = {"targets": targets, "sets": a.sets, "seeds": seeds, "alpha": 0.01,
           "false_alarm_rate_simulated_null": float(np.mean(alarms_sim)),
           "false_alarm_rate_textbook_chi2": float(np.mean(alarms_text)),
           "binomial_se": float(np.sqrt(0.01 * 0.99 / a.sets)), "rows": int(al["dof"]),
           "wall_s": time.perf_counter() - t0}
    print(json.dumps(out, indent=1))
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
