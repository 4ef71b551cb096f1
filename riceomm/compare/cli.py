"""``python -m riceomm compare``: run the virtual tests for a model and score them against measurements."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pandas as pd

from ..effects.cli import add_model_arguments, model_from_args
from ..engine import EngineSettings
from ..sweeps.runner import TaskRunner, local_client
from ..measurements import load_measurements, load_paper_measurements
from ..platforms import PLATFORM_CHOICES
from .evaluate import TARGET_OBSERVABLES, TARGETS, TASK_TARGETS, evaluate, targets_for
from .plots import plot_curve_with_range, plot_measured_curves, plot_residual_map, plot_sim_vs_measured
from .report import write_report


def register(sub):
    p = sub.add_parser("compare", help="compare the model with the measurements (z-scores, chi^2/dof, report)",
                       description="Run (or reuse) the virtual lab tests for the chosen model, match them to the "
                                   "paper's measurements (and --file ones) per observable and condition, and "
                                   "write residuals.csv, summary.json, figures and report.md.")
    p.add_argument("--scale", default="quick", choices=["quick", "full"],
                   help="quick: reduced systems (minutes); full: paper size (hours)")
    add_model_arguments(p)
    p.add_argument("--seeds", type=int, default=3, help="replicate seeds per stochastic virtual test")
    p.add_argument("--tau-s", type=float, default=0.1, help="physical time of one tau [s]")
    p.add_argument("--file", action="append", default=[], help="extra measurement CSV file(s)")
    p.add_argument("--no-paper", action="store_true", help="use only --file measurements")
    p.add_argument("--out", default="runs/compare", help="output folder")
    p.add_argument("--platform", default="auto", choices=PLATFORM_CHOICES, help="OpenMM platform (default auto)")
    p.add_argument("--workers", type=int, default=None, help=WORKERS_HELP)
    p.add_argument("--targets", default="auto", help=TARGETS_HELP)
    p.set_defaults(func=run)
    return p


WORKERS_HELP = ("Dask LocalCluster workers (single-threaded processes) for the simulations; default: one per "
                "core where a target has runs to distribute; 0: every run in this process on all cores")


def loop_workers(workers, targets=None) -> int:
    """Workers for a loop command: ``workers`` as given, else one per core if any of ``targets`` (None:
    unknown) runs through the sweep engine, else 0 (no cluster to start). One run per core at one
    thread each beat one run at a time on both cores by 1.5 x (benchmarks/loop_speed.py)."""
    if workers is not None:
        if workers < 0:
            raise ValueError(f"--workers {workers}: must be >= 0 (0: in this process)")
        return int(workers)
    if targets is not None and not set(targets) & set(TASK_TARGETS):
        return 0
    return os.cpu_count() or 1


TARGETS_HELP = ("comma-separated virtual tests to run: modulus (grain modulus, Fig. 2), ball (rice-ball inflection "
                "strain), adhesion (Table 2), molding (Tables 3-6), ball_curve (rice-ball stress-strain curve), "
                "grain_curve (single-grain stress-strain curve); 'auto' (default): every test whose observables "
                "the measurements hold")


def parse_targets(text: str, meas: pd.DataFrame | None = None) -> list[str]:
    """``--targets`` as a list; 'auto' needs the measurements ``meas``."""
    if text.strip() == "auto" and meas is not None:
        targets = targets_for(meas)
        if not targets:
            raise ValueError("--targets auto: the measurements hold no observable that a virtual test simulates")
        return targets
    targets = [t for t in text.split(",") if t]
    unknown = sorted(set(targets) - set(TARGETS))
    if unknown or not targets:
        raise ValueError(f"--targets: unknown {unknown or targets}; choose from {', '.join(TARGETS)}")
    if meas is not None:
        have = set(meas["observable"])
        for t in targets:
            if not have & set(TARGET_OBSERVABLES[t]):
                raise ValueError(f"--targets {t}: the measurements hold no {' or '.join(TARGET_OBSERVABLES[t])} "
                                 f"rows to score it against")
    return targets


def load_measurement_frames(files, no_paper: bool) -> pd.DataFrame:
    frames = [] if no_paper else [load_paper_measurements()]
    frames += [load_measurements(f) for f in files]
    if not frames:
        raise ValueError("no measurements: drop --no-paper or give --file")
    return pd.concat(frames, ignore_index=True)


def run(args) -> int:
    if args.targets.strip() != "auto":
        parse_targets(args.targets)  # refused before anything is read
    if args.seeds < 1:
        raise ValueError(f"--seeds {args.seeds}: at least one replicate seed is needed")
    model = model_from_args(args)
    meas = load_measurement_frames(args.file, args.no_paper)
    targets = parse_targets(args.targets, meas)
    workers = loop_workers(args.workers, targets)
    engine = EngineSettings(platform=args.platform, threads=1 if workers else None)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with local_client(workers) as client:
        runner = TaskRunner(out, client=client, workers=0 if client is None else None)
        ev = evaluate(model, meas, targets, list(range(1, args.seeds + 1)), out, engine,
                      quick=args.scale == "quick", tau_s=args.tau_s, runner=runner)
    res, sim, summary, ball, scale = ev.residuals, ev.simulated, ev.summary, ev.ball, ev.scale
    figs = {"Simulated vs measured": plot_sim_vs_measured(res, out / "sim_vs_measured.png"),
            "Measured curves and the model's": plot_measured_curves(res, out / "curves.png"),
            "Residual map: void fraction (Table 3 grid)": plot_residual_map(res, "rice_ball_void_fraction",
                                                                            out / "residual_map_void.png")}
    if not ball.empty:
        infl = sim[sim["observable"] == "rice_ball_inflection_strain"]["value"].tolist()
        figs["Rice-ball stress-strain (measured inflection range shaded)"] = plot_curve_with_range(
            ball, (0.2, 0.3), out / "stress_strain_inflection.png", inflections=infl)
    previous = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else None
    report = write_report(out, res, summary, figs, {"model": model.to_dict(), "model_key": model.key(),
                                                    "effects_simulated_per_target": summary["effects_simulated"],
                                                    "plugins": [str(Path(p).resolve()) for p in args.plugin],
                                                    "scale": scale.to_dict(), "seeds": ev.seeds,
                                                    "sim_scale": args.scale}, previous)
    print(res[["observable", "table", "condition", "measured", "sd", "simulated", "sim_sd", "unit", "z", "flag"]]
          .to_string(index=False))
    print(json.dumps({k: v for k, v in summary.items()}, indent=1))
    print(f"wrote {report}")
    return 0
