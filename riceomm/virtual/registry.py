"""Virtual lab tests as protocols: the registry, parameter checking and the sweep runner.

A virtual-test protocol is a ``protocols/*.toml`` file with ``kind = "<test>"`` (a key of
:data:`VIRTUAL_TESTS`), a ``[run]`` table of the test's parameters, an optional ``[sweep]`` and
``[scale.NAME]`` overrides, as for the compression protocols. ``seeds = [1, 2, ...]`` in ``[run]``
runs every sweep point once per seed (replicates); ``--seed`` on the command line runs one seed.

:func:`run_virtual_protocol` writes ``OUT/NAME[-SCALE]/``:

``observables.csv``
    one row per observable, sweep point and seed: ``observable, value, unit, seed, point`` and
    one column per swept parameter, its unit in the name (``epsilon [epsilon]``,
    ``preload [epsilon/sigma]``; ``fill_mass_g`` and ``speed_mm_s`` carry theirs already).
``run.json``
    the protocol, scale, engine settings, versions and every point's full parameters.
``POINT/seedN/``
    each test's own files (curves, traces, ``result.json``); a finished point with the same
    parameters is reused when the command is run again.

Each test is ``function(params, out_dir, engine, log, model=Model, **kw) -> list of {"observable",
"value", "unit"}`` with a ``PARAMS`` table ``name -> Parameter`` (default, unit, meaning, bounds). The physics is the
``model`` (``riceomm.effects.Model``): the protocol's K, epsilon, cutoff (run or swept) and its
``[[effects]]``; every test builds its System from the whole model and adds its apparatus on top.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import openmm
import pandas as pd

from .. import __version__
from ..effects import Model
from ..effects.registry import get as registry_get
from ..io import atomic_write_json

#: The base model's parameters, which a virtual-test protocol may set or sweep, and their units.
MODEL_KEYS = ("K", "epsilon", "cutoff")
MODEL_UNITS = {"K": "epsilon/rad^2", "epsilon": "epsilon", "cutoff": "sigma"}
#: Columns of observables.csv, before the swept parameters.
BASE_COLUMNS = ["observable", "value", "unit", "seed", "point", "model_key"]


from . import adhesion as _adhesion, molding as _molding, single_grain as _single_grain
from .adhesion import PARAMS as _ADHESION_PARAMS, adhesion_test
from .molding import PARAMS as _MOLDING_PARAMS, molding_test
from .params import resolve
from .single_grain import PARAMS as _SINGLE_GRAIN_PARAMS, single_grain_test

#: kind -> function(params, out_dir, engine, log, **kw) -> list of observable rows.
VIRTUAL_TESTS = {"single_grain": single_grain_test, "adhesion": adhesion_test, "molding": molding_test}
#: kind -> parameter table name -> (default, unit, meaning).
PARAM_TABLES = {"single_grain": _SINGLE_GRAIN_PARAMS, "adhesion": _ADHESION_PARAMS, "molding": _MOLDING_PARAMS}
#: kind -> the test module's METHOD_VERSION (1: the method of every run made before versions existed).
METHOD_VERSIONS = {"single_grain": _single_grain.METHOD_VERSION, "adhesion": _adhesion.METHOD_VERSION,
                   "molding": _molding.METHOD_VERSION}


def param_table(kind: str) -> dict:
    """``PARAMS`` of a test: name -> Parameter."""
    if kind not in PARAM_TABLES:
        raise ValueError(f"kind={kind!r} is not a virtual test; known: compression, {', '.join(sorted(PARAM_TABLES))}")
    return PARAM_TABLES[kind]


def column_name(name: str, unit: str) -> str:
    """``name [unit]`` unless the unit is dimensionless or already in the name (``fill_mass_g``)."""
    return f"{name} [{unit}]" if unit and not name.endswith("_" + unit.replace("/", "_")) else name


def _swept_column(k, table) -> str:
    if "." in k:  # an effect's parameter: its declared unit
        typ, _, name = k.partition(".")
        par = registry_get(typ).parameters.get(name)
        return column_name(k, par.unit if par is not None and par.unit != "1" else "")
    unit = table[k].unit if k in table else MODEL_UNITS[k]
    return column_name(k, unit)


def _json_clean(x):
    if isinstance(x, dict):
        return {k: _json_clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_clean(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return None if not math.isfinite(float(x)) else float(x)
    if isinstance(x, np.integer):
        return int(x)
    return x


def run_virtual_point(kind: str, params: dict, out_dir, engine, log=print, model: Model | None = None,
                      **kw) -> list[dict]:
    """Run (or reuse) one test point of ``model`` into ``out_dir``; returns its observable rows.

    A finished point is reused only when its parameters, engine settings and model (hash and
    effects) are the same; a folder of another model is an error, not a silent rerun."""
    fn = VIRTUAL_TESTS[kind]
    model = model or Model()
    out = Path(out_dir)
    done = out / "point.json"
    clean = _json_clean(params)
    if done.exists():
        old = json.loads(done.read_text())
        if old.get("model_key", Model().key()) != model.key():
            raise ValueError(f"{out} holds a {kind} point of another model ({old.get('model')}); "
                             "choose another output folder")
        if old.get("params") == clean and old.get("engine") == engine.to_dict() and old.get("status") == "done":
            log(f"{out}: already done, reusing")
            return [{**r, "value": np.nan if r["value"] is None else r["value"]} for r in old["rows"]]
    out.mkdir(parents=True, exist_ok=True)
    rows = fn(dict(params), out, engine, log, model=model, **kw)
    atomic_write_json(done, {"kind": kind, "params": clean, "engine": engine.to_dict(), "model": model.to_dict(),
                             "model_key": model.key(), "effects": model.names(), "status": "done",
                             "rows": _json_clean(rows)})
    return rows


def run_virtual_protocol(proto, out_root, engine, seed=None, overrides=None, only=None, log=print) -> pd.DataFrame:
    """Run every sweep point (and replicate seed) of a virtual-test protocol; returns observables (DataFrame)."""
    kind = proto.kind
    table = param_table(kind)
    model_keys = set(MODEL_KEYS)
    points = proto.point_params(None, overrides)
    if only:
        for k in only:
            if k not in proto.sweep:
                raise ValueError(f"--only {k}: {k!r} is not swept by {proto.name} (swept: {', '.join(proto.sweep)})")
        points = [(lab, p) for lab, p in points
                  if all(any(abs(float(p[k]) - v) < 1e-12 for v in vs) for k, vs in only.items())]
        if not points:
            raise ValueError(f"--only {only}: no sweep point of {proto.name} matches")
    swept = [k for k in proto.sweep]
    for k in swept:
        if k not in table and k != "seeds" and k not in model_keys and "." not in k:
            raise ValueError(f"{proto.path}: swept parameter {k!r} is not a parameter of the {kind!r} test; "
                             f"known: {sorted(table)}")
    runs = virtual_runs(proto, points, seed)  # every run's parameters checked before anything is written
    out = Path(out_root) / (proto.name if proto.scale == "full" else f"{proto.name}-{proto.scale}")
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "run.json", _json_clean({
        "protocol": proto.name, "kind": kind, "title": proto.title, "scale": proto.scale, "path": str(proto.path),
        "sweep": {**proto.sweep, "mode": proto.mode}, "engine": engine.to_dict(), "riceomm_version": __version__,
        "openmm_version": openmm.__version__,
        "parameters": {f"{lab}/seed{s}": resolve(table, p, kind) for lab, s, p, _m, _pt in runs},
        "models": {f"{lab}/seed{s}": {"key": m.key(), **m.to_dict()} for lab, s, _p, m, _pt in runs},
        "plugins": proto.plugins,
        "units": {name: par.unit for name, par in table.items()},
        "reduced_units": "sigma, epsilon, tau, bead mass; OpenMM: 1 sigma = 1 nm, 1 epsilon = 1 kJ/mol, "
                         "1 mass = 1 Da, 1 tau = 1 ps"}))
    log(f"{proto.title}, scale {proto.scale}: {len(runs)} run(s) of virtual test {kind!r} -> {out}")
    rows = []
    for label, s, p, model, point in runs:
        got = run_virtual_point(kind, p, out / label / f"seed{s}", engine, log, model=model,
                                packing_cache=Path(out_root) / "packings", system=proto.system)
        for r in got:
            row = {"observable": r["observable"], "value": r["value"], "unit": r["unit"], "seed": s, "point": label,
                   "model_key": model.key()}
            for k in swept:
                row[_swept_column(k, table)] = getattr(model, k) if k in model_keys else point[k]
            rows.append(row)
    cols = BASE_COLUMNS + [_swept_column(k, table) for k in swept]
    df = pd.DataFrame(rows, columns=cols)
    df.to_csv(out / "observables.csv", index=False)
    log(f"wrote {out / 'observables.csv'} ({len(df)} rows)")
    return df


def virtual_runs(proto, points, seed=None) -> list[tuple]:
    """(label, seed, params, model, point) of every run of a virtual-test protocol's ``points``
    (``Protocol.point_params``): each point once per replicate seed, parameters checked."""
    kind = proto.kind
    table = param_table(kind)
    runs = []
    for label, params in points:
        params = dict(params)
        seeds = params.pop("seeds", None)
        if seed is not None:
            seeds = [seed]
        elif seeds is None:
            seeds = [params.get("seed", table["seed"].default if "seed" in table else 1)]
        if isinstance(seeds, (int, float)):
            seeds = [seeds]
        point = dict(params)
        model = proto.model(params, label)  # takes the model's keys out of params
        for s in seeds:
            p = {**params, "seed": int(s)}
            try:  # fail early, before any run
                resolve(table, p, kind)
            except ValueError as exc:
                raise ValueError(f"{proto.path}: {exc}") from None
            runs.append((label, int(s), p, model, point))
    return runs
