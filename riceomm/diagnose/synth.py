"""Synthetic measurements from a model with a hidden effect, and the blind test of the diagnosis on them.

``synth`` simulates a truth model (the base model plus one effect at a strength, or none) on the
conditions of a template (default: the paper's measurements, and :func:`curve_template` for the
curve targets), and writes ``measurements.csv`` in the documented format; the truth goes to
``truth.json``, which ``blind`` reads only after the diagnosis is made.

Noise. A single value gets measurement noise like the paper's (its relative sd per row, scaled by
``sd_scale``, divided by sqrt(n)); where the truth's own replicates scatter (packings), the stated
sd also carries that scatter (sd^2 = sd_instrument^2 + n s_truth^2 / n_truth), so that the stated
standard error is the data's. A curve is written as specimens, one per truth seed (a deterministic
test: ``specimens`` of its one curve, default :data:`MIN_SPECIMENS`): the seed's curve times a specimen factor 1 + d (d ~ N(0, SPECIMEN_SD x
sd_scale), grain-to-grain or ball-to-ball variation that the model does not simulate) plus
independent instrument noise (INSTRUMENT_SD x sd_scale of the value per point).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from ..compare.core import rows_of_curve
from ..compare.evaluate import evaluate, targets_for
from ..effects import Model
from ..measurements import combine, load_measurements, load_paper_measurements, validate
from ..sweeps.runner import TaskRunner
from .loop import diagnose
from .separate import DEFAULT_PROBE_TARGETS

MEASUREMENTS, TRUTH = "measurements.csv", "truth.json"
#: The truth is simulated with seeds 1001..1000+N: its replicate noise is independent of the model's
#: in the diagnosis (seeds 1..N), as a real sample's is; with the same seeds the null would be too easy.
TRUTH_SEED_OFFSET = 1000
CONDITIONS = ["water_ratio", "fill_mass_g", "speed_mm_s", "preload_mN", "strain"]
#: Specimen-to-specimen sd of a curve (relative): the paper's grain-modulus sd at W/R 1.4, 9.2 / 70 kPa.
SPECIMEN_SD = 9.2 / 70.0
#: Instrument noise per point of a curve (relative).
INSTRUMENT_SD = 0.02
MIN_SPECIMENS = 5
#: The curves of the default template: observable -> (water ratios, strains).
CURVE_GRID = {"ball_curve": ("rice_ball_stress", (1.4,), np.round(np.arange(0.05, 0.351, 0.05), 3)),
              "grain_curve": ("grain_compression_stress", (1.2, 1.4, 1.6), np.round(np.arange(0.02, 0.301, 0.04), 3))}


def curve_template(targets) -> pd.DataFrame:
    """Condition rows (mean 0: a template, not data) of the curve targets among ``targets``."""
    rows = [{"observable": obs, "water_ratio": wr, "strain": float(e), "mean": 0.0, "sd": np.nan, "n": np.nan,
             "unit": "kPa", "table": np.nan, "fill_mass_g": np.nan, "speed_mm_s": np.nan, "preload_mN": np.nan,
             "statistic": "mean"}
            for t, (obs, wrs, strains) in CURVE_GRID.items() if t in targets for wr in wrs for e in strains]
    return validate(pd.DataFrame(rows), source="riceomm synth curve template") if rows else pd.DataFrame()


def expand_template(template: pd.DataFrame, grid: dict) -> pd.DataFrame:
    """``template`` on a condition grid: for each column -> values of ``grid`` (a condition other than
    strain), every group of rows that has the column set (same observable and other conditions) is
    replaced by one row per value, copied from the group's row nearest in that column (so its relative
    sd carries over). Rows without the column are kept as they are. Raises ValueError naming the column
    where no row has it or a value is not a positive number."""
    out = template.copy()
    for col, values in grid.items():
        if col not in CONDITIONS[:-1]:
            raise ValueError(f"--conditions {col}=...: {col!r} is not a condition ({', '.join(CONDITIONS[:-1])})")
        vals = [float(v) for v in values]
        bad = [v for v in vals if not (np.isfinite(v) and v > 0)]
        if bad or not vals:
            raise ValueError(f"--conditions {col}={','.join(map(str, values))}: give positive numbers")
        if len(set(vals)) < len(vals):
            raise ValueError(f"--conditions {col}={','.join(map(str, values))}: a value given twice would "
                             "write its measurements twice")
        has = out[col].notna()
        if not has.any():
            raise ValueError(f"--conditions {col}=...: no template measurement has a {col} to vary")
        others = [c for c in ["observable", *CONDITIONS] if c != col and c in out]
        rows = []
        for _, grp in out[has].groupby(others, dropna=False, sort=False):
            x = grp[col].astype(float).to_numpy()
            for v in vals:
                row = grp.iloc[int(np.argmin(np.abs(x - v)))].copy()
                row[col] = v
                rows.append(row)
        out = pd.concat([out[~has], pd.DataFrame(rows)], ignore_index=True)
    return out


def synth(truth: Model, targets, seeds, out_dir, engine, quick: bool = True, sd_scale: float = 1.0,
          data_seed: int = 1, log=print, template: pd.DataFrame | None = None,
          specimens: int = MIN_SPECIMENS, client=None, conditions: dict | None = None) -> pd.DataFrame:
    """Write ``measurements.csv`` (the truth model's observables with noise) and ``truth.json`` into ``out_dir``.

    ``template``: measurement rows whose conditions are simulated (their values unused); default the
    paper's measurements and the curve grid :data:`CURVE_GRID` of the curve targets. ``specimens``:
    specimens per curve of a deterministic test (a stochastic one has one per truth seed). ``client``: a
    Dask client to run the truth's simulations on (default: in this process). ``conditions``: a condition
    grid {column: values} laid over the template (:func:`expand_template`)."""
    out = Path(out_dir)
    seeds = [TRUTH_SEED_OFFSET + int(s) for s in seeds]  # independent of the diagnosis' seeds 1..N
    if template is None:
        curves = curve_template(targets)
        template = load_paper_measurements() if curves.empty else combine(load_paper_measurements(), curves)
    if conditions:
        template = expand_template(template, conditions)
    sims = out / "truth-simulation"
    runner = TaskRunner(sims, client=client, workers=None, log=log) if client is not None else None
    ev = evaluate(truth, template, targets, seeds, sims, engine, quick=quick, log=log, runner=runner)
    rng = np.random.default_rng(data_seed)
    r = ev.residuals[ev.residuals["curve"] == ""]
    rel_sd = (r["sd"] / r["measured"].abs()).where(r["measured"] != 0, 0.0) * sd_scale
    sd_instr = (rel_sd * r["simulated"].abs()).where(rel_sd * r["simulated"].abs() > 0, r["sd"] * sd_scale)
    n = r["n"].fillna(1).clip(lower=1)
    sd = np.sqrt(sd_instr ** 2 + np.where(r["n_sim"] > 1, n * r["sim_sd"] ** 2 / r["n_sim"], 0.0))
    noise = rng.normal(0.0, 1.0, len(r)) * sd_instr / np.sqrt(n)
    rows = pd.DataFrame({"observable": r["observable"], "table": "", **{c: r[c] for c in CONDITIONS},
                         "mean": r["simulated"] + noise, "sd": sd, "n": n.astype(int), "unit": r["unit"],
                         "specimen": "", "source": "riceomm synth", "dataset": "synthetic"})
    rows = pd.concat([rows, _curve_specimens(ev, sd_scale, rng, specimens)], ignore_index=True)
    out.mkdir(parents=True, exist_ok=True)
    rows.to_csv(out / MEASUREMENTS, index=False)
    (out / TRUTH).write_text(json.dumps({"model": truth.to_dict(), "hidden": truth.extra, "targets": list(targets),
                                         "seeds": list(seeds), "sd_scale": sd_scale, "data_seed": data_seed,
                                         "conditions": conditions or {}},
                                        indent=1) + "\n")
    return rows


def _curve_specimens(ev, sd_scale: float, rng, specimens: int) -> pd.DataFrame:
    """Specimen rows of every curve of the truth's evaluation (see module doc)."""
    sim = ev.simulated.reindex(columns=[*ev.simulated.columns, *[c for c in CONDITIONS if c not in ev.simulated]])
    curves = ev.residuals[ev.residuals["curve"] != ""]
    out = []
    for _, pts in curves.groupby("curve", sort=False):
        first = pts.iloc[0]
        one = rows_of_curve(sim, first)
        wide = one.pivot_table(index="seed", columns="strain", values="value").dropna()
        curves_k = list(wide.to_numpy(float))
        if set(one["seed"]) == {0}:  # a deterministic test (seed 0): one curve for every specimen
            curves_k = curves_k * specimens
        elif len(curves_k) < 2:
            raise ValueError(f"synth: {first['curve']}: one truth seed gives one specimen; use --seeds >= 2")
        for k, y in enumerate(curves_k, start=1):
            factor = 1.0 + rng.normal(0.0, SPECIMEN_SD * sd_scale)
            vals = y * factor + rng.normal(0.0, 1.0, len(y)) * INSTRUMENT_SD * sd_scale * np.abs(y)
            for e, v in zip(wide.columns, vals):
                out.append({"observable": first["observable"], "table": "",
                            **{c: first[c] for c in CONDITIONS[:-1]}, "strain": float(e), "mean": float(v),
                            "sd": np.nan, "n": 1, "unit": first["unit"], "specimen": f"specimen{k}",
                            "source": "riceomm synth", "dataset": "synthetic"})
    return pd.DataFrame(out)


def score_case(dataset, result: dict, candidates) -> dict:
    """One blind case: the diagnosis ``result`` of ``dataset`` (a synth folder) against its truth, read now."""
    truth = json.loads((Path(dataset) / TRUTH).read_text())
    hidden = truth["hidden"][0] if truth["hidden"] else None
    refit = result.get("refit") or {}
    named = refit["candidate"] if refit and result["verdict"].startswith(f"{refit['candidate']} explains it") else None
    kind = "null" if hidden is None else ("in library" if hidden["type"] in candidates else "outside library")
    correct = {"null": not result["alarm"]["alarm"], "in library": named == (hidden or {}).get("type"),
               "outside library": result["alarm"]["alarm"] and named is None}[kind]
    # the strength the data could show (80 % power) of the hidden effect, where it was a candidate
    power = {r["candidate"]: r.get("strength_detectable_80pct") for r in result.get("ranking", [])}
    detectable = power.get((hidden or {}).get("type"))
    s_true = hidden.get("strength", 1.0) if hidden else 0.0
    refit = result.get("refit", {})
    within = (abs(refit["strength"] - s_true) <= 2 * refit["strength_sd"]) if named and refit.get("strength_sd") else None
    beside = [a["candidate"] for a in result.get("alternatives", [])] if named else []
    return {"dataset": str(dataset), "kind": kind, "hidden": hidden, "verdict": result["verdict"], "named": named,
            "correct": bool(correct), "alarm": result["alarm"]["alarm"],
            # candidates the verdict names beside the one it names: the data did not tell them apart
            "not_told_apart_from": beside,
            "separating_test": (result.get("separating_tests") or [None])[0] if beside else None,
            "strength_detectable_80pct": detectable,
            "below_detectable": bool(s_true < detectable) if detectable is not None and kind == "in library" else None,
            "strength_within_2sd": within,
            "strength_true": s_true,
            "strength_recovered": result.get("refit", {}).get("strength") if named else None,
            "strength_sd": result.get("refit", {}).get("strength_sd") if named else None,
            "chi2_per_dof_before": result["alarm"]["chi2_per_dof"],
            "chi2_per_dof_after": result.get("refit", {}).get("chi2_per_dof_after")}


def summarize_cases(cases: list, candidates, targets, seeds) -> dict:
    """Identification accuracy (in-library sets named right), false-alarm rate (null sets), and the
    share of outside-library sets flagged as 'something outside the candidate list remains'; and how
    many verdicts named an effect with others beside it that the data did not tell apart (right in
    library: ``identification_unambiguous`` counts only those named alone; wrong outside:
    ``outside_named_with_alternatives``)."""
    def rate(kind):
        sel = [c["correct"] for c in cases if c["kind"] == kind]
        return (sum(sel) / len(sel)) if sel else None

    lib = [c for c in cases if c["kind"] == "in library"]
    return {"cases": cases, "identification_accuracy": rate("in library"),
            "identification_unambiguous": (sum(c["correct"] and not c["not_told_apart_from"] for c in lib) / len(lib)
                                           if lib else None),
            "outside_named_with_alternatives": sum(1 for c in cases if c["kind"] == "outside library" and c["named"]
                                                   and c["not_told_apart_from"]),
            "false_alarm_rate": (1 - rate("null")) if rate("null") is not None else None,
            "outside_library_flagged": rate("outside library"),
            "strength_within_2sd": (np.mean(w) if (w := [c["strength_within_2sd"] for c in cases
                                                         if c.get("strength_within_2sd") is not None]) else None),
            "missed_below_detectable": [c["dataset"] for c in cases if c["kind"] == "in library" and not c["correct"]
                                        and c.get("below_detectable")],
            "candidates": list(candidates), "targets": targets if targets == "auto" else list(targets),
            "seeds": list(seeds)}


def blind(datasets, candidates, targets, seeds, out_dir, engine, quick: bool = True, log=print, client=None,
          measurements=None, separate=DEFAULT_PROBE_TARGETS, firm_up: int = 0) -> dict:
    """Diagnose each dataset (its measurements only), then score against its truth: effect named, strength
    recovered, misfit before and after; identification accuracy and false-alarm rate over the sets.
    ``blind.json`` is rewritten after every set (an interrupted benchmark keeps what it scored).
    ``measurements``: the data sets' measurement frames, where the caller has read them already.
    ``separate``, ``firm_up``: as :func:`~riceomm.diagnose.loop.diagnose`'s (the probe targets, empty: none;
    the seeds added where the ranking is not firm, 0: none)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cases = []
    for k, d in enumerate(datasets):
        d = Path(d)
        meas = load_measurements(d / MEASUREMENTS) if measurements is None else measurements[k]
        used = targets_for(meas) if targets == "auto" else targets
        result = diagnose(Model(), meas, candidates, used, seeds, out / f"set{k}", engine, quick=quick, log=log,
                          client=client, sim_dir=out / "simulations", separate=separate, firm_up=firm_up)
        cases.append(score_case(d, result, candidates))  # the truth is read only now
        log(f"blind set {k} ({cases[-1]['kind']}): {result['verdict']} -> {'right' if cases[-1]['correct'] else 'WRONG'}")
        summary = summarize_cases(cases, candidates, targets, seeds)
        (out / "blind.json").write_text(json.dumps(summary, indent=1, default=float) + "\n")
    return summary
