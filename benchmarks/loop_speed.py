"""Wall time of the loop on the paper's measurements at quick scale: a diagnosis of the six library
candidates, then a calibration with the effect it names (issue 11's targets: 30 and 60 minutes on
2 cores). Each command runs as a user runs it, from a fresh folder (no simulation reused).

    python benchmarks/loop_speed.py [--targets modulus,ball,adhesion] [--seeds 3] [--firm-up 0] [--workers 0]
        [--effects auto] [--commands diagnose,calibrate] [--work runs/loop-speed] [--results benchmarks/results/loop-speed-DATE.json]

Prints and writes, per command: wall time [min], simulations run (the catalog's rows), their summed
run time [core-min] and per kind, the share of CPU time the hypervisor stole meanwhile
(``steal_fraction`` [1], /proc/stat: a virtual machine's timing is an idle one only near 0), the
CPU model and core count. The results file is written after each command. ``--effects auto``: calibrate the
effect the diagnosis ranked first; ``--effects none``: skip the calibration.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sqlite3
import subprocess
import sys
import time
from datetime import date
from pathlib import Path

from riceomm.bench.core import cpu_model, cpu_ticks, steal_fraction
from riceomm.compare.cli import parse_targets
from riceomm.effects import available


def catalog_stats(folder: Path) -> dict:
    """Runs, summed run time [core-min] and per kind, over every catalog under ``folder``."""
    runs, total, kinds = 0, 0.0, {}
    for cat in folder.rglob("catalog.sqlite"):
        with sqlite3.connect(cat) as c:
            for kind, start, end in c.execute("select kind, started_at, finished_at from runs where status = 'done'"):
                runs += 1
                wall = (end - start) / 60 if start and end else 0.0
                total += wall
                k = kinds.setdefault(kind, {"runs": 0, "core_min": 0.0})
                k["runs"] += 1
                k["core_min"] += wall
    return {"simulations": runs, "core_min": round(total, 2),
            "per_kind": {k: {"runs": v["runs"], "core_min": round(v["core_min"], 2)} for k, v in kinds.items()}}


def timed(cmd: list[str], folder: Path, log: Path) -> dict:
    if folder.exists():
        shutil.rmtree(folder)
    t0, ticks0 = time.time(), cpu_ticks()
    with open(log, "w") as f:
        rc = subprocess.call(cmd, stdout=f, stderr=subprocess.STDOUT)
    wall = (time.time() - t0) / 60
    steal = steal_fraction(ticks0, cpu_ticks())
    out = {"command": " ".join(cmd), "exit": rc, "wall_min": round(wall, 2), "steal_fraction": steal,
           **catalog_stats(folder)}
    print(f"{out['wall_min']:.1f} min, {out['simulations']} simulations ({out['core_min']:.1f} core-min), "
          f"CPU time stolen by the hypervisor {steal if steal is not None else 'unknown'}, exit {rc}: "
          f"{out['command']}", flush=True)
    return out


def write_results(path, result: dict) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(result, indent=1) + "\n")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--targets", default="modulus,ball,adhesion")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--firm-up", type=int, default=0, metavar="N",
                   help="the diagnosis' --firm-up (more seeds for the contenders where the ranking is not firm)")
    p.add_argument("--workers", type=int, default=0)
    p.add_argument("--effects", default="auto", help="calibrate these (NAME[,NAME]), 'auto' (the diagnosis' first) or 'none'")
    p.add_argument("--commands", default="diagnose,calibrate",
                   help="which to time: diagnose, calibrate or both (calibrate alone needs --effects NAME)")
    p.add_argument("--work", default="runs/loop-speed")
    p.add_argument("--results", default=f"benchmarks/results/loop-speed-{date.today()}.json")
    a = p.parse_args(argv)
    if a.seeds < 2:
        sys.exit("loop_speed.py: --seeds must be >= 2 (the ball target needs replicates)")
    try:  # refused before the first simulation, not after the 20-minute diagnosis
        parse_targets(a.targets)
        if a.effects not in ("auto", "none"):
            unknown = [e for e in a.effects.split(",") if e.strip() not in available()]
            if unknown:
                raise ValueError(f"--effects: unknown {unknown}; known: {', '.join(available())}")
        commands = [c.strip() for c in a.commands.split(",") if c.strip()]
        if not commands or set(commands) - {"diagnose", "calibrate"}:
            raise ValueError(f"--commands {a.commands!r}: give diagnose, calibrate or both")
        if "diagnose" not in commands and a.effects in ("auto", "none"):
            raise ValueError(f"--commands calibrate alone needs --effects NAME[,NAME] (not {a.effects!r})")
        if a.workers < 0:
            raise ValueError(f"--workers {a.workers}: must be >= 0")
        if a.firm_up < 0:
            raise ValueError(f"--firm-up {a.firm_up}: must be >= 0")
    except ValueError as exc:
        sys.exit(f"loop_speed.py: error: {exc}")
    work = Path(a.work)
    work.mkdir(parents=True, exist_ok=True)
    py = [sys.executable, "-m", "riceomm"]
    common = ["--targets", a.targets, "--seeds", str(a.seeds), "--workers", str(a.workers)]
    result = {"cpu": cpu_model(), "cores": os.cpu_count(), "targets": a.targets, "seeds": a.seeds,
              "date": str(date.today()), "benchmark": " ".join([Path(sys.argv[0]).as_posix(), *(argv or sys.argv[1:])])}
    d = {"exit": 0}
    if "diagnose" in commands:
        d = timed([*py, "diagnose", *common, "--firm-up", str(a.firm_up), "--format", "json", "--out",
                   str(work / "diagnose")], work / "diagnose", work / "diagnose.log")
        result["diagnose"] = d
    diag = work / "diagnose" / "diagnosis.json"
    if "diagnose" in commands and diag.exists():
        j = json.loads(diag.read_text())
        d["verdict"] = j["verdict"]
        d["first"] = j["ranking"][0]["candidate"] if j["ranking"] else None
        if "firm_up" in j:
            d["firm_up"] = j["firm_up"]
    if "diagnose" in commands:
        write_results(a.results, result)
    effects = a.effects
    if effects == "auto":
        effects = d.get("first") or "none"
    if effects != "none" and "calibrate" in commands:
        c = timed([*py, "calibrate", *common, "--effects", effects, "--out", str(work / "calibrate")],
                  work / "calibrate", work / "calibrate.log")
        hist = work / "calibrate" / "history.csv"
        if hist.exists():
            c["history"] = hist.read_text()
        result["calibrate"] = c
    write_results(a.results, result)
    print("written", a.results)
    return 0 if d["exit"] == 0 and result.get("calibrate", {"exit": 0})["exit"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
