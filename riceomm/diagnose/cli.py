"""``python -m riceomm diagnose``: is the model's misfit beyond noise, which candidate effect would
lower it most, and does the refitted model hold on data it was not fitted to?"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
from scipy import stats

from ..compare.cli import load_measurement_frames, parse_targets
from ..compare.evaluate import evaluate
from ..effects import BASE_EFFECTS, available
from ..effects.cli import add_model_arguments, model_from_args
from ..engine import EngineSettings
from ..platforms import PLATFORM_NAMES
from .score import candidate_scores, held_out_check, sensitivity_rows

#: Effects that are never candidates: the base model's own and the packing helper.
NOT_CANDIDATES = set(BASE_EFFECTS) | {"SoftRepulsion"}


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
    p.add_argument("--targets", default="modulus,ball,adhesion,molding", help="compare targets to simulate")
    p.add_argument("--seeds", type=int, default=3, help="replicate seeds (the same for every model)")
    p.add_argument("--scale", default="quick", choices=["quick", "full"])
    p.add_argument("--tau-s", type=float, default=0.1, help="physical time of one tau [s]")
    p.add_argument("--platform", default="CPU", choices=PLATFORM_NAMES)
    p.add_argument("--no-refit", action="store_true", help="rank only")
    p.add_argument("--format", default="text", choices=["text", "json"])
    p.add_argument("--out", default="runs/diagnose", help="output folder")
    p.set_defaults(func=run)
    return p


def _candidates(text: str, model) -> list[str]:
    names = [n for n in available() if n not in NOT_CANDIDATES] if text == "all" else \
        [n.strip() for n in text.split(",") if n.strip()]
    known = available()
    bad = [n for n in names if n not in known]
    if bad or not names:
        raise ValueError(f"--candidates: unknown {bad or names}; known: {', '.join(known)}")
    return names


#: Significance of the alarm's and the ranking's tests (after the Bonferroni correction).
ALPHA = 0.01


def verdict(alarm: dict, ranking, refit, chi2_99: float) -> str:
    """One of: no missing effect is needed; EFFECT explains it (strength s); something outside the
    candidate list remains (which the refitted model still misses)."""
    if not alarm["alarm"]:
        return "no missing effect is needed: the misfit is consistent with noise"
    best = ranking.iloc[0]
    if best["p_value_corrected"] >= ALPHA:
        return "something outside the candidate list remains: no candidate is significant"
    if refit is not None and refit["chi2_per_dof_after"] <= chi2_99:
        return f"{best['candidate']} explains it (strength {refit['strength']:.3g})"
    after = "" if refit is None else f" (chi^2/dof {refit['chi2_per_dof_after']:.3g} after refitting it)"
    return f"something outside the candidate list remains: {best['candidate']} helps but leaves a misfit{after}"


def run(args) -> int:
    targets = parse_targets(args.targets)
    if args.seeds < 1:
        raise ValueError(f"--seeds {args.seeds}: at least one replicate seed is needed")
    if not args.step > 0:
        raise ValueError(f"--step {args.step}: the trial strength must be > 0")
    model = model_from_args(args)
    names = _candidates(args.candidates, model)
    meas = load_measurement_frames(args.file, args.no_paper)
    engine = EngineSettings(platform=args.platform)
    out = Path(args.out)
    seeds = list(range(1, args.seeds + 1))
    quick = args.scale == "quick"
    log = print if args.format == "text" else (lambda *a: None)

    def ev(m, folder):
        return evaluate(m, meas, targets, seeds, out / folder, engine, quick=quick, tau_s=args.tau_s, log=log)

    base = ev(model, "base")
    s0 = base.summary
    lo, hi = s0["chi2_per_dof_99pct_range"]
    alarm = {"chi2_per_dof": s0["chi2_per_dof"], "dof": s0["dof"], "range_99pct_if_model_is_right": [lo, hi],
             "p_value": float(stats.chi2.sf(s0["chi2_per_dof"] * s0["dof"], s0["dof"])) if s0["dof"] else 1.0,
             "alarm": bool(s0["chi2_per_dof"] > hi),
             "null": "chi^2 with dof degrees of freedom (z-scores from compare); not yet calibrated by simulation"}
    moved = {}
    for name in names:
        trial = model.with_effects({"type": name, "strength": args.step})
        moved[name] = ev(trial, f"candidate-{name}").residuals
    ranking = candidate_scores(base.residuals, moved, {n: args.step for n in names})
    result = {"model": {"key": model.key(), **model.to_dict()}, "targets": targets, "seeds": seeds,
              "alarm": alarm, "ranking": ranking.to_dict(orient="records")}
    best = ranking.iloc[0]
    if not args.no_refit and best["LM"] > 0:
        rows = sensitivity_rows(base.residuals, moved[best["candidate"]], args.step)
        fitted = model.with_effects({"type": best["candidate"], "strength": float(best["strength_hat"]) * args.step})
        after = ev(fitted, f"refit-{best['candidate']}")
        result["refit"] = {"candidate": best["candidate"], "strength": float(best["strength_hat"]) * args.step,
                           "model": fitted.to_dict(), "chi2_per_dof_before": s0["chi2_per_dof"],
                           "chi2_per_dof_after": after.summary["chi2_per_dof"],
                           "chi2_per_dof_after_predicted": float(best["chi2_after_predicted"]) / max(1, s0["dof"]),
                           "held_out": held_out_check(rows).to_dict(orient="records")}
    result["verdict"] = verdict(alarm, ranking, result.get("refit"), hi)
    out.mkdir(parents=True, exist_ok=True)
    ranking.to_csv(out / "ranking.csv", index=False)
    (out / "diagnosis.json").write_text(json.dumps(result, indent=1, default=float) + "\n")
    if args.format == "json":
        print(json.dumps(result, indent=1, default=float))
        return 0
    print(f"alarm: chi^2/dof {alarm['chi2_per_dof']:.3g} over {alarm['dof']} (99 % range if the model is right: "
          f"{lo:.2f}-{hi:.2f}) -> {'MISFIT BEYOND NOISE' if alarm['alarm'] else 'within noise'}")
    print(pd.DataFrame(result["ranking"])[["candidate", "LM", "p_value_corrected", "fraction_of_misfit_explained",
                                           "strength_hat", "sign", "moves_most"]].to_string(index=False))
    if "refit" in result:
        r = result["refit"]
        print(f"refit {r['candidate']} at strength {r['strength']:.3g}: chi^2/dof {r['chi2_per_dof_before']:.3g} -> "
              f"{r['chi2_per_dof_after']:.3g} (predicted {r['chi2_per_dof_after_predicted']:.3g})")
        print(pd.DataFrame(r["held_out"]).to_string(index=False))
    print(f"verdict: {result['verdict']}")
    print(f"wrote {out / 'diagnosis.json'} and {out / 'ranking.csv'}")
    return 0
