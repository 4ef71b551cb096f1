"""``python -m riceomm diagnose``: is the model's misfit beyond noise, which candidate effect would
lower it most, and does the refitted model hold on data it was not fitted to?"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from ..compare.cli import TARGETS_HELP, WORKERS_HELP, load_measurement_frames, loop_workers, parse_targets
from ..compare.evaluate import targets_for
from ..measurements import load_measurements
from ..effects.cli import add_model_arguments, model_from_args
from ..engine import EngineSettings
from ..sweeps.runner import local_client
from ..platforms import PLATFORM_CHOICES, PLATFORM_HELP
from ..effects import Model, load_plugins
from .calibrate import calibrate_effects
from .loop import candidate_names, diagnose
from .separate import DEFAULT_PROBE_TARGETS, PROBE_TARGETS
from .synth import TRUTH_SEED_OFFSET, blind, synth

#: The most seeds ``--firm-up`` adds.
MAX_FIRM_UP = 30


def register(sub):
    p = sub.add_parser("diagnose", help="rank candidate effects that would lower the model's misfit, refit the best",
                       description="Evaluate the model on the measurements (the compare targets), raise an alarm "
                                   "when the misfit exceeds its noise, simulate each candidate effect at a trial "
                                   "strength with the same seeds, rank the candidates by a one-sided score test, "
                                   "refit the best one's strength, simulate it and check it on held-out observables.")
    add_model_arguments(p)
    p.add_argument("--file", action="append", default=[], help="measurement CSV file(s)")
    p.add_argument("--no-paper", action="store_true", help="use only --file measurements")
    p.add_argument("--candidates", default="all", help="'all' (every registered effect but the base ones) or NAME,...")
    p.add_argument("--step", type=float, default=1.0, help="trial strength of each candidate (its defaults x step)")
    p.add_argument("--targets", default="auto", help=TARGETS_HELP)
    p.add_argument("--seeds", type=int, default=3, help="replicate seeds (the same for every model)")
    p.add_argument("--firm-up", type=int, default=0, metavar="N", help=FIRM_UP_HELP)
    p.add_argument("--scale", default="quick", choices=["quick", "full"])
    p.add_argument("--tau-s", type=float, default=0.1, help="physical time of one tau [s]")
    p.add_argument("--platform", default="auto", choices=PLATFORM_CHOICES, help=PLATFORM_HELP)
    p.add_argument("--no-refit", action="store_true", help="rank only")
    p.add_argument("--no-drift", action="store_true",
                   help="skip the drift check (K and epsilon refitted per condition group: two more models)")
    p.add_argument("--separate", default=",".join(DEFAULT_PROBE_TARGETS), metavar="TARGETS|none", help=SEPARATE_HELP)
    p.add_argument("--workers", type=int, default=None, help=WORKERS_HELP)
    p.add_argument("--format", default="text", choices=["text", "json"])
    p.add_argument("--out", default="runs/diagnose", help="output folder")
    p.set_defaults(func=run)
    return p


SEPARATE_HELP = ("where candidates are not told apart, simulate each at its fitted strength with these targets' "
                 "virtual tests on the conditions the data lack, to name the test that would separate them "
                 f"(default {','.join(DEFAULT_PROBE_TARGETS)}; also: molding; 'none': skip)")


def run(args) -> int:
    if args.targets.strip() != "auto":
        parse_targets(args.targets)  # refused before anything is read
    if args.seeds < 1:
        raise ValueError(f"--seeds {args.seeds}: at least one replicate seed is needed")
    check_firm_up(args.seeds, args.firm_up)
    if not args.step > 0:
        raise ValueError(f"--step {args.step}: the trial strength must be > 0")
    separate = parse_separate(args.separate)
    model = model_from_args(args)
    names = candidate_names(args.candidates)
    meas = load_measurement_frames(args.file, args.no_paper)
    targets = parse_targets(args.targets, meas)
    out = Path(args.out)
    log = print if args.format == "text" else (lambda *a: None)
    workers = loop_workers(args.workers, targets)
    engine = EngineSettings(platform=args.platform, threads=1 if workers else None)
    with local_client(workers) as client:
        result = diagnose(model, meas, names, targets, list(range(1, args.seeds + 1)), out, engine,
                          quick=args.scale == "quick", tau_s=args.tau_s, step=args.step, refit=not args.no_refit,
                          log=log, client=client, drift=not args.no_drift, separate=separate,
                          firm_up=args.firm_up)
    alarm, ranking = result["alarm"], pd.DataFrame(result["ranking"])
    lo, hi = alarm["range_99pct_if_model_is_right"]
    if args.format == "json":
        print(json.dumps(result, indent=1, default=float))
        return 0
    print(f"alarm: chi^2/dof {alarm['chi2_per_dof']:.3g} over {alarm['dof']} (99 % range if the model is right: "
          f"{lo:.2f}-{hi:.2f}) -> {'MISFIT BEYOND NOISE' if alarm['alarm'] else 'within noise'}")
    for why, n in pd.Series([r["why"] for r in result["not_scored"]], dtype=object).value_counts().items():
        print(f"not scored: {n} measured condition(s): {why} (listed in diagnosis.json)")
    print(ranking[["candidate", "LM", "p_value_corrected", "fraction_of_misfit_explained", "strength_hat",
                   "strength_sd", "strength_detectable_80pct", "strength_plausible", "sign", "moves_most"]].to_string(index=False))
    firm = result.get("firm_up")
    if firm:
        print(f"firm-up ({len(firm['seeds'])} seeds): " + (firm["note"].lstrip("; ") if firm["contenders"] else firm["note"]))
        if firm["scores"]:
            print(pd.DataFrame(firm["scores"]).to_string(index=False))
    if "refit" in result:
        r = result["refit"]
        print(f"refit {r['candidate']} at strength {r['strength']:.3g} +- {r['strength_sd']:.2g}: chi^2/dof "
              f"{r['chi2_per_dof_before']:.3g} -> {r['chi2_per_dof_after']:.3g} "
              f"(predicted {r['chi2_per_dof_after_predicted']:.3g})")
        print(pd.DataFrame(r["held_out"]).to_string(index=False))
    drift = pd.DataFrame(result.get("drift", []))
    if len(drift):
        print("drift check (base parameters refitted per condition group; slope of the fitted shift):")
        print(drift[["parameter", "unit", "variable", "variable_unit", "n_groups", "slope", "slope_sd", "p_value"]]
              .to_string(index=False))
    sep = pd.DataFrame(result.get("separating_tests", []))
    if len(sep):
        print(f"tests that would separate the candidates the data do not tell apart ({result['separating_tests_note']}):")
        print(sep[["candidate_a", "candidate_b", "observable", "condition", "unit", "predicted_a", "predicted_b",
                   "separation_se"]].to_string(index=False))
    print(f"verdict: {result['verdict']}")
    print(f"wrote {out / 'diagnosis.json'} and {out / 'ranking.csv'}")
    return 0


def check_firm_up(seeds: int, firm_up: int) -> None:
    """``--seeds`` and ``--firm-up`` together: 0 to :data:`MAX_FIRM_UP` more seeds, all below the truth's."""
    if not 0 <= firm_up <= MAX_FIRM_UP:
        raise ValueError(f"--firm-up {firm_up}: want 0 (none) to {MAX_FIRM_UP} more seeds")
    if seeds + firm_up >= TRUTH_SEED_OFFSET:
        raise ValueError(f"--seeds {seeds} and --firm-up {firm_up}: seeds from {TRUTH_SEED_OFFSET + 1} on "
                         "are the synthetic truth's")


FIRM_UP_HELP = ("where resampling the seeds leaves the ranking not firm, simulate the base and the candidates "
                "competing for first place at N more seeds and order them on all the seeds (firm_up.csv; "
                "default 0: no firm-up)")


def parse_separate(text: str) -> tuple:
    """``--separate``: 'none' or target names among :data:`~riceomm.diagnose.separate.PROBE_TARGETS`."""
    if text.strip() == "none":
        return ()
    names = tuple(t.strip() for t in text.split(","))
    bad = [repr(t) for t in names if t not in PROBE_TARGETS]
    if bad:
        raise ValueError(f"--separate {text!r}: {', '.join(bad)} not a probe target; "
                         f"give 'none' or some of {', '.join(PROBE_TARGETS)}")
    return names


def _key_table(items, option: str, many: bool = False) -> dict:
    """{NAME: number} of repeated ``option NAME=NUMBER`` (``many``: NAME=NUMBER,NUMBER,... -> a list);
    a malformed item or a NAME given twice is refused with the option named."""
    form = "NAME=NUMBER,NUMBER,..." if many else "NAME=NUMBER"
    out = {}
    for text in items:
        key, eq, val = text.partition("=")
        try:
            if not eq or not key:
                raise ValueError
            vals = [float(v) for v in val.split(",")] if many else float(val)
        except ValueError:
            raise ValueError(f"{option} {text!r} must be {form}") from None
        if key in out:
            raise ValueError(f"{option} {key} is given twice; give each once")
        out[key] = vals
    return out


def register_synth(sub):
    p = sub.add_parser("synth", help="synthetic measurements from the model with a hidden effect (truth kept apart)")
    add_model_arguments(p)
    p.add_argument("--effect", required=True, help="hidden effect NAME, or 'none' for a null set")
    p.add_argument("--strength", type=float, default=1.0, help="its strength (its defaults x strength)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="a parameter of the hidden effect other than its default (repeatable), e.g. n=4")
    p.add_argument("--conditions", action="append", default=[], metavar="COLUMN=V1,V2,...",
                   help="a condition grid over the template (repeatable), e.g. water_ratio=1.2,1.3,1.4,1.5,1.6: "
                        "each measurement with that condition is written at every value (its relative sd kept)")
    p.add_argument("--targets", default="modulus", help="compare targets to simulate")
    p.add_argument("--seeds", type=int, default=3, help="replicate seeds of the truth simulation")
    p.add_argument("--sd-scale", type=float, default=1.0, help="measurement sd as a multiple of the paper's relative sd")
    p.add_argument("--data-seed", type=int, default=1, help="seed of the measurement noise")
    p.add_argument("--specimens", type=int, default=5,
                   help="specimens per curve of a deterministic test (grain_curve); a stochastic curve has one per seed")
    p.add_argument("--scale", default="quick", choices=["quick", "full"])
    p.add_argument("--platform", default="auto", choices=PLATFORM_CHOICES, help=PLATFORM_HELP)
    p.add_argument("--workers", type=int, default=None, help=WORKERS_HELP)
    p.add_argument("--out", required=True, help="folder for measurements.csv and truth.json")
    p.set_defaults(func=run_synth)


def run_synth(args) -> int:
    if args.seeds < 1 or not args.sd_scale >= 0 or args.specimens < 2:
        raise ValueError(f"--seeds {args.seeds} must be >= 1, --sd-scale {args.sd_scale} >= 0 and "
                         f"--specimens {args.specimens} >= 2")
    if "ball_curve" in parse_targets(args.targets) and args.seeds < 2:
        raise ValueError(f"--seeds {args.seeds}: a ball curve's specimens are the truth's packings; use --seeds >= 2")
    model = model_from_args(args)
    params = _key_table(args.param, "--param")
    if params and args.effect == "none":
        raise ValueError(f"--param {args.param[0]}: a null set (--effect none) has no effect parameters")
    if "strength" in params:
        raise ValueError("--param strength=...: the hidden effect's strength is --strength")
    conditions = _key_table(args.conditions, "--conditions", many=True)
    truth = model if args.effect == "none" else \
        model.with_effects({"type": args.effect, "strength": args.strength, **params})
    targets = parse_targets(args.targets)
    workers = loop_workers(args.workers, targets)
    with local_client(workers) as client:
        rows = synth(truth, targets, list(range(1, args.seeds + 1)), Path(args.out),
                     EngineSettings(platform=args.platform, threads=1 if workers else None), quick=args.scale == "quick",
                     sd_scale=args.sd_scale, data_seed=args.data_seed, specimens=args.specimens, client=client,
                     conditions=conditions or None)
    print(f"wrote {len(rows)} synthetic measurements to {Path(args.out) / 'measurements.csv'} (truth: truth.json)")
    return 0


def register_blind(sub):
    p = sub.add_parser("blind", help="run the diagnosis blind on synthetic datasets and score it against their truth")
    p.add_argument("datasets", nargs="+", help="folders written by `synth`")
    p.add_argument("--plugin", action="append", default=[], metavar="FILE.py", help="load a user's effects file")
    p.add_argument("--candidates", default="all")
    p.add_argument("--targets", default="auto", help="as diagnose's; 'auto': per dataset, what it measured")
    p.add_argument("--seeds", type=int, default=1)
    p.add_argument("--firm-up", type=int, default=0, metavar="N", help=FIRM_UP_HELP)
    p.add_argument("--scale", default="quick", choices=["quick", "full"])
    p.add_argument("--platform", default="auto", choices=PLATFORM_CHOICES, help=PLATFORM_HELP)
    p.add_argument("--separate", default=",".join(DEFAULT_PROBE_TARGETS), metavar="TARGETS|none", help=SEPARATE_HELP)
    p.add_argument("--workers", type=int, default=None, help=WORKERS_HELP)
    p.add_argument("--out", required=True)
    p.set_defaults(func=run_blind)


def run_blind(args) -> int:
    separate = parse_separate(args.separate)
    check_firm_up(args.seeds, args.firm_up)
    load_plugins(args.plugin)
    for d in args.datasets:
        if not (Path(d) / "measurements.csv").is_file() or not (Path(d) / "truth.json").is_file():
            raise ValueError(f"{d}: not a synth folder (measurements.csv and truth.json)")
    measured = [load_measurements(Path(d) / "measurements.csv") for d in args.datasets]  # all checked first
    if args.targets.strip() == "auto":
        used = set().union(*(targets_for(m) for m in measured))
    else:
        used = parse_targets(args.targets)
    workers = loop_workers(args.workers, used)
    engine = EngineSettings(platform=args.platform, threads=1 if workers else None)
    with local_client(workers) as client:
        s = blind(args.datasets, candidate_names(args.candidates),
                  args.targets.strip() if args.targets.strip() == "auto" else parse_targets(args.targets),
                  list(range(1, args.seeds + 1)), Path(args.out), engine, quick=args.scale == "quick", client=client,
                  measurements=measured, separate=separate, firm_up=args.firm_up)
    print(pd.DataFrame(s["cases"])[["kind", "hidden", "verdict", "correct"]].to_string(index=False))
    print(f"identification accuracy {s['identification_accuracy']} (named alone: {s['identification_unambiguous']}), "
          f"false-alarm rate {s['false_alarm_rate']}, "
          f"outside-library flagged {s['outside_library_flagged']}; wrote {Path(args.out) / 'blind.json'}")
    return 0


def register_calibrate(sub):
    p = sub.add_parser("calibrate", help="add effects, fit them on training conditions, check on held-out ones",
                       description="Fit the strengths of --effects (and --fit K,epsilon) to the measurements' "
                                   "training conditions through a quadratic surrogate of chi^2 over a seeded Latin "
                                   "hypercube (common random numbers), check the fit on held-out condition groups, "
                                   "and append the versions to OUT/history.csv with the acceptance rule: BIC falls "
                                   "by > 10 and the held-out chi^2/dof by > 20 %.")
    p.add_argument("--file", action="append", default=[], help="measurement CSV file(s)")
    p.add_argument("--no-paper", action="store_true", help="use only --file measurements")
    p.add_argument("--effects", default="", help="effects to add and fit: NAME[,NAME] (none: fit --fit alone)")
    p.add_argument("--fit", default="", metavar="NAME[=LOW:HIGH],...",
                   help="parameters fitted with the strengths: K, epsilon, stress_scale (a factor on the anchored "
                        "stress unit; the anchor row is then scored), or an added effect's parameter EFFECT.PARAM "
                        "(e.g. MoistureHardness.n); =LOW:HIGH sets the fitted box (default: the parameter's "
                        "bounds within 0.1-5 x its default)")
    p.add_argument("--holdout", action="append", default=[], metavar="CONDITION=VALUE",
                   help="hold out the rows with this condition (default: per observable, every third of its condition "
                        "groups in sorted order, the last of two)")
    p.add_argument("--model", default=None, metavar="FILE.json", help="the current model (default: the base model)")
    p.add_argument("--plugin", action="append", default=[], metavar="FILE.py", help="load a user's effects file")
    p.add_argument("--targets", default="auto", help=TARGETS_HELP)
    p.add_argument("--seeds", type=int, default=3, help="replicate seeds (the same for every model)")
    p.add_argument("--scale", default="quick", choices=["quick", "full"])
    p.add_argument("--tau-s", type=float, default=0.1, help="physical time of one tau [s]")
    p.add_argument("--design-seed", type=int, default=0, help="seed of the Latin hypercube")
    p.add_argument("--platform", default="auto", choices=PLATFORM_CHOICES, help=PLATFORM_HELP)
    p.add_argument("--workers", type=int, default=None, help=WORKERS_HELP)
    p.add_argument("--out", required=True, help="output folder (history.csv accumulates across calls)")
    p.set_defaults(func=run_calibrate)


def run_calibrate(args) -> int:
    load_plugins(args.plugin)
    if args.targets.strip() != "auto":
        parse_targets(args.targets)  # refused before anything is read
    if args.seeds < 1:
        raise ValueError(f"--seeds {args.seeds}: at least one replicate seed is needed")
    effects = [e for e in args.effects.split(",") if e]
    fit = [f for f in args.fit.split(",") if f]
    holdout = _key_table(args.holdout, "--holdout")
    base = Model()
    history = Path(args.out) / "history.csv"
    if not args.model and history.exists():  # build on the last accepted version
        h = pd.read_csv(history)
        acc = h[h["accepted"].astype(str) == "True"]
        if len(acc):
            base = Model.from_dict(json.loads(acc.iloc[-1]["model"]), f"{history} (version {acc.iloc[-1]['version']})")
            print(f"building on the last accepted version: {acc.iloc[-1]['version']} ({base})")
    if args.model:
        try:
            base = Model.from_dict(json.loads(Path(args.model).read_text()), f"--model {args.model}")
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"--model {args.model}: {exc}") from None
    meas = load_measurement_frames(args.file, args.no_paper)
    targets = parse_targets(args.targets, meas)
    workers = loop_workers(args.workers, targets)
    engine = EngineSettings(platform=args.platform, threads=1 if workers else None)
    with local_client(workers) as client:
        r = calibrate_effects(base, meas, effects, targets, list(range(1, args.seeds + 1)), Path(args.out), engine,
                              fit_base=fit, holdout=holdout or None, quick=args.scale == "quick", tau_s=args.tau_s,
                              design_seed=args.design_seed, client=client)
    for p in r["parameters"]:
        print(f"{p['name']} = {p['value']:.4g} +- {p['sd']:.2g} [{p['unit']}]")
    hist = pd.DataFrame(r["history"])
    print(hist[["version", "effects", "k", "chi2_per_dof_train", "chi2_per_dof_held_out", "AIC", "BIC", "accepted",
                "decision"]].to_string(index=False))
    print(f"held out: {', '.join(r['held_out_groups']) or 'none'}; surrogate: {r['surrogate']}")
    print(f"wrote {Path(args.out) / 'calibration.json'}, history.csv and history.png")
    return 0
