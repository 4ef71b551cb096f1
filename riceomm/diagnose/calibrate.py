"""Calibrate: add effects to the model, fit their strengths (and optionally base parameters and the
added effects' own parameters, ``EFFECT.PARAM``) on training conditions, check on held-out ones, and
keep a history of model versions with a rule that accepts an effect only when it earns its parameters.

The objective, chi^2 of the z-scores of the training rows (riceomm.compare), is noisy and each
value costs simulations. It is fitted through a **surrogate of the residuals** (Gauss-Newton): the
model is simulated on a seeded Latin-hypercube design of ``4 d + 2`` points in the d fitted
parameters (plus the current model), with common random numbers (the same replicate seeds for every
point); every training residual is fitted by least squares as a quadratic in the parameters (linear
where too few points are near), and the sum of their squares is minimised in the box and the minimum
simulated. Then three trust boxes around the best simulated point, each with ``2 d + 1``
new points, shrunk when the minimum lies inside and moved when it lies on an edge.
A residual is far closer to linear in a parameter than chi^2 is to quadratic, so a curved valley
(a strength traded against an exponent) is followed where a quadratic of chi^2 is not. Parameter
uncertainties from the residuals' Jacobian J at the estimate: covariance = (J^T J)^-1
(Delta chi^2 = 1), correlations from it.

Held-out conditions: by default whole condition groups (a unique set of the controlled variables
of an observable, or a whole curve) are split reproducibly, per observable: of its groups in sorted
order every third is held out (the last of two; an observable with one group is only trained on),
so every observable with two groups or more is both fitted and checked; or
``holdout`` = {column: value} holds out the rows with that condition.

The physical scale. By default the stress unit is anchored: it makes the simulated grain modulus at
water ratio 1.4 equal the measured 70 kPa (riceomm.compare.calibration), and that row is left out
of the score. Under the anchor, anything that scales every stress alike (a K that is simply higher,
an effect that stiffens all grains by one factor) is absorbed into the unit: it is unidentifiable
from kPa and N observables and shows only through dimensionless ones (void fraction, coordination,
inflection strain) or through how stresses change with a condition. ``--fit stress_scale`` fits a
factor on the anchored unit with the other parameters (bounds 0.5-2; no new simulation: every kPa
and N value is multiplied) and then scores the anchor row like any other. The time unit (tau = 0.1
s by default, ``--tau-s``) maps speeds to rates inside the simulations and stays stated, not fitted.

Information criteria with the Gaussian likelihood of the z-scores: AIC = chi^2 + 2 k,
BIC = chi^2 + k ln n (training rows n, fitted parameters k).
**Acceptance rule** (stated, applied to each new version against the last accepted one): BIC falls
by more than 10 and the held-out chi^2/dof falls by more than 20 %.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from ..compare.batch import ModelBatches
from ..compare.core import CONDITION_COLUMNS, residual_table
from ..compare.evaluate import evaluate
from ..effects import GrainHardness, LJAdhesion, Model
from ..effects.base import interval
from ..effects.registry import get as get_effect
from ..sweeps.runner import TaskRunner
from .surrogate import minimise_residuals

BIC_DROP, HELD_OUT_DROP = 10.0, 0.20
HISTORY = "history.csv"
#: The fitted stress scale: a factor on the anchored stress unit (and so on every kPa and N value).
SCALE = "stress_scale"
STRESS_UNITS = ("kPa", "N")


def rescaled(ev, meas, factor: float):
    """``ev`` (an Evaluation) with every stress-unit value (kPa, N) times ``factor`` and every row scored:
    with the unit fitted, the modulus anchor is a measurement like the others."""
    sim = ev.simulated.copy()
    stress = sim["unit"].isin(STRESS_UNITS)
    sim.loc[stress, "value"] = sim.loc[stress, "value"] * factor
    res, noise = residual_table(meas, sim)
    res["role"] = "test"
    return replace(ev, residuals=res, simulated=sim, noise=noise)


def condition_groups(residuals: pd.DataFrame) -> pd.Series:
    """A label per row: observable and its conditions, or its curve (the unit a holdout keeps together)."""
    label = residuals["observable"] + " @ " + residuals["condition"].astype(str)
    if "curve" in residuals:
        label = label.where(residuals["curve"] == "", "curve " + residuals["curve"].astype(str))
    return label


def split(residuals: pd.DataFrame, holdout: dict | None) -> pd.Series:
    """Boolean Series: True where a test row is held out."""
    test = residuals["role"] == "test"
    if holdout:
        mask = pd.Series(True, index=residuals.index)
        for col, val in holdout.items():
            if col == "strain":
                raise ValueError(f"--holdout strain={val}: a curve is held out whole; hold out one of its "
                                 f"conditions ({', '.join(c for c in CONDITION_COLUMNS if c != 'strain')})")
            if col not in CONDITION_COLUMNS:
                raise ValueError(f"--holdout {col}={val}: {col!r} is not a condition ({', '.join(CONDITION_COLUMNS)})")
            mask &= np.isclose(residuals[col].astype(float), float(val))
        if not (mask & test).any():
            raise ValueError(f"--holdout {holdout}: no test row has that condition")
        return mask & test
    labels = condition_groups(residuals)
    held = set()
    for _obs, lab in labels[test].groupby(residuals.loc[test, "observable"], sort=True):
        groups = sorted(lab.unique())
        held |= set(groups[2::3]) if len(groups) >= 3 else set(groups[-1:]) if len(groups) == 2 else set()
    return test & labels.isin(held)


def _box(spec: str, default: float, low, high, unit: str) -> tuple[float, float]:
    """The fitted box of ``spec`` (NAME or NAME=LOW:HIGH) within the parameter's bounds [low, high]."""
    name, eq, box = spec.partition("=")
    lo = low if low is not None else -math.inf
    hi = high if high is not None else math.inf
    if eq:
        a, colon, b = box.partition(":")
        try:
            if not colon:
                raise ValueError
            a, b = float(a), float(b)
        except ValueError:
            raise ValueError(f"--fit {spec}: the box is LOW:HIGH, two numbers") from None
        if not (lo <= a < b <= hi):
            raise ValueError(f"--fit {spec}: the box must lie within {name}'s bounds "
                             f"{interval(low, high)} [{unit}] with LOW < HIGH")
        return a, b
    if default == 0 or not math.isfinite(default):
        raise ValueError(f"--fit {name}: its default is {default:g}, so no default box; give one, {name}=LOW:HIGH")
    a, b = sorted((0.1 * default, 5 * default))
    return max(lo, a), min(hi, b)


def parse_parameters(effects: list[str], fit_base: list[str]) -> list[dict]:
    """The fitted parameters: each effect's strength [0, 5] (x its defaults), base ones (K, epsilon,
    stress_scale) and added effects' own parameters (EFFECT.PARAM), each in its box: NAME=LOW:HIGH or
    by default its bounds within 0.1-5 x its default."""
    names = [f.partition("=")[0] for f in fit_base]
    for what, given in (("--effects", effects), ("--fit", names)):
        twice = sorted({n for n in given if given.count(n) > 1})
        if twice:
            raise ValueError(f"{what}: {', '.join(twice)} given twice; name each once")
    if not effects and not fit_base:
        raise ValueError("--effects/--fit: name at least one effect to add or one parameter to fit")
    out = []
    for name in effects:
        get_effect(name, "--effects")
        out.append({"name": f"{name}.strength", "effect": name, "low": 0.0, "high": 5.0, "unit": "x defaults"})
    table = {"K": GrainHardness.parameters["K"], "epsilon": LJAdhesion.parameters["epsilon"]}
    for spec, name in zip(fit_base, names):
        if name == SCALE:
            lo, hi = _box(spec, 1.0, 0.5, 2.0, "1")
            out.append({"name": SCALE, "effect": None, "scale": True, "low": lo, "high": hi,
                        "unit": "x the anchored stress unit"})
            continue
        eff, dot, param = name.partition(".")
        if dot:
            if eff not in effects:
                raise ValueError(f"--fit {name}: {eff} is not among the added effects (--effects "
                                 f"{','.join(effects) or '-'}); add it there to fit its parameter")
            declared = get_effect(eff, "--fit").parameters
            p = declared.get(param)
            if p is None or not isinstance(p.default, float):
                fit = sorted(k for k, q in declared.items() if isinstance(q.default, float))
                raise ValueError(f"--fit {name}: {eff} has no real-valued parameter {param!r} to fit "
                                 f"(its real-valued ones: {', '.join(fit) or 'none'}; its strength is fitted anyway)")
            lo, hi = _box(spec, p.default, p.low, p.high, p.unit)
            out.append({"name": name, "effect": None, "of_effect": eff, "param": param, "low": lo, "high": hi,
                        "default": p.default, "unit": p.unit})
            continue
        if name not in table:
            raise ValueError(f"--fit {name}: fit K, epsilon, {SCALE} or an added effect's EFFECT.PARAM")
        p = table[name]
        lo, hi = _box(spec, p.default, p.low, p.high, p.unit)
        out.append({"name": name, "effect": None, "low": lo, "high": hi, "unit": p.unit})
    return out


def _initial(base: Model, p: dict) -> float:
    """A parameter's value in the current model (an effect's strength 0: not yet added)."""
    if p["effect"]:
        return 0.0
    if p.get("scale"):
        return 1.0
    if p.get("of_effect"):
        return float(p["default"])
    return float(getattr(base, p["name"]))


def model_at(base: Model, params: list[dict], x) -> Model:
    """``base`` with the fitted values ``x``: base parameters replaced, effects added at their strengths
    with their fitted own parameters."""
    kw = {p["name"]: float(v) for p, v in zip(params, x) if p["effect"] is None and not p.get("scale")
          and not p.get("of_effect")}
    m = base.replace(**kw) if kw else base
    own = {}
    for p, v in zip(params, x):
        if p.get("of_effect"):
            own.setdefault(p["of_effect"], {})[p["param"]] = float(v)
    extra = [{"type": p["effect"], "strength": float(v), **own.get(p["effect"], {})}
             for p, v in zip(params, x) if p["effect"]]
    return m.with_effects(*extra) if extra else m


def _chi2(res: pd.DataFrame, rows: pd.Series) -> tuple[float, int]:
    """chi^2 and its count over ``rows`` (whole curves: their whitened residuals)."""
    z = res.loc[rows, "zw" if "zw" in res else "z"].dropna()
    return float((z ** 2).sum()), int(len(z))


def _train_z(res: pd.DataFrame, groups: set) -> pd.Series:
    """The training rows' z-scores (whole curves: their whitened residuals), indexed by row."""
    return res.loc[_rows(res, groups), "zw" if "zw" in res else "z"].dropna()


def calibrate_effects(base: Model, meas, effects: list[str], targets, seeds, out_dir, engine, fit_base=(),
                      holdout: dict | None = None, quick: bool = True, tau_s: float = 0.1, design_seed: int = 0,
                      log=print, client=None) -> dict:
    """Fit ``effects`` (and ``fit_base``) to the training conditions; append versions to the history."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    params = parse_parameters(effects, list(fit_base))
    d = len(params)
    cache = {}  # model key -> Evaluation: each model is simulated once
    # every model's runs in one folder and catalog (keyed by model, condition and seed), so that a
    # design round's models run as one batch of the sweep engine
    sims = out / "runs"
    runner = TaskRunner(sims, client=client, workers=0 if client is None else None, log=log)
    batches = ModelBatches(meas, targets, seeds, sims, engine, runner, quick, tau_s, log)

    def ev_model(m):
        if m.key() not in cache:
            batches.run([m])
            e = cache[m.key()] = evaluate(m, meas, targets, seeds, sims, engine, quick=quick, tau_s=tau_s, log=log,
                                          runner=runner)
            folder = out / "models" / f"model-{m.key()}"  # what this model scored, beside the shared runs
            folder.mkdir(parents=True, exist_ok=True)
            e.simulated.to_csv(folder / "simulated.csv", index=False)
            e.residuals.to_csv(folder / "residuals.csv", index=False)
        return cache[m.key()]

    def ev(x):
        m = model_at(base, params, x)
        e = ev_model(m)
        f = [float(v) for p, v in zip(params, x) if p.get("scale")]
        return m, (rescaled(e, meas, f[0]) if f else e)

    x0 = np.array([_initial(base, p) for p in params])
    m0, e0 = base, ev(x0)[1]
    r0 = e0.residuals
    held_mask = split(r0, holdout)
    held = set(condition_groups(r0[held_mask]))
    train = set(condition_groups(r0[(r0["role"] == "test") & ~held_mask]))
    if not train:
        raise ValueError("no training rows left: every test condition is held out")
    lo, hi = np.array([p["low"] for p in params]), np.array([p["high"] for p in params])
    fit = minimise_residuals(lambda x: _train_z(ev(x)[1].residuals, train), x0, lo, hi, design_seed,
                             prepare=lambda xs: batches.run([model_at(base, params, x) for x in xs]))
    x_hat, cov, design, values = fit.x, fit.cov, fit.design, fit.values
    m_hat, e_hat = ev(x_hat)
    sd = np.sqrt(np.diag(cov))
    corr = cov / np.outer(sd, sd) if np.all(np.isfinite(sd)) and np.all(sd > 0) else np.full((d, d), np.nan)
    k0 = _fitted_count(out, base)  # a current model's own parameters were fitted before
    name0 = "base" if not base.extra else " + ".join(base.names()[3:])
    f_hat = [float(v) for p, v in zip(params, x_hat) if p.get("scale")]
    versions = [_version(name0, m0, e0, train, held, k0, 1.0 if f_hat else None),
                _version(" + ".join(base.names()[3:] + effects + [p["name"] for p in params if not p["effect"]]),
                         m_hat, e_hat, train, held, k0 + d, f_hat[0] if f_hat else None)]
    history = _append_history(out, versions)
    result = {"surrogate": f"each training residual quadratic (or linear) in the fitted parameters, their sum of "
                           f"squares minimised (Gauss-Newton): a seeded Latin hypercube of the whole box, then "
                           f"{fit.rounds} trust boxes around the best point ({len(design)} points, {len(cache)} "
                           f"simulated models), common random numbers (seeds {list(seeds)})",
              "parameters": [{**p, "value": float(v), "sd": float(s)} for p, v, s in zip(params, x_hat, sd)],
              "correlation": corr.tolist(),
              "design": [{"x": x.tolist(), "chi2_train": float(v)} for x, v in zip(design, values)],
              "held_out_groups": sorted(held), "training_groups": sorted(train),
              "rule": f"accept when BIC falls by > {BIC_DROP:g} and the held-out chi^2/dof by > {100 * HELD_OUT_DROP:g} %",
              "model": m_hat.to_dict(), "stress_scale": f_hat[0] if f_hat else 1.0,
              "history": history.to_dict(orient="records")}
    (out / "calibration.json").write_text(json.dumps(result, indent=1, default=float) + "\n")
    _plot_history(history, out / "history.png")
    return result


def _fitted_count(out: Path, base: Model) -> int:
    """Fitted parameters of ``base``: its k in the history where it is a version, else one per effect."""
    path = out / HISTORY
    if path.exists():
        h = pd.read_csv(path)
        same = h[h["model_key"].astype(str) == base.key()]
        if len(same):
            return int(same["k"].iloc[-1])
    return len(base.extra)


def _rows(res: pd.DataFrame, groups: set) -> pd.Series:
    """Test rows of a residual table whose condition group is in ``groups``."""
    return (res["role"] == "test") & condition_groups(res).isin(groups)


def _version(name, model, ev, train, held, k, stress_scale: float | None = None) -> dict:
    """One row of the history; ``stress_scale`` None: the anchored unit (the anchor row not scored)."""
    r = ev.residuals
    c_tr, n_tr = _chi2(r, _rows(r, train))
    c_ho, n_ho = _chi2(r, _rows(r, held))
    key = model.key() if stress_scale is None else f"{model.key()}-stress{stress_scale:.6g}"
    return {"version": name, "model_key": key, "stress_scale": stress_scale,
            "effects": ",".join(model.names()[3:]) or "-",
            "k": k, "n_train": n_tr, "chi2_train": c_tr, "chi2_per_dof_train": c_tr / max(n_tr, 1),
            "n_held_out": n_ho, "chi2_per_dof_held_out": c_ho / n_ho if n_ho else float("nan"),
            "AIC": c_tr + 2 * k, "BIC": c_tr + k * math.log(max(n_tr, 1)), "model": json.dumps(model.to_dict())}


def _append_history(out: Path, versions) -> pd.DataFrame:
    path = out / HISTORY
    old = pd.read_csv(path) if path.exists() else pd.DataFrame()
    rows = old.to_dict(orient="records")
    for v in versions:
        if any(r["model_key"] == v["model_key"] for r in rows):
            continue
        accepted = [r for r in rows if r.get("accepted") in (True, "True", 1)]
        if not accepted:
            v.update(accepted=True, decision="first version: the reference")
        else:
            ref = accepted[-1]
            d_bic = v["BIC"] - ref["BIC"]
            ho_ref, ho = ref["chi2_per_dof_held_out"], v["chi2_per_dof_held_out"]
            drop = (ho_ref - ho) / ho_ref if ho_ref and math.isfinite(ho_ref) and math.isfinite(ho) else float("nan")
            ok = d_bic < -BIC_DROP and drop > HELD_OUT_DROP
            blind_spot = ""
            if not ok and math.isfinite(ho) and abs(ho - ho_ref) <= 1e-9 * abs(ho_ref) \
                    and v["chi2_train"] != ref["chi2_train"]:
                blind_spot = ("; the held-out rows did not move at all with this change (identical chi^2), so "
                              "the held-out check cannot test it: hold out a condition it moves (--holdout "
                              "COLUMN=VALUE)")
            v.update(accepted=bool(ok), decision=f"BIC {d_bic:+.1f} vs {ref['version']}, held-out chi^2/dof "
                                                 f"{ho_ref:.3g} -> {ho:.3g} ({100 * drop:+.0f} % fall): "
                                                 + ("accepted" if ok else "refused") + blind_spot)
        rows.append(v)
    df = pd.DataFrame(rows)
    df.to_csv(path, index=False)
    return df


def _plot_history(history: pd.DataFrame, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.6))
    x = np.arange(len(history))
    ax.plot(x, history["chi2_per_dof_train"], "o-", label="training conditions")
    ax.plot(x, history["chi2_per_dof_held_out"], "s--", label="held-out conditions")
    ax.axhline(1.0, color="grey", lw=0.8, ls=":", label="noise level (chi²/dof = 1)")
    ax.set_xticks(x, [f"{v.replace(' + ', chr(10) + '+ ')}\n({'accepted' if a in (True, 'True') else 'refused'})"
                      for v, a in zip(history["version"], history["accepted"])], fontsize=7)
    ax.set_yscale("log")
    ax.set_ylabel("chi² per degree of freedom")
    ax.set_title("Calibration history: the error per model version")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
