"""``python -m riceomm compare``: run the virtual tests for a model and score them against measurements."""

from __future__ import annotations

import json
from pathlib import Path

from ..platforms import PLATFORM_NAMES


def register(sub):
    p = sub.add_parser("compare", help="compare the model with the measurements (z-scores, chi^2/dof, report)",
                       description="Run (or reuse) the virtual lab tests for the chosen model, match them to the "
                                   "paper's measurements (and --file ones) per observable and condition, and "
                                   "write residuals.csv, summary.json, figures and report.md.")
    p.add_argument("--scale", default="quick", choices=["quick", "full"],
                   help="quick: reduced systems (minutes); full: paper size (hours)")
    p.add_argument("--K", type=float, default=100.0, help="bond-angle stiffness [epsilon/rad^2]")
    p.add_argument("--epsilon", type=float, default=1.0, help="LJ well depth [epsilon]")
    p.add_argument("--cutoff", type=float, default=2.5, help="LJ cutoff [sigma]")
    p.add_argument("--effects", default=None, help="JSON file with a list of extra effects ({'type': ..., ...})")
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
    import pandas as pd

    from ..effects import effect_from_dict
    from ..engine import EngineSettings
    from ..measurements import load_measurements, load_paper_measurements
    from ..model.grain import GrainSpec
    from ..physical import calibrate
    from . import compare, summarize
    from .plots import plot_curve_with_range, plot_residual_map, plot_sim_vs_measured
    from .report import write_report
    from .simulate import ModelSpec, simulate_adhesion, simulate_ball_inflection, simulate_modulus, simulate_molding

    extra = json.loads(Path(args.effects).read_text()) if args.effects else []
    for d in extra:
        effect_from_dict(d)  # validates
    model = ModelSpec(K=args.K, epsilon=args.epsilon, cutoff=args.cutoff, extra_effects=extra)
    engine = EngineSettings(platform=args.platform)
    frames = [] if args.no_paper else [load_paper_measurements()]
    frames += [load_measurements(f) for f in args.file]
    if not frames:
        raise ValueError("no measurements: drop --no-paper or give --file")
    meas = pd.concat(frames, ignore_index=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log = print
    scale = calibrate(K=model.K, spec=GrainSpec(), tau_s=args.tau_s, platform=args.platform)
    log(f"physical scale: {scale}")
    seeds = list(range(1, args.seeds + 1))
    targets = set(args.targets.split(","))
    unknown = targets - {"modulus", "ball", "adhesion", "molding"}
    if unknown:
        raise ValueError(f"--targets: unknown {sorted(unknown)}")
    quick = args.scale == "quick"
    rows, ball = [], pd.DataFrame()
    if "modulus" in targets:
        rows += simulate_modulus(model, scale, meas[meas["observable"] == "grain_apparent_modulus"], seeds, out,
                                 engine, log)
    if "ball" in targets:
        ball_rows, ball = simulate_ball_inflection(model, scale, None, seeds, out, engine, log, quick=quick)
        rows += ball_rows
    if "adhesion" in targets:
        cond = meas[meas["observable"] == "grain_adhesion_force"]
        if quick:  # the reference grain shape only
            cond = cond[cond["water_ratio"] == 1.4]
        rows += simulate_adhesion(model, scale, cond, seeds, out, engine, log)
    if "molding" in targets:
        cond = meas[meas["observable"] == "rice_ball_void_fraction"]
        if quick:  # the fast moulding speed only: 0.1 mm/s is 10^6 steps even for 8 grains
            cond = cond[(cond["speed_mm_s"] == 10.0) & (cond["water_ratio"] == 1.4)]
        rows += simulate_molding(model, scale, cond, seeds, out, engine, log, quick=quick)
    if not rows:
        raise ValueError("no simulated observable: check --targets")
    sim = pd.DataFrame(rows)
    sim.to_csv(out / "simulated.csv", index=False)
    res = compare(meas, sim)
    # the calibration anchor is a fit, not a test: kept in the table, left out of the figure of merit
    anchor = (res["observable"] == "grain_apparent_modulus") & (res["water_ratio"] == 1.4)
    res["role"] = ["calibration" if a else "test" for a in anchor]
    summary = summarize(res[res["role"] == "test"])
    figs = {"Simulated vs measured": plot_sim_vs_measured(res, out / "sim_vs_measured.png"),
            "Residual map: void fraction (Table 3 grid)": plot_residual_map(res, "rice_ball_void_fraction",
                                                                            out / "residual_map_void.png")}
    if not ball.empty:
        infl = sim[sim["observable"] == "rice_ball_inflection_strain"]["value"].tolist()
        figs["Rice-ball stress-strain (measured inflection range shaded)"] = plot_curve_with_range(
            ball, (0.2, 0.3), out / "stress_strain_inflection.png", inflections=infl)
    previous = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else None
    report = write_report(out, res, summary, figs, {"model": model.to_dict(), "scale": scale.to_dict(),
                                                    "seeds": seeds, "sim_scale": args.scale}, previous)
    print(res[["observable", "table", "condition", "measured", "sd", "simulated", "sim_sd", "unit", "z", "flag"]]
          .to_string(index=False))
    print(json.dumps({k: v for k, v in summary.items()}, indent=1))
    print(f"wrote {report}")
    return 0
