"""A sweep's runs as tasks: plain dicts that travel to Dask workers, and the function a worker runs.

A task holds everything to replay its run (the RunConfig or the virtual test's parameters and
model, the engine settings, the plugin files) and its identity ``run_id``: a hash of what
determines the result (the physics, the seed, the engine settings except platform and threads),
so the same run asked twice is one row in the catalog and one folder.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import socket
import time
from pathlib import Path

import numpy as np

from .. import platforms
from ..effects import Model, load_plugins
from ..effects.registry import loaded_plugin_files
from ..engine import EngineSettings, SimulationBlewUpError
from ..protocols.compression import RunConfig, run_compression
from ..protocols.integrity import FolderLock, RunBusyError, sha256_file
from ..virtual.registry import METHOD_VERSIONS, _json_clean, run_virtual_point, virtual_runs

#: Strains [1] at which a compression run's summary reports the stress.
SUMMARY_STRAINS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7)
#: Result files whose sha256 the catalog keeps, per kind of run.
RESULT_FILES = {"compression": ("frames.csv", "run.json"), "virtual": ("point.json",)}


def _hash(obj) -> str:
    return hashlib.sha1(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


def compression_task(cfg: RunConfig, out_dir, packing_cache, sweep: str, label: str, params: dict | None = None,
                     plugins=None) -> dict:
    """A compression run as a task (``params``: what the catalog lists as its parameters)."""
    return {"run_id": _hash(cfg.physics_dict()), "kind": "compression", "sweep": sweep,  # method included
            "label": label, "seed": cfg.seed, "model_key": cfg.model.key(),
            "params": _json_clean({**(params or {}), "seed": cfg.seed, "packing_seed": cfg.packing.seed}),
            "config": cfg.to_dict(), "out_dir": str(out_dir), "packing_cache": str(packing_cache),
            "plugins": loaded_plugin_files() if plugins is None else list(plugins)}


def virtual_task(kind: str, params: dict, model: Model, engine: EngineSettings, out_dir, sweep: str, label: str,
                 kwargs: dict | None = None, point: dict | None = None, plugins=None) -> dict:
    """A virtual-test point as a task; ``kwargs`` (packing_cache, system) go to the test function. Its
    run id hashes the test, its parameters, the model, the engine's physics and the test's
    ``METHOD_VERSION`` (above 1), so a changed method does not reuse the runs of the old one."""
    clean = _json_clean(params)
    kwargs = {k: str(v) for k, v in (kwargs or {}).items()}
    ident = {"kind": kind, "params": clean, "model": model.to_dict(), "kwargs": {k: v for k, v in kwargs.items()
                                                                                 if k != "packing_cache"},
             "engine": engine.physics_dict()}
    version = METHOD_VERSIONS[kind]
    if version != 1:  # version 1 leaves the id as it was before versions existed (those runs stay reusable)
        ident["method_version"] = version
    return {"run_id": _hash(ident), "kind": kind, "sweep": sweep, "label": label, "seed": int(params.get("seed", 0)),
            "model_key": model.key(), "params": _json_clean({**(point or {}), "seed": params.get("seed", 0)}),
            "test_params": clean, "model": model.to_dict(), "kwargs": kwargs, "engine": engine.to_dict(),
            "out_dir": str(out_dir), "plugins": loaded_plugin_files() if plugins is None else list(plugins)}


def compression_tasks(proto, out: Path, engine: EngineSettings, seed=None, overrides=None, plugins=()) -> list[dict]:
    tasks = []
    for cfg, (point, _s) in zip(proto.configs(engine, seed, overrides), proto.run_points(seed)):
        label = cfg.name.rsplit("_seed", 1)[0] if _s is not None else cfg.name
        tasks.append(compression_task(cfg, out / label / f"seed{cfg.seed}", out / "packings", proto.name, label,
                                      point, plugins))
    return tasks


def virtual_tasks(proto, out: Path, engine: EngineSettings, seed=None, overrides=None, plugins=()) -> list[dict]:
    return [virtual_task(proto.kind, params, model, engine, out / label / f"seed{s}", proto.name, label,
                         {"packing_cache": out / "packings", "system": proto.system}, point, plugins)
            for label, s, params, model, point in virtual_runs(proto, proto.point_params(None, overrides), seed)]


def build_tasks(proto, out: Path, engine: EngineSettings, seed=None, overrides=None, plugins=()) -> list[dict]:
    """Every run of a protocol (compression or virtual test) as a task; ids are unique."""
    make = compression_tasks if proto.kind == "compression" else virtual_tasks
    tasks = make(proto, Path(out), engine, seed, overrides, [*proto.plugins, *plugins])
    seen = {}
    for t in tasks:
        if t["run_id"] in seen:
            raise ValueError(f"{proto.path}: points {seen[t['run_id']]!r} and {t['label']!r} (seed {t['seed']}) are "
                             "the same run; a sweep lists each run once")
        seen[t["run_id"]] = t["label"]
    return tasks


def result_files(task) -> tuple[str, ...]:
    return RESULT_FILES["compression" if task["kind"] == "compression" else "virtual"]


def checksums(task) -> dict:
    out = Path(task["out_dir"])
    return {name: sha256_file(out / name) for name in result_files(task)}


def compression_summary(frames) -> list[dict]:
    """Summary observables of a frame table: stress at SUMMARY_STRAINS (linear interpolation; NaN
    where not reached), peak stress, final strain, mean kinetic temperature, final coordination."""
    strain = frames["strain"].to_numpy(float)
    stress = frames["stress_zz [epsilon/sigma^3]"].to_numpy(float)
    rows = []
    for e in SUMMARY_STRAINS:
        v = float(np.interp(e, strain, stress)) if strain.size and strain[-1] >= e else math.nan
        rows.append({"observable": f"stress_zz_at_strain_{e:g}", "value": v, "unit": "epsilon/sigma^3"})
    rows += [{"observable": "stress_zz_max", "value": float(stress.max()), "unit": "epsilon/sigma^3"},
             {"observable": "final_strain", "value": float(strain[-1]), "unit": "1"},
             {"observable": "kinetic_temperature_mean",
              "value": float(frames["kinetic_temperature [epsilon/k_B]"].mean()), "unit": "epsilon/k_B"},
             {"observable": "coordination_number_final", "value": float(frames["coordination_number"].iloc[-1]),
              "unit": "1"}]
    return _json_clean(rows)


def _quiet(*_a, **_k):
    pass


def execute(task: dict, lock_wait_s: float = 600.0) -> dict:
    """Run one task (in a Dask worker or in-process) and return its result dict: ``status`` done or
    failed, ``summary`` rows, ``checksums``, times, host, platform, threads, ``error``. User-level
    failures (a blow-up, bad parameters) come back as failed results and are not retried; an error
    of the machinery propagates so that Dask retries the task on another worker."""
    started = time.time()
    base = {"run_id": task["run_id"], "started_at": started, "host": f"{socket.gethostname()}/pid{os.getpid()}",
            "pid": os.getpid()}
    load_plugins(task["plugins"])
    out = Path(task["out_dir"])
    deadline = time.monotonic() + lock_wait_s
    while True:  # a run folder held by an orphaned worker of a killed sweep: wait for it
        try:
            with FolderLock(out):
                pass
            break
        except RunBusyError:
            if time.monotonic() > deadline:
                raise
            time.sleep(2.0)
    first_context = len(platforms.CHOSEN)
    try:
        if task["kind"] == "compression":
            cfg = RunConfig.from_dict(task["config"])
            eng = cfg.engine
            frames = run_compression(cfg, out, packing_cache=task["packing_cache"], log=_quiet, progress=False)
            summary = compression_summary(frames)
        else:
            eng = EngineSettings(**task["engine"])
            model = Model.from_dict(task["model"], f"task {task['label']}")
            kw = dict(task["kwargs"])
            if "packing_cache" in kw:
                kw["packing_cache"] = Path(kw["packing_cache"])
            rows = run_virtual_point(task["kind"], dict(task["test_params"]), out, eng, _quiet, model=model, **kw)
            summary = _json_clean([{"observable": r["observable"], "value": r["value"], "unit": r["unit"]}
                                   for r in rows])
    except (SimulationBlewUpError, ValueError) as exc:
        last = _last_good_frame(out)
        asked = task["config"]["engine"] if task["kind"] == "compression" else task["engine"]
        return {**base, "status": "failed", "finished_at": time.time(), "platform": asked.get("platform"),
                "threads": asked.get("threads"), "error": f"{type(exc).__name__}: {exc} [last good frame: {last or 'none written'}]"}
    used = sorted(set(platforms.CHOSEN[first_context:])) or [eng.platform]  # none: every result was reused
    return {**base, "status": "done", "finished_at": time.time(), "platform": "+".join(used),
            "threads": eng.threads, "summary": summary, "checksums": checksums(task), "error": None}


def _last_good_frame(out: Path) -> str | None:
    csv = out / "frames.csv"
    if not csv.exists():
        return None
    try:
        lines = csv.read_text().strip().splitlines()
        if len(lines) < 2:
            return None
        header, last = lines[0].split(","), lines[-1].split(",")
        row = dict(zip(header, last))
        return f"step {row.get('step')}, strain {row.get('strain')}"
    except OSError:
        return None
