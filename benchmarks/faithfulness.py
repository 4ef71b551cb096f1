"""Is the quick rice-ball test faithful? Its curve against the full-size one, in the noise the loop assumes.

    python benchmarks/faithfulness.py --full /work/paper-runs/sim2-dt0.004/epsilon1 [--seeds 3]
        [--json benchmarks/results/faithfulness-ball.json]

The loop's ``ball`` and ``ball_curve`` targets run at quick scale: 8 grains, compression at 0.2 /tau
(40 x the paper's 0.005 /tau), dt 0.001. The full setting is the paper's: 27 grains at 0.005 /tau
(here the Simulation 2 runs at epsilon = 1, K = 100, dt 0.004, made by ``sweep sim2``). Both use
the base model. Per engineering strain (0.05 ... 0.35) the script reports the mean stress [kPa] (the anchored
unit) and its seed sd for each setting, z = (quick - full) / se (se from both seed spreads: the noise
the loop assumes for a ball curve), the kinetic temperature relative to the set one, and the
inflection strain of the mean curves. |z| < 2 at a strain: the quick test predicts the full one
there within the loop's noise.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from riceomm.analysis.curves import cubic_fit_inflection
from riceomm.compare.calibration import calibrate
from riceomm.compare.simulate import ball_compression, ball_runs
from riceomm.effects import Model
from riceomm.engine import EngineSettings
from riceomm.sweeps.runner import TaskRunner

STRAINS = (0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35)  # engineering; the quick test ends at 0.39
STRESS = "stress_zz [epsilon/sigma^3]"
TEMP = "kinetic_temperature [epsilon/k_B]"


def at_strains(frames: list[pd.DataFrame], column: str) -> np.ndarray:
    """(runs, strains) of ``column`` interpolated at :data:`STRAINS`."""
    return np.array([np.interp(STRAINS, f["strain"], f[column]) for f in frames])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", required=True, help="folder of full-size runs (seed*/frames.csv) of the base model")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--json", default=None)
    ap.add_argument("--quick-rate", type=float, default=None,
                    help="compression rate [1/tau] of the quick runs (default: the loop's, 0.2)")
    a = ap.parse_args()
    if a.quick_rate is not None and not a.quick_rate > 0:
        raise SystemExit(f"--quick-rate {a.quick_rate}: the compression rate must be > 0 [1/tau]")
    t0 = time.perf_counter()
    engine = EngineSettings(platform="CPU", threads=1)
    model = Model()
    scale = calibrate(model, engine=engine)
    full_dirs = sorted(Path(a.full).glob("*/frames.csv"))
    if not full_dirs:
        raise SystemExit(f"{a.full}: no */frames.csv")
    full = [pd.read_csv(f) for f in full_dirs]
    full_t = [json.loads((f.parent / "run.json").read_text())["config"]["engine"]["temperature"] for f in full_dirs]
    tmp = Path(tempfile.mkdtemp(prefix="riceomm-faithful-"))
    seeds = list(range(1, a.seeds + 1))
    comp = ball_compression(True)
    if a.quick_rate:
        comp = replace(comp, compression_rate=a.quick_rate,
                       total_steps=int(round(comp.max_strain / (a.quick_rate * 0.001))) + 1,
                       output_interval=max(1, int(round(0.01 / (a.quick_rate * 0.001)))))
    quick = ball_runs(model, 1.4, seeds, tmp, engine, True, TaskRunner(tmp, workers=0, log=lambda *x: None), comp)
    out = {"command": "python benchmarks/faithfulness.py --full " + a.full
                      + (f" --quick-rate {a.quick_rate:g}" if a.quick_rate else ""), "strains": list(STRAINS),
           "quick": {"grains": 8, "rate [1/tau]": comp.compression_rate, "dt [tau]": 0.001,
                     "seeds": seeds},
           "full": {"grains": 27, "rate [1/tau]": float(full[0]["compression_rate [1/tau]"].iloc[0]),
                    "dt [tau]": json.loads((full_dirs[0].parent / "run.json").read_text())["config"]["engine"]["dt"],
                    "runs": [str(f.parent) for f in full_dirs]}, "rows": []}
    q, f = scale.stress_kPa(at_strains(quick, STRESS)), scale.stress_kPa(at_strains(full, STRESS))
    tq = at_strains(quick, TEMP) / engine.temperature
    tf = at_strains(full, TEMP) / np.array(full_t)[:, None]
    for k, e in enumerate(STRAINS):
        se = np.sqrt(q[:, k].var(ddof=1) / len(q) + f[:, k].var(ddof=1) / len(f))
        out["rows"].append({"strain": e, "quick_stress [kPa]": float(q[:, k].mean()),
                            "quick_sd [kPa]": float(q[:, k].std(ddof=1)), "full_stress [kPa]": float(f[:, k].mean()),
                            "full_sd [kPa]": float(f[:, k].std(ddof=1)),
                            "z": float((q[:, k].mean() - f[:, k].mean()) / se),
                            "quick_T/T_set": float(tq[:, k].mean()), "full_T/T_set": float(tf[:, k].mean())})
    for name, frames in (("quick", quick), ("full", full)):
        grid = np.linspace(0.0, 0.39, 40)
        mean = np.mean([np.interp(grid, fr["strain"], scale.stress_kPa(fr[STRESS])) for fr in frames], axis=0)
        ip = cubic_fit_inflection(grid, mean)
        out[name]["inflection_strain_of_mean_curve"] = None if ip is None else float(ip[0])
    out["wall_s"] = time.perf_counter() - t0
    print(pd.DataFrame(out["rows"]).round(3).to_string(index=False))
    print(f"inflection strain (mean curve, to strain 0.39): quick {out['quick']['inflection_strain_of_mean_curve']}, "
          f"full {out['full']['inflection_strain_of_mean_curve']}; {out['wall_s']:.0f} s")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
