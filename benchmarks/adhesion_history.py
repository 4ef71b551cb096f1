"""What LoadHistoryAdhesion stores and what the pull-off test reads of it, per preload.

    python benchmarks/adhesion_history.py [--strength 1] [--preloads 40,80,120,160] [--seed 1]
        [--water-ratio 1.4] [--json benchmarks/results/adhesion-history-DATE.json]

For each preload [mN] one pull-off test (``riceomm.virtual.adhesion``, its defaults, the stress unit
of the base model calibrated as the loop does) of the base model with LoadHistoryAdhesion at
``--strength``, and of the base model alone: the effect's carried-overlap state h [sigma] on the top
grain at the end of the hold (sum, beads with h > 0, largest), the contact pairs and the plunger's
force then, and the pull-off force [epsilon/sigma and N] with the base model's subtracted. If the
pull-off rose with the stored cohesion, the two ratios across preloads would agree. The state is
read by wrapping the effect's update in this script (the test itself is untouched).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from datetime import date
from pathlib import Path

import numpy as np
import pandas as pd

from riceomm.compare.calibration import calibrate
from riceomm.effects import Model
from riceomm.effects.history_adhesion import LoadHistoryAdhesion
from riceomm.engine import EngineSettings
from riceomm.model.grain import GrainSpec
from riceomm.virtual.adhesion import PARAMS, adhesion_test

RECORDS: list[tuple[float, np.ndarray]] = []
_update = LoadHistoryAdhesion.update


def _recording_update(self, context, assembly):
    _update(self, context, assembly)
    RECORDS.append((context.getState().getTime()._value, self.state["h"].copy()))


def one_test(model: Model, preload_reduced: float, seed: int, water_ratio: float, engine) -> dict:
    RECORDS.clear()
    with tempfile.TemporaryDirectory() as d:
        rows = adhesion_test({"preload": preload_reduced, "seed": seed, "water_ratio": water_ratio}, d, engine,
                             log=lambda *a: None, model=model)
        trace = pd.read_csv(Path(d) / "trace.csv")
        n = json.loads((Path(d) / "result.json").read_text())["n_beads_total"] // 5
    out = {r["observable"]: r["value"] for r in rows}
    # the trace's clock starts after the relaxation; the Context's (1 tau = 1 ps) before it
    hold_end = trace.loc[trace["phase"] == "hold", "time [tau]"].max() + PARAMS["relax_time"].default
    states = [h for t, h in RECORDS if t <= hold_end + 1e-9]
    if states:
        top = states[-1][4 * n:5 * n]
        out.update({"top_sum_h [sigma]": float(top.sum()), "top_beads_h_positive": int((top > 0).sum()),
                    "top_max_h [sigma]": float(top.max())})
    return out


def one_row(mN: float, scale, lha: Model, a, engine) -> dict:
    """The base model's and ``lha``'s pull-off tests at preload ``mN`` [mN], as one row."""
    pre = float(scale.force_reduced(mN * 1e-3))
    base = one_test(Model(), pre, a.seed, a.water_ratio, engine)["pull_off_force"]
    r = one_test(lha, pre, a.seed, a.water_ratio, engine)
    row = {"preload [mN]": mN, "preload [epsilon/sigma]": pre, "plunger_force_hold [epsilon/sigma]": r["preload_force"],
           "contact_pairs_preload": r["contact_pairs_preload"],
           **{k: r[k] for k in ("top_sum_h [sigma]", "top_beads_h_positive", "top_max_h [sigma]") if k in r},
           "pull_off_base [epsilon/sigma]": base, "pull_off [epsilon/sigma]": r["pull_off_force"],
           "pull_off_above_base [epsilon/sigma]": r["pull_off_force"] - base,
           "pull_off [N]": float(scale.force_N(r["pull_off_force"]))}
    print(json.dumps(row), flush=True)
    return row


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--strength", type=float, default=1.0)
    p.add_argument("--preloads", default="40,80,120,160", help="mN")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--water-ratio", type=float, default=1.4)
    p.add_argument("--json", default=f"benchmarks/results/adhesion-history-{date.today()}.json")
    a = p.parse_args(argv)
    try:
        preloads = [float(x) for x in a.preloads.split(",") if x.strip()]
    except ValueError:
        sys.exit(f"adhesion_history.py: --preloads {a.preloads!r}: comma-separated numbers [mN] expected")
    if not preloads or min(preloads) <= 0 or not a.strength > 0:
        sys.exit("adhesion_history.py: --preloads must be positive and --strength > 0")
    try:
        GrainSpec(water_ratio=a.water_ratio)
    except ValueError as exc:
        sys.exit(f"adhesion_history.py: --water-ratio: {exc}")
    engine = EngineSettings(threads=1)
    scale = calibrate(Model(), engine=engine)
    lha = Model(effects=[{"type": "LoadHistoryAdhesion", "strength": a.strength}])
    LoadHistoryAdhesion.update = _recording_update
    try:
        rows = [one_row(mN, scale, lha, a, engine) for mN in preloads]
    finally:
        LoadHistoryAdhesion.update = _update
    first = rows[0]
    for row in rows:
        row["sum_h_ratio"] = row.get("top_sum_h [sigma]", np.nan) / first.get("top_sum_h [sigma]", np.nan)
        row["pull_off_above_base_ratio"] = row["pull_off_above_base [epsilon/sigma]"] / first["pull_off_above_base [epsilon/sigma]"]
    out = {"command": " ".join(["python", "benchmarks/adhesion_history.py", *(argv or sys.argv[1:])]),
           "strength": a.strength, "seed": a.seed, "water_ratio": a.water_ratio, "rows": rows,
           "paper_table2_ratio_W/R1.4": "pull-off 1 : 1.43 : 1.71 at 40 / 80 / 120 mN"}
    Path(a.json).parent.mkdir(parents=True, exist_ok=True)
    Path(a.json).write_text(json.dumps(out, indent=1) + "\n")
    print("sum h ratio", [round(r["sum_h_ratio"], 2) for r in rows], "pull-off above base ratio",
          [round(r["pull_off_above_base_ratio"], 2) for r in rows], "->", a.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
