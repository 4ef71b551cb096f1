"""The sweep driver: every run of a protocol through Dask, recorded in the folder's catalog.

By default a Dask ``LocalCluster`` on this machine, one single-threaded worker process per core,
each run on ``threads_per_run`` OpenMM threads (1: the cores are not oversubscribed, and a run is
bitwise reproducible); with ``scheduler="tcp://HOST:PORT"`` the same tasks go to that cluster
(its workers must see the sweep folder and have riceomm installed).

Surviving faults: the folder is locked (a second sweep into it is refused); the catalog is
written by the driver only, in transactions; a finished run is skipped only if its result files
still have the checksums the catalog holds (otherwise they are moved aside and it runs again);
runs resume from their checkpoints; a worker that dies is replaced by the cluster and its task
retried up to ``retries`` times; a run that blows up is marked failed with the reason and the
sweep goes on.
"""

from __future__ import annotations

import json
import logging
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

from ..engine import EngineSettings
from ..kernels import plugin
from ..protocols.compression import RUN_FILES
from ..protocols.integrity import FolderLock, check_writable_folder, quarantine, sha256_file
from ..protocols.sweep import Protocol
from .catalog import Catalog
from .tasks import build_tasks, execute, result_files


def verify_done(row: dict, task: dict) -> str | None:
    """Why a run the catalog holds as done cannot be reused (missing or changed files), or None."""
    want = json.loads(row["checksums"] or "{}")
    out = Path(task["out_dir"])
    for name in result_files(task):
        if not (out / name).exists():
            return f"{name} is missing"
        if want.get(name) != sha256_file(out / name):
            return f"{name} differs from the catalog's checksum"
    return None


class SweepProgress:
    """Runs finished of the total: a bar in a terminal, one line per run otherwise."""

    def __init__(self, total: int, label: str, enabled=True, stream=None):
        self.total, self.label, self.enabled = total, label, enabled
        self.stream = stream or sys.stderr
        self.tty = enabled and hasattr(self.stream, "isatty") and self.stream.isatty()
        self.done = self.failed = 0
        self.t0 = time.monotonic()

    def update(self, task: dict, result: dict, log) -> None:
        ok = result["status"] == "done"
        self.done += ok
        self.failed += not ok
        n = self.done + self.failed
        wall = (result.get("finished_at") or 0) - (result.get("started_at") or 0)
        line = (f"[{n}/{self.total}] {task['label']} seed {task['seed']}: {result['status']}"
                + (f" in {wall:.1f} s" if ok else f" ({result.get('error')})"))
        if self.tty:
            bar = "#" * int(30 * n / max(self.total, 1))
            self.stream.write(f"\r[{bar:<30}] {n}/{self.total} runs, {self.failed} failed, "
                              f"{time.monotonic() - self.t0:.0f} s  ")
            self.stream.flush()
            if not ok:
                self.stream.write("\n" + line + "\n")
        elif self.enabled:
            log(line)

    def close(self):
        if self.tty:
            self.stream.write("\n")


def make_client(scheduler: str | None, workers: int | None):
    """A Dask client: of a LocalCluster with ``workers`` single-threaded processes, or of ``scheduler``."""
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise ValueError(f"--scheduler {scheduler}: cannot reach the Dask scheduler ({exc})") from None
    cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=logging.ERROR)
    return Client(cluster)


def run_sweep(name: str, out, scale: str = "full", engine: EngineSettings | None = None, workers: int | None = None,
              threads_per_run: int = 1, scheduler: str | None = None, retries: int = 2, seed=None, overrides=None,
              plugins=(), progress: bool = True, log=print, client=None):
    """Run every missing run of protocol ``name`` into the sweep folder ``out``; returns the catalog's
    results table (pandas, one row per run and summary observable)."""
    if workers is not None and workers < 1:
        raise ValueError(f"--workers {workers}: at least one worker is needed")
    if threads_per_run < 1:
        raise ValueError(f"--threads-per-run {threads_per_run}: at least one thread is needed")
    if retries < 0:
        raise ValueError(f"--retries {retries}: must be >= 0")
    out = check_writable_folder(out)
    from ..effects import load_plugins

    load_plugins(plugins)
    proto = Protocol(name, scale)
    engine = replace(engine or EngineSettings(), threads=threads_per_run)
    tasks = build_tasks(proto, out, engine, seed, overrides, [str(Path(p).resolve()) for p in plugins])
    with FolderLock(out, "sweep"):
        cat = Catalog(out)
        todo = []
        for t in tasks:
            cat.add(t["run_id"], t["sweep"], t["kind"], t["label"], t["seed"], t["model_key"], t["params"], t["out_dir"])
            row = cat.get(t["run_id"])
            if row["status"] == "done":
                problem = verify_done(row, t)
                if problem is None:
                    continue
                quarantine(t["out_dir"], RUN_FILES + ("point.json",), f"catalog check: {problem}", log)
                cat.reset(t["run_id"], problem)
            todo.append(t)
        log(f"sweep {proto.name} (scale {scale}): {len(tasks)} run(s), {len(tasks) - len(todo)} already done, "
            f"{len(todo)} to run -> {out}")
        if todo:
            plugin.available()  # build the C++ kernels once here, not in every worker at once
            own = client is None
            client = client or make_client(scheduler, workers)
            try:
                _submit_all(client, cat, todo, retries, SweepProgress(len(todo), proto.name, progress), log)
            finally:
                if own:
                    cluster = getattr(client, "cluster", None)
                    client.close()
                    if cluster is not None:
                        cluster.close()
        counts = cat.counts()
        log(f"sweep {proto.name}: {counts['done']} done, {counts['failed']} failed "
            f"(python -m riceomm sweep status {out})")
        results = cat.results(proto.name)
        cat.close()
    return results


def _submit_all(client, cat: Catalog, todo, retries: int, bar: SweepProgress, log) -> None:
    from distributed import as_completed

    futures = {}
    for t in todo:
        cat.mark_submitted(t["run_id"])
        fut = client.submit(execute, t, key=f"riceomm-{t['run_id']}-{time.time_ns()}", pure=False, retries=retries)
        futures[fut] = t
    try:
        for fut in as_completed(futures):
            t = futures[fut]
            try:
                res = fut.result()
            except Exception as exc:  # the machinery failed after its retries (a worker died each time, ...)
                res = {"status": "failed", "error": f"{type(exc).__name__}: {exc} (after {retries} retries)",
                       "finished_at": time.time()}
            if res["status"] == "done":
                cat.mark_done(t["run_id"], res)
            else:
                cat.mark_failed(t["run_id"], res["error"], res)
            bar.update(t, res, log)
    finally:
        bar.close()
