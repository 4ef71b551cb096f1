"""``python -m riceomm compare``: run the virtual tests for a model and score them against measurements."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from ..effects.cli import add_model_arguments, model_from_args
from ..engine import EngineSettings
from ..measurements import load_measurements, load_paper_measurements
from ..platforms import PLATFORM_NAMES
from . import compare, summarize
from .calibration import calibrate
from .plots import plot_curve_with_range, plot_residual_map, plot_sim_vs_measured
from .report import write_report
from .simulate import simulate_adhesion, simulate_ball_inflection, simulate_modulus, simulate_molding

TARGETS = ("modulus", "ball", "adhesion", "molding")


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
    p.add_argument("--platform", default="CPU", choices=PLATFORM_NAMES, help="OpenMM platform")
    p.add_argument("--targets", default="modulus,ball,adhesion,molding",
                   help="comma-separated virtual tests to run: modulus (grain modulus, Fig. 2), ball (rice-ball "
                        "inflection strain), adhesion (Table 2), molding (Tables 3-6)")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    targets = [t for t in args.targets.split(",") if t]
    unknown = sorted(set(targets) - set(TARGETS))
    if unknown or not targets:
        raise ValueError(f"--targets: unknown {unknown or targets}; choose from {', '.join(TARGETS)}")
    if args.seeds < 1:
        raise ValueError(f"--seeds {args.seeds}: at least one replicate seed is needed")
    model = model_from_args(args)
    engine = EngineSettings(platform=args.platform)
    frames = [] if args.no_paper else [load_paper_measurements()]
    frames += [load_measurements(f) for f in args.file]
    if not frames:
        raise ValueError("no measurements: drop --no-paper or give --file")
    meas = pd.concat(frames, ignore_index=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log = print
    scale = calibrate(model, tau_s=args.tau_s, engine=engine)
    log(f"model {model} (key {model.key()}); physical scale: {scale}")
    seeds = list(range(1, args.seeds + 1))
    quick = args.scale == "quick"
    rows, ball, simulated = [], pd.DataFrame(), {"calibration": model.names()}
    if "modulus" in targets:
        got, simulated["modulus"] = simulate_modulus(model, scale, meas[meas["observable"] == "grain_apparent_modulus"],
                                                     seeds, out, engine, log)
        rows += got
    if "ball" in targets:
        got, ball, simulated["ball"] = simulate_ball_inflection(model, scale, None, seeds, out, engine, log, quick=quick)
        rows += got
    if "adhesion" in targets:
        cond = meas[meas["observable"] == "grain_adhesion_force"]
        if quick:  # the reference grain shape only
            cond = cond[cond["water_ratio"] == 1.4]
        got, simulated["adhesion"] = simulate_adhesion(model, scale, cond, seeds, out, engine, log)
        rows += got
    if "molding" in targets:
        cond = meas[meas["observable"] == "rice_ball_void_fraction"]
        if quick:  # the fast moulding speed only: 0.1 mm/s is 10^6 steps even for 8 grains
            cond = cond[(cond["speed_mm_s"] == 10.0) & (cond["water_ratio"] == 1.4)]
        got, simulated["molding"] = simulate_molding(model, scale, cond, seeds, out, engine, log, quick=quick)
        rows += got
    mismatch = {t: names for t, names in simulated.items() if names != model.names()}
    if mismatch:  # every target must have simulated the whole model
        raise RuntimeError(f"targets simulated other effects than the model's {model.names()}: {mismatch}")
    if not rows:
        raise ValueError("no simulated observable: check --targets")
    sim = pd.DataFrame(rows)
    sim.to_csv(out / "simulated.csv", index=False)
    dropped = sim[sim["dropped"].notna()] if "dropped" in sim else sim.iloc[:0]
    for _, d in dropped.iterrows():
        log(f"dropped replicate: {d['observable']} seed {d['seed']}: {d['dropped']}")
    sim = sim[sim["dropped"].isna()].drop(columns="dropped") if "dropped" in sim else sim
    res = compare(meas, sim)
    # the calibration anchor is a fit, not a test: kept in the table, left out of the figure of merit
    anchor = (res["observable"] == "grain_apparent_modulus") & (res["water_ratio"] == 1.4)
    res["role"] = ["calibration" if a else "test" for a in anchor]
    summary = summarize(res[res["role"] == "test"])
    summary["model"] = {"key": model.key(), **model.to_dict()}
    summary["effects_simulated"] = simulated
    summary["dropped_replicates"] = [{"observable": d["observable"], "seed": int(d["seed"]), "why": d["dropped"]}
                                     for _, d in dropped.iterrows()]
    figs = {"Simulated vs measured": plot_sim_vs_measured(res, out / "sim_vs_measured.png"),
            "Residual map: void fraction (Table 3 grid)": plot_residual_map(res, "rice_ball_void_fraction",
                                                                            out / "residual_map_void.png")}
    if not ball.empty:
        infl = sim[sim["observable"] == "rice_ball_inflection_strain"]["value"].tolist()
        figs["Rice-ball stress-strain (measured inflection range shaded)"] = plot_curve_with_range(
            ball, (0.2, 0.3), out / "stress_strain_inflection.png", inflections=infl)
    previous = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else None
    report = write_report(out, res, summary, figs, {"model": model.to_dict(), "model_key": model.key(),
                                                    "effects_simulated_per_target": simulated,
                                                    "plugins": [str(Path(p).resolve()) for p in args.plugin],
                                                    "scale": scale.to_dict(), "seeds": seeds,
                                                    "sim_scale": args.scale}, previous)
    print(res[["observable", "table", "condition", "measured", "sd", "simulated", "sim_sd", "unit", "z", "flag"]]
          .to_string(index=False))
    print(json.dumps({k: v for k, v in summary.items()}, indent=1))
    print(f"wrote {report}")
    return 0
