"""The diagnosis as a function: alarm, ranking of candidates, refit of the best, held-out check, verdict."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from ..compare.batch import ModelBatches, prefetch
from ..compare.evaluate import TARGET_OBSERVABLES, evaluate, quick_rows, targets_for
from ..measurements import load_paper_measurements
from ..sweeps.runner import TaskRunner
from ..effects import BASE_EFFECTS, Model, available
from .power import detectable_with_seeds
from .score import candidate_scores, held_out_check, sensitivity_rows
from .separate import (DEFAULT_PROBE_TARGETS, EXTRA_PRELOADS_MN, PROBE_MIN_SPEED_MM_S,
                       describe as describe_separation, probe_measurements, separation)
from .shapes import PREFIX as SHAPE, describe, misfit_shapes, shape_scores
from .firmup import comparable_lm, contenders, firm_up_note, firm_up_scores, leading, more_seeds, reorder
from .stability import ranking_stability, stability_note
from .why import (alarm_from_null, max_score_null, min_p_null, null_draws, null_strength_sd, parameter_drift,
                  plot_residuals, residual_trends, scored_rows)

#: Effects that are never candidates: the base model's own and the packing helper.
NOT_CANDIDATES = set(BASE_EFFECTS) | {"SoftRepulsion"}
#: Significance of the alarm's and the ranking's tests (after correction).
ALPHA = 0.01
#: Below this joint p (and above ALPHA) the verdict names the misfit's clearest shape as a hint.
HINT_P = 0.1
#: Draws of the simulated null.
NULL_DRAWS = 4000
#: Secant steps of the refit beyond the linearised strength (each one more simulated model; it stops when
#: a step moves the strength by less than a quarter of its sd).
REFIT_STEPS = 2
#: Relative step of K and epsilon for the drift check.
DRIFT_STEP = 0.1
#: A significant candidate whose chi^2 drop (LM) is within this of the best one's is not told apart
#: from it by these data (a likelihood ratio of e^2 ~ 7.4): the verdict names it beside the best.
TOLD_APART_CHI2 = 4.0
#: The rest of the data confirm the refitted effect where, fitted without an observable that carries
#: misfit (its chi^2 beyond the 99 % point), the effect lowers that observable's chi^2 by at least this.
CONFIRMS_CHI2 = 4.0


#: Prefix of the base parameters' directions among the null's vectors.
BASE = "base: "


def base_shifts(base: pd.DataFrame, shifted: dict, steps: dict, units: dict, values: dict, null: dict,
                noise=None) -> pd.DataFrame:
    """A recalibration instead of an effect: each base parameter (K, epsilon) moved alone, scored as a
    candidate is but two-sided (a parameter may be off either way), from the drift check's models.
    One row per parameter: the shift [its unit] the data ask for (linearised) and its sd, the refitted
    value, LM = g^2 / H (the chi^2 drop it gives), and its p-value against the largest LM over the
    base parameters in the simulated null (``null`` holds their vectors under :data:`BASE` + name).
    ``shifted`` {parameter: residuals of the model with it moved by ``steps`` [unit]}."""
    lm_null = max_score_null(null, [BASE + p for p in shifted], two_sided=True)
    rows = []
    for par, res in shifted.items():
        j = sensitivity_rows(base, res, steps[par], noise)
        g, h = float((j["J"] * j["r"]).sum()), float((j["J"] ** 2).sum())
        chi2_0 = float((j["r"] ** 2).sum())
        lm = g * g / h if h > 0 else 0.0
        shift = -g / h if h > 0 else 0.0
        rows.append({"parameter": par, "unit": units[par], "value": float(values[par]), "shift": shift,
                     "shift_sd": float(1 / np.sqrt(h)) if h > 0 else float("inf"),
                     "refitted": float(values[par]) + shift, "LM": lm,
                     "fraction_of_misfit_explained": lm / chi2_0 if chi2_0 > 0 else 0.0,
                     "p_value_corrected": float((1 + np.sum(lm_null >= lm)) / (1 + len(lm_null)))})
    cols = ["parameter", "unit", "value", "shift", "shift_sd", "refitted", "LM", "fraction_of_misfit_explained",
            "p_value_corrected"]
    return pd.DataFrame(rows, columns=cols).sort_values("LM", ascending=False, ignore_index=True)


#: A base parameter's linearised shift is trusted up to this fraction of its value (and the refitted
#: value must stay > 0): beyond it the drift check's one step says nothing.
BASE_SHIFT_MAX = 0.5


def _recalibration_note(base: list[dict] | None, best_lm: float) -> str:
    """The verdict's clause where a base parameter moved alone (significant, within :data:`BASE_SHIFT_MAX`
    of its value, still > 0) removes about as much of the misfit as the best candidate (LM within
    :data:`TOLD_APART_CHI2` of it, or more): that is to be checked first."""
    for b in base or []:
        if b["p_value_corrected"] >= ALPHA or b["LM"] < best_lm - TOLD_APART_CHI2 or b["refitted"] <= 0:
            continue  # not significant, not as good, or unphysical (K and epsilon are > 0)
        share = f"{100 * b['fraction_of_misfit_explained']:.0f} % of the misfit (linearised)"
        if abs(b["shift"]) <= BASE_SHIFT_MAX * abs(b["value"]):
            return (f"; a recalibration fits about as well: {b['parameter']} = {b['refitted']:.3g} +- "
                    f"{b['shift_sd']:.2g} {b['unit']} instead of {b['value']:.3g} removes {share}; fit it "
                    f"(calibrate --fit {b['parameter']}) before reading the misfit as missing physics")
        return (f"; moving {b['parameter']} alone would remove {share}, but by "
                f"{100 * b['shift'] / b['value']:+.0f} %, beyond what the drift check's 10 % step can vouch for: "
                f"a clue to the kind of physics (calibrate --fit {b['parameter']} simulates it)")
    return ""


def alternatives(ranking: pd.DataFrame) -> list[dict]:
    """Candidates other than the best that are significant (corrected p < :data:`ALPHA`) and explain
    the misfit about as well (LM within :data:`TOLD_APART_CHI2` of the best's): the data cannot tell
    them from the best. One dict per candidate: its name, delta_LM (how much less of the chi^2 it
    explains) and strength_hat."""
    if len(ranking) < 2:
        return []
    best = ranking.iloc[0]
    out = []
    for _, r in ranking.iloc[1:].iterrows():
        d = comparable_lm(best) - comparable_lm(r)  # after a firm-up: the contenders' LMs on all its seeds
        if r["p_value_corrected"] < ALPHA and d <= TOLD_APART_CHI2:
            out.append({"candidate": r["candidate"], "delta_LM": d, "strength_hat": float(r["strength_hat"])})
    return out


def corroboration(held_out: list[dict]) -> str:
    """The verdict's clause on the leave-one-observable-out check (``held_out`` records of
    :func:`~riceomm.diagnose.score.held_out_check`): whether an observable carrying misfit is predicted
    by the effect fitted on the others (confirmed out of sample), or the evidence rests on one alone."""
    carry = [h for h in held_out if h["chi2_before"] > stats.chi2.ppf(0.99, max(1, int(h["n_rows"])))]
    if not carry:
        return ""
    confirmed = [h for h in carry if h["chi2_before"] - h["chi2_after"] >= CONFIRMS_CHI2]
    if confirmed:
        h = max(confirmed, key=lambda h: h["chi2_before"] - h["chi2_after"])
        return (f"; confirmed out of sample: fitted without {h['held_out']} (strength "
                f"{h['strength_fitted_without_it']:.3g}), it predicts it (chi^2 {h['chi2_before']:.3g} -> "
                f"{h['chi2_after']:.3g})")
    if len(carry) == 1:
        return (f"; the evidence rests on {carry[0]['held_out']} alone: no other observable confirms the "
                f"mechanism (fitted without it, the strength is {carry[0]['strength_fitted_without_it']:.3g})")
    return ("; not confirmed out of sample: fitted without any one of " + ", ".join(h["held_out"] for h in carry)
            + ", it does not predict that one")


def raw_sensitivity(base, moved, step: float) -> np.ndarray:
    """(rows,) change of each test row's simulated mean per unit strength [row unit], in the order of
    the base's test rows (NaN where the moved model lacks the row)."""
    r = scored_rows(base)
    m = dict(zip(moved["row"], moved["simulated"]))
    return np.array([(m.get(k, np.nan) - y) / step for k, y in zip(r["row"], r["simulated"])])


def candidate_names(text: str = "all") -> list[str]:
    """'all' (every registered effect but the base ones) or a comma-separated list, checked."""
    known = available()
    names = [n for n in known if n not in NOT_CANDIDATES] if text == "all" else \
        [n.strip() for n in text.split(",") if n.strip()]
    bad = [n for n in names if n not in known]
    if bad or not names:
        raise ValueError(f"--candidates: unknown {bad or names}; known: {', '.join(known)}")
    return names


def _plausible_range(name: str):
    """The class's stated ``plausible_strength`` of effect ``name`` (None: not stated)."""
    return getattr(available().get(name), "plausible_strength", None)


def plausibility(name: str, strength: float, sd: float) -> tuple[float, str]:
    """(upper plausible strength or NaN, "yes" / "no" / "not stated") of candidate ``name`` at the implied
    ``strength`` +- 2 ``sd`` (its class's ``plausible_strength``; strengths are >= 0)."""
    rng = _plausible_range(name)
    if rng is None:
        return float("nan"), "not stated"
    lo, hi = rng
    inside = strength - 2 * sd <= hi and strength + 2 * sd >= lo
    return float(hi), "yes" if inside else "no"


def _implausible_note(name: str, strength: float, sd: float) -> str:
    """The verdict's caution where the ranking's rule (:func:`plausibility`, 2 sd of slack) says "no"."""
    if plausibility(name, strength, sd)[1] != "no":
        return ""
    lo, hi = _plausible_range(name)
    return (f"; caution: strength {strength:.3g} +- {sd:.2g} lies outside the {lo:g}-{hi:g} its author holds "
            f"physical (2 sd included), so read {name} as a stand-in with the right signature, not as the mechanism")


def _finite(x) -> float:
    """``x`` as a float, 0 where it is missing or not finite (an sd not known: no slack)."""
    try:
        x = float(x)
    except (TypeError, ValueError):
        return 0.0
    return x if np.isfinite(x) else 0.0


def verdict(alarm: dict, ranking, refit, chi2_99: float, base: list[dict] | None = None,
            separating: pd.DataFrame | None = None, firmness: str | None = None) -> str:
    """One of: no missing effect is needed; EFFECT explains it (strength s); something outside the
    candidate list remains (which the refitted model still misses). ``base``: the base parameters'
    shifts (:func:`base_shifts` records): where one explains the misfit about as well as the best
    candidate, the verdict says so. ``separating``: the probes that would tell the best from the
    candidates it is not told apart from (:func:`riceomm.diagnose.separate.separation`). ``firmness``: the
    clause on how firm the order is (default: the seeds' resampling, :func:`stability_note`; after a
    firm-up, :func:`~riceomm.diagnose.firmup.firm_up_note`)."""
    firm = stability_note(ranking) if firmness is None else firmness
    if not alarm["alarm"]:
        power = ""
        if "strength_detectable_80pct" in ranking and len(ranking):
            d = ranking.sort_values("strength_detectable_80pct")
            more = d.get("strength_detectable_80pct_4x_seeds", pd.Series(np.nan, index=d.index))
            least = d.get("strength_detectable_80pct_measurement_limited", pd.Series(np.nan, index=d.index))
            power = " (these data would show, with 80 % power: " + ", ".join(
                f"{n} above strength {v:.3g}" + (f" ({v4:.3g} with 4x the seeds, {vi:.3g} with any number)"
                                                  if np.isfinite(v4) and np.isfinite(vi) else "")
                for n, v, v4, vi in zip(d["candidate"], d["strength_detectable_80pct"], more, least)
                if np.isfinite(v)) + "; weaker ones can hide)"
        hint = ""
        if alarm.get("p_value", 1.0) < HINT_P and alarm.get("best_shape"):  # below the alarm, worth a look
            hint = (f"; a hint below the alarm (p = {alarm['p_value']:.2g}, alarm at {ALPHA}): "
                    f"{alarm['best_shape']}")
        return "no missing effect is needed: the misfit is consistent with noise" + hint + power
    best = leading(ranking)
    recal = _recalibration_note(base, float(best["LM"]) if "LM" in ranking else 0.0)
    if best["p_value_corrected"] >= ALPHA:
        shape = f"; the misfit's clearest shape: {alarm['best_shape']}" if alarm.get("best_shape") else ""
        return "something outside the candidate list remains: no candidate is significant" + shape + recal
    if refit is not None and not refit.get("misfit_remains", refit["chi2_per_dof_after"] > chi2_99):
        alt = alternatives(ranking) if "LM" in ranking else []
        also = ("; these data do not tell it apart from " + ", ".join(
            f"{a['candidate']} (chi^2 drop {a['delta_LM']:.2g} less, strength {a['strength_hat']:.3g})" for a in alt)
            + ": a test that separates them is needed before naming the mechanism"
            + describe_separation(separating)) if alt else ""
        return (f"{best['candidate']} explains it (strength {refit['strength']:.3g})"
                + _implausible_note(best["candidate"], refit["strength"], _finite(refit.get("strength_sd")))
                + corroboration(refit.get("held_out", [])) + also + firm + recal)
    after = "" if refit is None else f" (chi^2/dof {refit['chi2_per_dof_after']:.3g} after refitting it)"
    where = ""
    if refit is not None and refit.get("remaining"):
        where = "; it is carried by " + ", ".join(f"{r['observable']} at {r['condition']} (z {r['z']:+.1f})"
                                                  for r in refit["remaining"][:6])
    caution = "" if refit is None else _implausible_note(best["candidate"], refit["strength"],
                                                         _finite(refit.get("strength_sd")))
    return (f"something outside the candidate list remains: {best['candidate']} helps but leaves a misfit"
            f"{after}{where}{caution}{firm}{recal}")


def secant_refit(strength: float, sd: float, inflation: float, base_residuals, noise, evaluate_at,
                 steps: int = REFIT_STEPS) -> dict:
    """Up to ``steps`` secant (Gauss-Newton) steps from the linearised ``strength`` (sd ``sd``), each from
    the chord between the base model (``base_residuals``, its ``noise`` model) and the model at the
    current strength. A step is kept only where the simulated model's chi^2/dof falls below the best
    so far; the first that does not ends the search at the best strength (a secant step is no line
    search: on a saturating or turning response it overshoots). A step of less than a quarter of the
    sd, or to 0, ends it too. ``evaluate_at(strength, k)`` -> (model, evaluation) of the k-th model
    tried (an :class:`~riceomm.compare.evaluate.Evaluation`-like object: ``residuals``, ``summary``).
    Returns strength, strength_sd (``inflation`` x the chord's 1/sqrt(H)), model, evaluation, path and
    path_chi2_per_dof (every strength tried), step_not_taken (the strength of the step refused, or None)."""
    model, after = evaluate_at(strength, 0)
    path, chi2, refused = [float(strength)], [float(after.summary["chi2_per_dof"])], None
    best = chi2[0]
    for _ in range(steps):
        sec = sensitivity_rows(base_residuals, after.residuals, strength, noise)
        r_now = sec["r"] + strength * sec["J"]  # whitened residual at the strength
        h = float((sec["J"] ** 2).sum())
        new = max(0.0, strength - float((sec["J"] * r_now).sum()) / h) if h > 0 else strength
        if abs(new - strength) < 0.25 * sd or new == 0.0:
            break
        m_new, e_new = evaluate_at(new, len(path))
        path.append(float(new))
        chi2.append(float(e_new.summary["chi2_per_dof"]))
        if not chi2[-1] < best:  # no better: the step is not taken
            refused = float(new)
            break
        strength, sd, model, after, best = new, inflation * float(1 / np.sqrt(h)), m_new, e_new, chi2[-1]
    return {"strength": float(strength), "strength_sd": float(sd), "model": model, "evaluation": after,
            "path": path, "path_chi2_per_dof": chi2, "step_not_taken": refused}


def diagnose(model: Model, meas, candidates, targets, seeds, out_dir, engine, quick: bool = True,
             tau_s: float = 0.1, step: float = 1.0, refit: bool = True, log=print, client=None,
             drift: bool = True, sim_dir=None, separate=DEFAULT_PROBE_TARGETS, firm_up: int = 0) -> dict:
    """Run the diagnosis of ``model`` on the measurements ``meas`` into ``out_dir``; returns the result dict
    (alarm, ranking, drift, refit, verdict), JSON-able. Simulations go through the sweep engine: on the Dask
    ``client`` (in parallel) or in this process, each model's runs in the catalog of its folder.
    ``drift``: also simulate the model with K and epsilon each raised by :data:`DRIFT_STEP` (relative) and
    refit them per condition group (``drift.csv``, ``drift_groups.csv``).
    ``sim_dir``: the simulations' folder and catalog (default ``out_dir/simulations``): runs are keyed
    by model, condition and seed, so diagnoses that share it (``blind``'s data sets) share their runs.
    ``separate``: targets (of :data:`~riceomm.diagnose.separate.PROBE_TARGETS`; empty: none) whose
    virtual tests probe, where candidates are not told apart, each at its fitted strength on the
    conditions the data lack (:mod:`riceomm.diagnose.separate`), to name the test that separates them.
    ``firm_up``: where the seeds' resampling leaves the ranking not firm, simulate the base and the
    candidates competing for first place at this many more seeds and order those by their scores on
    all the seeds (:mod:`riceomm.diagnose.firmup`; ``firm_up.csv``); 0: no firm-up."""
    out = Path(out_dir)
    sims = Path(sim_dir) if sim_dir is not None else out / "simulations"
    runner = TaskRunner(sims, client=client, workers=0 if client is None else None, log=log)
    batches = ModelBatches(meas, targets, seeds, sims, engine, runner, quick, tau_s, log)

    def ev(m, folder, on=None):
        """Evaluate model ``m`` into ``out/folder``; ``on``: (seeds, their ModelBatches), default the first round's."""
        run_seeds, run_batches = on or (seeds, batches)
        run_batches.run([m])  # its targets as one batch, unless it went in an earlier one
        e = evaluate(m, meas, targets, run_seeds, sims, engine, quick=quick, tau_s=tau_s, log=log, runner=runner)
        (out / folder).mkdir(parents=True, exist_ok=True)
        e.residuals.to_csv(out / folder / "residuals.csv", index=False)
        e.simulated.to_csv(out / folder / "simulated.csv", index=False)
        return e

    drifted = {p: model.replace(**{p: getattr(model, p) * (1 + DRIFT_STEP)}) for p in ("K", "epsilon")} if drift else {}
    stepped = {name: model.with_effects({"type": name, "strength": step}) for name in candidates}
    # every model of the first round as one batch of the sweep engine (no worker idle between models)
    batches.run([model, *drifted.values(), *stepped.values()])
    base = ev(model, "base")
    s0 = base.summary
    lo, hi = s0["chi2_per_dof_99pct_range"]
    out.mkdir(parents=True, exist_ok=True)
    base.residuals.to_csv(out / "residuals.csv", index=False)
    trends = residual_trends(base.residuals)
    trends.to_csv(out / "why.csv", index=False)
    plot_residuals(base.residuals, out / "why.png")
    base_units = {"K": "epsilon/rad^2", "epsilon": "epsilon"}
    shifted, base_steps = {}, {}
    if drift:
        shifted = {p: ev(m, f"drift-{p}").residuals for p, m in drifted.items()}
        base_steps = {p: getattr(model, p) * DRIFT_STEP for p in shifted}
        groups, drifts = parameter_drift(base.residuals, shifted, base_steps, base_units, base.noise)
        groups.to_csv(out / "drift_groups.csv", index=False)
        drifts.to_csv(out / "drift.csv", index=False)
    moved, moved_sim, vanishing = {}, {}, {}
    for name in candidates:
        e = ev(stepped[name], f"candidate-{name}")
        moved[name], moved_sim[name] = e.residuals, e.simulated
        if e.summary.get("vanishing_effects"):  # its runs there are the base's (the same runs)
            vanishing[name] = e.summary["vanishing_effects"]
    ranking = candidate_scores(base.residuals, moved, {n: step for n in candidates}, base.noise)
    # how firm the order is: the LMs under a resampling of the seeds (riceomm/diagnose/stability.py)
    ranking = ranking.merge(ranking_stability(base.residuals, base.simulated, moved_sim, step, base.noise),
                            on="candidate", how="left")
    shapes = misfit_shapes(base.residuals)
    vectors = {n: raw_sensitivity(base.residuals, m, step) for n, m in moved.items()}
    null = null_draws(base.residuals, NULL_DRAWS, 0, base.noise,
                      {**vectors, **{SHAPE + k: v["vector"] for k, v in shapes.items()},
                       **{BASE + p: raw_sensitivity(base.residuals, m, base_steps[p]) for p, m in shifted.items()}})
    lm_null = max_score_null(null, list(vectors))
    shape_table = shape_scores(base.residuals, shapes, base.noise)
    shape_null = max_score_null(null, [SHAPE + k for k in shapes], two_sided=True)
    shape_table["p_value_corrected"] = [float((1 + np.sum(shape_null >= lm)) / (1 + len(shape_null)))
                                        for lm in shape_table["LM"]]
    shape_table.to_csv(out / "shapes.csv", index=False)
    ranking["p_value_corrected"] = [float((1 + np.sum(lm_null >= lm)) / (1 + len(lm_null))) for lm in ranking["LM"]]
    # the strength's sd: the linearised 1/sqrt(H) and the simulated null's (estimated noise included);
    # the larger is the one reported
    ranking["strength_sd_linearised"] = ranking["strength_sd"]
    ranking["strength_sd_simulated"] = [null_strength_sd(null, n) for n in ranking["candidate"]]
    ranking["strength_sd"] = ranking[["strength_sd_linearised", "strength_sd_simulated"]].max(axis=1)
    # power: the strength each candidate needs to pass the corrected test in 80 % of data sets
    crit = float(np.quantile(lm_null, 1 - ALPHA)) if len(lm_null) else float("nan")
    ranking["strength_detectable_80pct"] = ranking["strength_sd"] * (np.sqrt(crit) + stats.norm.ppf(0.8))
    # and with more seeds: the simulated replicates' share of the noise falls, the measurement's stays
    more = [detectable_with_seeds(base.residuals, base.noise, vectors[n], d)
            for n, d in zip(ranking["candidate"], ranking["strength_detectable_80pct"])]
    ranking["strength_detectable_80pct_4x_seeds"] = [m[4.0] for m in more]
    ranking["strength_detectable_80pct_measurement_limited"] = [m[np.inf] for m in more]
    plaus = [plausibility(n, s, sd) for n, s, sd in zip(ranking["candidate"], ranking["strength_hat"],
                                                         ranking["strength_sd"])]
    ranking["strength_plausible_max"] = [p[0] for p in plaus]
    ranking["strength_plausible"] = [p[1] for p in plaus]
    firm, firmed = None, None
    if firm_up:
        ranking, firm, firmed = _firm_up(ranking, model, stepped, firm_up, meas, targets, seeds, sims, engine, runner,
                                         quick, tau_s, log, step, ev)
        if firmed:
            firmed["scores"].to_csv(out / "firm_up.csv", index=False)
    omnibus = alarm_from_null(base.residuals, ALPHA / 2, noise=base.noise, null=null)
    directed = float(ranking["p_value_corrected"].min()) if len(ranking) else 1.0
    shaped = float(shape_table["p_value_corrected"].min()) if len(shape_table) else 1.0
    # the three tests by their smallest p, calibrated on the same null draws (they see one misfit)
    joint = min_p_null({"omnibus": omnibus["chi2"], "candidate": float(ranking["LM"].max()) if len(ranking) else 0.0,
                        "shape": float(shape_table["LM"].max()) if len(shape_table) else 0.0},
                       {"omnibus": null["chi2"], "candidate": lm_null, "shape": shape_null})
    alarm = {"chi2_per_dof": s0["chi2_per_dof"], "dof": s0["dof"], "range_99pct_if_model_is_right": [lo, hi],
             "p_value_textbook": float(stats.chi2.sf(s0["chi2_per_dof"] * s0["dof"], s0["dof"])) if s0["dof"] else 1.0,
             "p_value": joint["p_joint"], "p_value_bonferroni": min(1.0, 3 * min(omnibus["p_value_simulated"], directed,
                                                                              shaped)),
             "p_value_omnibus": omnibus["p_value_simulated"], "p_value_best_candidate": directed,
             "p_value_best_shape": shaped,
             "best_shape": describe(shape_table.iloc[0]) if len(shape_table) else "",
             "simulated_null": omnibus,
             "null": "simulated (the model as the truth, its measurement and replicate noise drawn; "
                     "riceomm/diagnose/why.py); three tests, combined by their smallest p calibrated on the same "
                     "null draws (min_p_null; p_value_bonferroni for reference): the omnibus chi^2 (any misfit), "
                     "the largest candidate score (a misfit along a candidate) and the largest misfit shape (an "
                     "observable off by a fraction, or by one that changes along a condition: "
                     "riceomm/diagnose/shapes.py); the textbook chi^2 range is kept for reference"}
    alarm["alarm"] = bool(alarm["p_value"] < ALPHA)
    result = {"model": {"key": model.key(), **model.to_dict()}, "targets": list(targets), "seeds": list(seeds),
              "alarm": alarm, "not_scored": s0.get("not_simulated", []),
              "dropped_replicates": s0.get("dropped_replicates", []), "ranking": ranking.to_dict(orient="records"),
              "trends": trends.to_dict(orient="records"), "shapes": shape_table.to_dict(orient="records"),
              "vanishing_effects": vanishing}
    if drift:
        result["drift"] = drifts.to_dict(orient="records")
    if firm_up:
        result["firm_up"] = firm
    best = leading(ranking)  # after a firm-up: the firm-up's lead and scores
    if refit and best["LM"] > 0:
        name = best["candidate"]
        # a lead the firm-up ran is refitted on all its seeds, against the base on them
        on = (firmed["seeds"], firmed["batches"]) if firmed and name in firmed["moved"] else None
        fit_base = firmed["base"] if on else base
        rows = sensitivity_rows(fit_base.residuals, firmed["moved"][name].residuals if on else moved[name], step,
                                fit_base.noise)
        strength, sd = float(best["strength_hat"]), float(best["strength_sd"])
        # the simulated null's sd over the linearised one, carried to the secant steps' sds
        inflation = max(1.0, float(best["strength_sd"]) / float(best["strength_sd_linearised"]))

        def at(s, k):
            m = model.with_effects({"type": name, "strength": s})
            return m, ev(m, ("firm-up/" if on else "") + (f"refit-{name}" if k == 0 else f"refit-{name}-{k}"), on)

        fit = secant_refit(strength, sd, inflation, fit_base.residuals, fit_base.noise, at)
        strength, sd, fitted, after, path = fit["strength"], fit["strength_sd"], fit["model"], fit["evaluation"], \
            fit["path"]
        result["refit"] = {"candidate": name, "strength": strength, "strength_sd": sd,
                           "strength_sd_inflation": inflation, "strength_path": path,
                           "strength_path_chi2_per_dof": fit["path_chi2_per_dof"],
                           "step_not_taken": fit["step_not_taken"],
                           "seeds": list(on[0] if on else seeds),
                           "model": fitted.to_dict(), "chi2_per_dof_before": fit_base.summary["chi2_per_dof"],
                           "chi2_per_dof_after": after.summary["chi2_per_dof"],
                           # the score test's own chi^2 (residual / its se, before the Welch quantile map of
                           # the summary's z) before and less the drop LM (linearised), per row
                           "chi2_per_dof_before_linear": float(best["chi2_before"]) / max(1, int(best["n_rows"])),
                           "chi2_per_dof_after_predicted": float(best["chi2_after_predicted"])
                           / max(1, int(best["n_rows"])),
                           "held_out": held_out_check(rows).to_dict(orient="records")}
        left = after.residuals[(after.residuals["role"] == "test") & (after.residuals["z"].abs() > 2)]
        result["refit"]["remaining"] = left[["observable", "condition", "z"]].to_dict(orient="records")
        after_null = alarm_from_null(after.residuals, ALPHA, noise=after.noise, draws=NULL_DRAWS)
        result["refit"]["p_value_after_simulated"] = after_null["p_value_simulated"]
        result["refit"]["misfit_remains"] = after_null["alarm"]
    result["alternatives"] = alternatives(ranking) if alarm["alarm"] else []
    separating, probe_failure = None, ""
    if separate and result["alternatives"] and best["p_value_corrected"] < ALPHA:
        fits = {best["candidate"]: fitted if "refit" in result else
                model.with_effects({"type": best["candidate"], "strength": max(0.0, float(best["strength_hat"]))})}
        for a in result["alternatives"]:
            fits[a["candidate"]] = model.with_effects({"type": a["candidate"], "strength": max(0.0, a["strength_hat"])})
        try:  # an add-on after the diagnosis: a failed probe (a blow-up at a fitted strength) must not lose it
            separating, note = separating_tests(fits, meas, tuple(separate), seeds, sims, engine, quick, tau_s, log,
                                                runner, out)
        except Exception as exc:  # reported in the result and the verdict, not dropped
            note = probe_failure = f"the probe simulations failed ({type(exc).__name__}: {exc})"
            log(f"separating tests: {note}")
        result["separating_tests"] = [] if separating is None else separating.to_dict(orient="records")
        result["separating_tests_note"] = note
    recal = []
    if shifted:
        bs = base_shifts(base.residuals, shifted, base_steps, base_units,
                         {p: getattr(model, p) for p in shifted}, null, base.noise)
        bs.to_csv(out / "base_shifts.csv", index=False)
        recal = bs.to_dict(orient="records")
    result["base_shifts"] = recal
    result["verdict"] = verdict(alarm, ranking, result.get("refit"), hi, recal, separating,
                                firmness=firm["note"] if firm and firm["contenders"] else None)
    if probe_failure:
        result["verdict"] += f"; no separating test named: {probe_failure}"
    ranking.to_csv(out / "ranking.csv", index=False)
    (out / "diagnosis.json").write_text(json.dumps(result, indent=1, default=float) + "\n")
    return result


def _firm_up(ranking, model, stepped, n_more, meas, targets, seeds, sims, engine, runner, quick, tau_s, log, step, ev):
    """The firm-up of :func:`diagnose` (``firm_up`` > 0; ``ev``: its evaluation, given the seeds and their
    batches): (the ranking, reordered where it ran; its record: contenders, seeds, scores, note; and, where
    it ran, the evaluations on all the seeds for the refit, else None)."""
    names = contenders(ranking)
    if not names:
        return ranking, {"contenders": [], "seeds": list(seeds), "scores": [],
                         "note": "not needed: the seeds' resampling puts no other candidate first in 5 % of the "
                                 "resamples nor its LM within 2 resampling sds of the first's (or, with one seed, "
                                 "cannot tell)"}, None
    all_seeds = list(seeds) + more_seeds(seeds, n_more)
    log(f"firm-up: {', '.join(names)} and the base at seeds {all_seeds}")
    batches = ModelBatches(meas, targets, all_seeds, sims, engine, runner, quick, tau_s, log)
    batches.run([model, *(stepped[n] for n in names)])
    on = (all_seeds, batches)
    base = ev(model, "firm-up/base", on)
    moved = {n: ev(stepped[n], f"firm-up/candidate-{n}", on) for n in names}
    scores = firm_up_scores(base, moved, step)
    ranking = reorder(ranking, scores)
    return ranking, {"contenders": names, "seeds": all_seeds, "scores": scores.to_dict(orient="records"),
                     "note": firm_up_note(ranking, all_seeds, len(seeds))}, \
        {"seeds": all_seeds, "batches": batches, "base": base, "moved": moved, "scores": scores}


def separating_tests(fits: dict, meas, probe_targets, seeds, sims, engine, quick, tau_s, log, runner, out: Path):
    """The candidates ``fits`` ({name: model at its fitted strength}, the best first) simulated on the
    probe conditions the data lack (:func:`~riceomm.diagnose.separate.probe_measurements`); returns the
    ranked probes (written to ``separating_tests.csv``, each model's residuals to ``probe-NAME/``) and
    a note of what was probed. ``probe_targets``: the virtual tests tried."""
    observables = [o for t in probe_targets for o in TARGET_OBSERVABLES[t]]
    probe = probe_measurements(load_paper_measurements(), meas, observables)
    slow = probe["speed_mm_s"] < PROBE_MIN_SPEED_MM_S  # NaN (no speed) is not slow
    probe = probe[quick_rows(probe) if quick else ~slow].reset_index(drop=True)
    targets = [t for t in targets_for(probe) if t in probe_targets]
    if not len(probe) or not targets:
        return separation({}, list(fits)), "no probe condition: the data hold every condition riceomm can test"
    residuals = {}
    prefetch(list(fits.values()), probe, targets, seeds, sims, engine, runner, quick, tau_s, log)
    for name, m in fits.items():
        log(f"probing {name} (strength {m.effects()[-1].strength:.3g}) on {len(probe)} conditions the data lack")
        e = evaluate(m, probe, targets, seeds, sims, engine, quick=quick, tau_s=tau_s, log=log, runner=runner)
        (out / f"probe-{name}").mkdir(parents=True, exist_ok=True)
        e.residuals.to_csv(out / f"probe-{name}" / "residuals.csv", index=False)
        residuals[name] = e.residuals
    table = separation(residuals, list(fits))
    table.to_csv(out / "separating_tests.csv", index=False)
    n = int((residuals[next(iter(fits))]["role"] == "test").sum())
    extra = (f" and pull-offs after {', '.join(f'{x:g}' for x in EXTRA_PRELOADS_MN)} mN" if "adhesion" in targets
             else "")
    return table, (f"{n} probe conditions simulated ({', '.join(targets)}: the paper's conditions the data lack{extra}"
                   f"{', at the quick scale' if quick else f', moulding at {PROBE_MIN_SPEED_MM_S:g} mm/s or faster'}), "
                   f"each candidate at its fitted strength")
