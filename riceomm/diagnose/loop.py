"""The diagnosis as a function: alarm, ranking of candidates, refit of the best, held-out check, verdict."""

from __future__ import annotations

from pathlib import Path

from scipy import stats

from ..compare.evaluate import evaluate
from ..sweeps.runner import TaskRunner
from ..effects import BASE_EFFECTS, Model, available
from .score import candidate_scores, held_out_check, sensitivity_rows
from .why import alarm_from_null, plot_residuals, residual_trends

#: Effects that are never candidates: the base model's own and the packing helper.
NOT_CANDIDATES = set(BASE_EFFECTS) | {"SoftRepulsion"}
#: Significance of the alarm's and the ranking's tests (after the Bonferroni correction).
ALPHA = 0.01


def candidate_names(text: str = "all") -> list[str]:
    """'all' (every registered effect but the base ones) or a comma-separated list, checked."""
    known = available()
    names = [n for n in known if n not in NOT_CANDIDATES] if text == "all" else \
        [n.strip() for n in text.split(",") if n.strip()]
    bad = [n for n in names if n not in known]
    if bad or not names:
        raise ValueError(f"--candidates: unknown {bad or names}; known: {', '.join(known)}")
    return names


def verdict(alarm: dict, ranking, refit, chi2_99: float) -> str:
    """One of: no missing effect is needed; EFFECT explains it (strength s); something outside the
    candidate list remains (which the refitted model still misses)."""
    if not alarm["alarm"]:
        return "no missing effect is needed: the misfit is consistent with noise"
    best = ranking.iloc[0]
    if best["p_value_corrected"] >= ALPHA:
        return "something outside the candidate list remains: no candidate is significant"
    if refit is not None and not refit.get("misfit_remains", refit["chi2_per_dof_after"] > chi2_99):
        return f"{best['candidate']} explains it (strength {refit['strength']:.3g})"
    after = "" if refit is None else f" (chi^2/dof {refit['chi2_per_dof_after']:.3g} after refitting it)"
    where = ""
    if refit is not None and refit.get("remaining"):
        where = "; it is carried by " + ", ".join(f"{r['observable']} at {r['condition']} (z {r['z']:+.1f})"
                                                  for r in refit["remaining"][:6])
    return (f"something outside the candidate list remains: {best['candidate']} helps but leaves a misfit"
            f"{after}{where}")


def diagnose(model: Model, meas, candidates, targets, seeds, out_dir, engine, quick: bool = True,
             tau_s: float = 0.1, step: float = 1.0, refit: bool = True, log=print, client=None) -> dict:
    """Run the diagnosis of ``model`` on the measurements ``meas`` into ``out_dir``; returns the result dict
    (alarm, ranking, refit, verdict), JSON-able. Simulations go through the sweep engine: on the Dask
    ``client`` (in parallel) or in this process, each model's runs in the catalog of its folder."""
    out = Path(out_dir)

    def ev(m, folder):
        runner = TaskRunner(out / folder, client=client, workers=0 if client is None else None, log=log)
        return evaluate(m, meas, targets, seeds, out / folder, engine, quick=quick, tau_s=tau_s, log=log,
                        runner=runner)

    base = ev(model, "base")
    s0 = base.summary
    lo, hi = s0["chi2_per_dof_99pct_range"]
    sim_null = alarm_from_null(base.residuals, ALPHA)
    alarm = {"chi2_per_dof": s0["chi2_per_dof"], "dof": s0["dof"], "range_99pct_if_model_is_right": [lo, hi],
             "p_value_textbook": float(stats.chi2.sf(s0["chi2_per_dof"] * s0["dof"], s0["dof"])) if s0["dof"] else 1.0,
             "p_value": sim_null["p_value_simulated"], "alarm": sim_null["alarm"], "simulated_null": sim_null,
             "null": "simulated (the model as the truth, its measurement and replicate noise drawn; "
                     "riceomm/diagnose/why.py); the textbook chi^2 range is kept for reference"}
    out.mkdir(parents=True, exist_ok=True)
    base.residuals.to_csv(out / "residuals.csv", index=False)
    trends = residual_trends(base.residuals)
    trends.to_csv(out / "why.csv", index=False)
    plot_residuals(base.residuals, out / "why.png")
    moved = {}
    for name in candidates:
        moved[name] = ev(model.with_effects({"type": name, "strength": step}), f"candidate-{name}").residuals
    ranking = candidate_scores(base.residuals, moved, {n: step for n in candidates})
    result = {"model": {"key": model.key(), **model.to_dict()}, "targets": list(targets), "seeds": list(seeds),
              "alarm": alarm, "ranking": ranking.to_dict(orient="records"),
              "trends": trends.to_dict(orient="records")}
    best = ranking.iloc[0]
    if refit and best["LM"] > 0:
        rows = sensitivity_rows(base.residuals, moved[best["candidate"]], step)
        fitted = model.with_effects({"type": best["candidate"], "strength": float(best["strength_hat"]) * step})
        after = ev(fitted, f"refit-{best['candidate']}")
        result["refit"] = {"candidate": best["candidate"], "strength": float(best["strength_hat"]) * step,
                           "model": fitted.to_dict(), "chi2_per_dof_before": s0["chi2_per_dof"],
                           "chi2_per_dof_after": after.summary["chi2_per_dof"],
                           "chi2_per_dof_after_predicted": float(best["chi2_after_predicted"]) / max(1, s0["dof"]),
                           "held_out": held_out_check(rows).to_dict(orient="records")}
        left = after.residuals[(after.residuals["role"] == "test") & (after.residuals["z"].abs() > 2)]
        result["refit"]["remaining"] = left[["observable", "condition", "z"]].to_dict(orient="records")
        after_null = alarm_from_null(after.residuals, ALPHA)
        result["refit"]["p_value_after_simulated"] = after_null["p_value_simulated"]
        result["refit"]["misfit_remains"] = after_null["alarm"]
    result["verdict"] = verdict(alarm, ranking, result.get("refit"), hi)
    return result
