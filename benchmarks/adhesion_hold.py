"""How the pull-off test holds its preload: the still plunger (version 2) against the height servo (version 1).

    python benchmarks/adhesion_hold.py [--preload-mn 80] [--seeds 2] [--hold-time 4] [--work runs/adhesion-hold]
        [--json benchmarks/results/adhesion-hold.json] [--placed]

One pull-off test (``riceomm.virtual.adhesion``, the base model, W/R 1.4) per seed and hold mode:
``still`` (the default), ``servo`` (``servo = true``) and ``force`` (``force_hold = true``), each at the
engine's dt 0.001 and at 0.0005 (a feedback that acts per sample acts twice as often). The preload
[mN] goes through the force unit of the base model's physical scale. Per run, over the hold: the
plunger force's mean over the preload and its sd over its mean (dimensionless), the fraction of the
servo's height steps at their 0.01 sigma clip, and the kinetic temperature over the set one in the
hold's first and second half and in the pull; also the pull-off force [mN].
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from riceomm.compare.calibration import calibrate
from riceomm.effects import Model
from riceomm.engine import EngineSettings
from riceomm.virtual.adhesion import adhesion_test

sys.path.insert(0, str(Path(__file__).resolve().parent))
from faithfulness_molding import write_json  # noqa: E402

MODES = {"still": {}, "servo": {"servo": True}, "force": {"force_hold": True}}


def hold_figures(trace: pd.DataFrame, preload: float, set_temperature: float) -> dict:
    """Figures of one run's trace (``trace.csv``; forces [epsilon/sigma], ``preload`` the same unit)."""
    hold = trace[trace["phase"] == "hold"]
    force = hold["plunger_force [epsilon/sigma]"]
    steps = hold["plunger_z [sigma]"].diff().abs().dropna()
    temp = trace["kinetic_temperature [epsilon/k_B]"] / set_temperature
    half = len(hold) // 2
    return {"force_mean_over_preload": float(force.mean() / preload), "force_sd_over_mean": float(force.std() / force.mean()),
            "steps_at_clip": float(np.isclose(steps, 0.01).mean()) if len(steps) else 0.0,
            "T_hold_first_half": float(temp[hold.index[:half]].mean()),
            "T_hold_second_half": float(temp[hold.index[half:]].mean()),
            "T_pull": float(temp[trace["phase"] == "pull"].mean())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preload-mn", type=float, default=80.0)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--hold-time", type=float, default=4.0, help="hold [tau] (the quick test's is 2)")
    ap.add_argument("--work", default="runs/adhesion-hold")
    ap.add_argument("--json", default=None)
    ap.add_argument("--placed", action="store_true",
                    help="each seed places the top grain anew (version 3's default); without it the layout is "
                         "centred, version 2's, which the figures of 2026-12-21 had")
    a = ap.parse_args(argv)
    placement = {} if a.placed else {"placement_offset": 0.0, "placement_angle": 0.0}
    if a.seeds < 1 or a.preload_mn <= 0 or a.hold_time <= 0:
        raise SystemExit("adhesion_hold.py: --seeds >= 1, --preload-mn > 0 and --hold-time > 0 are needed")
    engine = EngineSettings(threads=1)
    scale = calibrate(Model(), engine=engine)
    preload = scale.force_reduced(a.preload_mn * 1e-3)
    rows = []
    for mode, extra in MODES.items():
        for dt in (engine.dt, engine.dt / 2):
            eng = replace(engine, dt=dt)
            for seed in range(1, a.seeds + 1):
                out = Path(a.work) / f"{mode}-dt{dt:g}-s{seed}"
                got = adhesion_test({"preload": preload, "hold_time": a.hold_time, "seed": seed, **placement, **extra},
                                    out, eng, log=lambda *x: None)
                pull = {r["observable"]: r["value"] for r in got}["pull_off_force"]
                figures = hold_figures(pd.read_csv(out / "trace.csv"), preload, eng.temperature)
                rows.append({"hold": mode, "dt [tau]": dt, "seed": seed, **figures,
                             "pull_off [mN]": float(scale.force_N(pull)) * 1e3})
    table = pd.DataFrame(rows)
    with pd.option_context("display.width", 200):
        print(table.round(3).to_string(index=False))
    write_json(a.json, {"command": "python benchmarks/adhesion_hold.py " + " ".join(sys.argv[1:] if argv is None else argv),
                        "preload [mN]": a.preload_mn, "hold_time [tau]": a.hold_time, "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
