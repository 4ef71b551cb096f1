"""One model against the measurements: calibrate its physical scale, simulate every chosen target
with replicate seeds (common random numbers: seed n is seed n for every model), score the residuals."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from ..effects import Model
from ..physical import PhysicalScale
from ..sweeps.runner import TaskRunner
from .calibration import calibrate
from .core import CONDITION_COLUMNS, condition_key, distinct_measurements, residual_table, summarize
from .noise import NoiseModel
from .simulate import (simulate_adhesion, simulate_ball_curve, simulate_ball_inflection, simulate_grain_curve,
                       simulate_modulus, simulate_molding)

#: Targets: the grain modulus, the ball's inflection point, the pull-off force, the moulded ball's voids and
#: contacts, and the two curves (rice-ball and single-grain stress against strain).
TARGETS = ("modulus", "ball", "adhesion", "molding", "ball_curve", "grain_curve")
#: The measured observables each target scores (``auto`` picks the targets whose observables are measured).
TARGET_OBSERVABLES = {"modulus": ("grain_apparent_modulus",),
                      "ball": ("rice_ball_inflection_strain_low", "rice_ball_inflection_strain_high"),
                      "adhesion": ("grain_adhesion_force",),
                      "molding": ("rice_ball_void_fraction", "rice_ball_coordination_number"),
                      "ball_curve": ("rice_ball_stress",), "grain_curve": ("grain_compression_stress",)}


#: Targets whose simulations are sweep-engine tasks (the others run in the calling process, cached).
TASK_TARGETS = ("ball", "adhesion", "molding", "ball_curve")
#: Measured conditions the quick scale does not simulate, and why (reported, never dropped silently).
QUICK_LIMITS = {
    "grain_adhesion_force": "quick scale: the reference grain shape (water ratio 1.4) only",
    "rice_ball_void_fraction": "quick scale: the 10 mm/s moulding at water ratio 1.4 only (0.1 mm/s is 10^6 steps "
                               "even for 8 grains)",
    "rice_ball_coordination_number": "quick scale: not scored - the 8-grain packing counts fewer contacts per grain "
                                     "than the paper's 27 (8.5 and 8.3 against 10.0 and 11.1 at 20 and 28 g, z -2.4 "
                                     "and -13: benchmarks/faithfulness_molding.py)",
}
#: Observables the quick scale simulates but does not score: its setting does not predict the full one
#: (QUICK_LIMITS says why).
QUICK_UNFAITHFUL = ("rice_ball_coordination_number",)


def not_simulated(meas: pd.DataFrame, residuals: pd.DataFrame, targets, quick: bool, dropped=()) -> list[dict]:
    """Measured rows of the ``targets``' observables without a simulated counterpart in ``residuals``:
    one dict per observable and condition (unique), with the reason (``dropped``: observables whose
    replicates were dropped)."""
    obs = {o for t in targets for o in TARGET_OBSERVABLES[t]}
    m = meas[meas["observable"].isin(obs)]
    scored, dropped = set(condition_key(residuals, observable=True)), set(dropped)
    out = []
    for k in sorted(set(condition_key(m, observable=True)) - scored, key=str):  # a range's two rows: one value
        why = "every simulated replicate dropped (see dropped_replicates)" if k[0] in dropped else \
            (QUICK_LIMITS.get(k[0], "") if quick else "")
        out.append({"observable": k[0], **dict(zip(CONDITION_COLUMNS, k[1:])),
                    "why": why or "no simulated counterpart"})
    return out


def quick_rows(meas: pd.DataFrame) -> pd.Series:
    """(rows,) bool: the rows of ``meas`` the quick scale scores (:data:`QUICK_LIMITS`: the pull-off at
    water ratio 1.4, the 10 mm/s moulding's void fraction at 1.4, none of :data:`QUICK_UNFAITHFUL`;
    every row of the other observables)."""
    obs = meas["observable"]
    adhesion = obs == "grain_adhesion_force"
    molding = obs.isin(["rice_ball_void_fraction", "rice_ball_coordination_number"])
    wr14 = meas["water_ratio"] == 1.4
    return ((~adhesion | wr14) & (~molding | (wr14 & (meas["speed_mm_s"] == 10.0)))
            & ~obs.isin(QUICK_UNFAITHFUL))


def targets_for(meas: pd.DataFrame) -> list[str]:
    """The targets that have measurements to score in ``meas``, in :data:`TARGETS` order."""
    have = set(meas["observable"])
    return [t for t in TARGETS if have & set(TARGET_OBSERVABLES[t])]


@dataclass
class Evaluation:
    """What :func:`evaluate` returns: residuals (one row per observable and condition, ``role`` =
    calibration or test), the simulated replicates, the summary (chi^2/dof, effects simulated per
    target, dropped replicates), the ball curves and the physical scale."""

    model: Model
    residuals: pd.DataFrame
    simulated: pd.DataFrame
    summary: dict
    scale: PhysicalScale
    seeds: list
    ball: pd.DataFrame = field(default_factory=pd.DataFrame)
    noise: NoiseModel = field(default_factory=NoiseModel)


def vanishing_effects(model: Model, simulated: pd.DataFrame) -> list[dict]:
    """Per water ratio [1] of the simulated rows (the ball's unstated one is 1.4) where extra effects of
    ``model`` add nothing (:meth:`~riceomm.effects.Model.vanishing_for`): those effects and the key of
    the model whose runs stand for it there (:meth:`~riceomm.effects.Model.acting_for`)."""
    ratios = {1.4} if "water_ratio" not in simulated else set(simulated["water_ratio"].astype(float).fillna(1.4))
    out = []
    for w in sorted(ratios):
        gone = model.vanishing_for(w)
        if gone:
            out.append({"water_ratio": w, "effects": gone, "runs_of_model": model.acting_for(w).key()})
    return out


def evaluate(model: Model, meas: pd.DataFrame, targets, seeds, out_dir, engine, quick: bool = True,
             tau_s: float = 0.1, log=print, runner: TaskRunner | None = None) -> Evaluation:
    """Simulate ``targets`` (names of :data:`TARGETS`) for ``model`` into ``out_dir`` and score them.

    The simulations go through the sweep engine (``runner``; default: in this process, recorded in
    ``out_dir/catalog.sqlite``, finished runs with intact files reused)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    runner = runner or TaskRunner(out, workers=0, log=log)
    meas, repeated = distinct_measurements(meas)
    scale = calibrate(model, tau_s=tau_s, engine=engine)
    log(f"model {model} (key {model.key()}); physical scale: {scale}")
    rows, ball, simulated = [], pd.DataFrame(), {"calibration": model.names()}
    if "modulus" in targets:
        got, simulated["modulus"] = simulate_modulus(model, scale, meas[meas["observable"] == "grain_apparent_modulus"],
                                                     seeds, out, engine, log)
        rows += got
    if "ball" in targets:
        got, ball, simulated["ball"] = simulate_ball_inflection(model, scale, None, seeds, out, engine, log, quick=quick,
                                                              runner=runner)
        rows += got
    for name, obs, sim_fn, kw in (("ball_curve", "rice_ball_stress", simulate_ball_curve, {"quick": quick, "runner": runner}),
                                  ("grain_curve", "grain_compression_stress", simulate_grain_curve, {})):
        cond = meas[meas["observable"] == obs]
        if name in targets and len(cond):
            got, simulated[name] = sim_fn(model, scale, cond, seeds, out, engine, log, **kw)
            rows += got
        elif name in targets:
            raise ValueError(f"--targets {name}: the measurements have no {obs!r} rows (a curve: one row per strain)")
    if "adhesion" in targets:
        cond = meas[(meas["observable"] == "grain_adhesion_force") & (quick_rows(meas) if quick else True)]
        got, simulated["adhesion"] = simulate_adhesion(model, scale, cond, seeds, out, engine, log, runner=runner)
        rows += got
    if "molding" in targets:
        # quick: the fast moulding speed only (0.1 mm/s is 10^6 steps even for 8 grains)
        cond = meas[(meas["observable"] == "rice_ball_void_fraction") & (quick_rows(meas) if quick else True)]
        got, simulated["molding"] = simulate_molding(model, scale, cond, seeds, out, engine, log, quick=quick,
                                                    runner=runner)
        rows += [r for r in got if not (quick and r["observable"] in QUICK_UNFAITHFUL)]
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
    res, noise = residual_table(meas, sim)
    # the calibration anchor is a fit, not a test: kept in the table, left out of the figure of merit
    anchor = (res["observable"] == "grain_apparent_modulus") & (res["water_ratio"] == 1.4)
    res["role"] = ["calibration" if a else "test" for a in anchor]
    summary = summarize(res[res["role"] == "test"])
    summary["model"] = {"key": model.key(), **model.to_dict()}
    summary["effects_simulated"] = simulated
    summary["dropped_replicates"] = [{"observable": d["observable"], "seed": int(d["seed"]), "why": d["dropped"]}
                                     for _, d in dropped.iterrows()]
    summary["not_simulated"] = not_simulated(meas, res, targets, quick, set(dropped["observable"]))
    scored = set(zip(res["observable"], res["condition"]))
    summary["repeated_measurements"] = [r for r in repeated if (r["observable"], r["condition"]) in scored]
    for r in summary["repeated_measurements"]:
        log(f"{r['observable']} at {r['condition']}: one measurement reported in {', '.join(r['sources'])}; scored once")
    summary["vanishing_effects"] = vanishing_effects(model, sim)
    for v in summary["vanishing_effects"]:
        log(f"at water ratio {v['water_ratio']:g}: {', '.join(v['effects'])} add(s) nothing; the runs there are "
            f"those of model {v['runs_of_model']} (shared, the same runs)")
    for why, n in pd.Series([r["why"] for r in summary["not_simulated"]], dtype=object).value_counts().items():
        log(f"not scored: {n} measured condition(s): {why}")
    return Evaluation(model, res, sim, summary, scale, list(seeds), ball, noise)
