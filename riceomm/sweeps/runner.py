"""The sweep driver: every run of a protocol through Dask, recorded in the folder's catalog.

By default a Dask ``LocalCluster`` on this machine, one single-threaded worker process per core,
each run on ``threads_per_run`` OpenMM threads (1: the cores are not oversubscribed, and a run is
bitwise reproducible); with ``scheduler="tcp://HOST:PORT"`` the same tasks go to that cluster
(its workers must see the sweep folder and have riceomm installed).

Surviving faults: the folder is locked (a second sweep into it is refused); the catalog is
written by the driver only, in transactions; a finished run is skipped only if its result files
still have the checksums the catalog holds (otherwise they are moved aside and it runs again);
runs resume from their checkpoints; a worker that dies is replaced by the cluster and its task
retried up to ``retries`` times; a cluster left with no worker for ``no_worker_timeout_s`` is
restarted (a LocalCluster) or its waiting runs are marked failed with the reason (resumable); a
run that blows up is marked failed with the reason and the sweep goes on.
"""

from __future__ import annotations

import json
import logging
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

from ..effects import load_plugins
from ..engine import EngineSettings
from ..kernels import plugin
from ..protocols.compression import RUN_FILES
from ..protocols.integrity import FolderLock, changed_file, check_writable_folder, quarantine, sha256_file
from ..protocols.sweep import Protocol
from .catalog import Catalog
from .tasks import build_tasks, execute, result_files
from .watch import WorkerWatch


def verify_done(row: dict, task: dict) -> str | None:
    """Why a run the catalog holds as done cannot be reused (missing or changed files), or None."""
    want = json.loads(row["checksums"] or "{}")
    out = Path(task["out_dir"])
    for name in result_files(task):
        if not (out / name).exists():
            return f"{name} is missing"
        if want.get(name) != sha256_file(out / name):
            return f"{name} differs from the catalog's checksum"
    if "run.json" in result_files(task):  # and the run's own sums (trajectory.h5 since 2026-12-22)
        sums = json.loads((out / "run.json").read_text()).get("sha256") or {}
        bad = changed_file(out, {n: sha for n, sha in sums.items() if n not in want})
        if bad:
            return f"{bad} is missing or differs from run.json's checksum"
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
    """A Dask client: of a LocalCluster with ``workers`` single-threaded processes, or of ``scheduler``.
    The C++ kernels are built here first, once, not by every worker at once."""
    from distributed import Client, LocalCluster

    plugin.available()
    if scheduler:
        try:
            return Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise ValueError(f"--scheduler {scheduler}: cannot reach the Dask scheduler ({exc})") from None
    cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                           dashboard_address=":0", silence_logs=logging.ERROR)
    return Client(cluster)


def close_client(client) -> None:
    """Close a client and, if it started one, its LocalCluster."""
    cluster = getattr(client, "cluster", None)
    client.close()
    if cluster is not None:
        cluster.close()


class local_client:
    """``with local_client(n) as client``: a LocalCluster client of ``n`` single-threaded workers, or
    None for ``n == 0`` (tasks then run in this process)."""

    def __init__(self, workers: int, scheduler: str | None = None):
        if workers < 0:
            raise ValueError(f"--workers {workers}: must be >= 0 (0: in this process)")
        self.workers, self.scheduler, self.client = workers, scheduler, None

    def __enter__(self):
        if self.workers or self.scheduler:
            self.client = make_client(self.scheduler, self.workers or None)
        return self.client

    def __exit__(self, *exc):
        if self.client is not None:
            close_client(self.client)


class TaskRunner:
    """Runs tasks (``riceomm.sweeps.tasks``) through the sweep engine: each recorded in the catalog of
    ``folder``, a finished one reused only if its files still have the catalog's checksums, the
    others run on a Dask ``client`` (or a LocalCluster of ``workers`` processes started on first
    use) or, with ``workers=0`` and no client, one after another in this process. The folder is
    locked while tasks run. The sweeps, the comparison and the diagnosis loop all run through it."""

    def __init__(self, folder, client=None, workers: int | None = 0, scheduler: str | None = None,
                 retries: int = 2, progress: bool = False, log=print, no_worker_timeout_s: float = 600.0):
        if workers is not None and workers < 0:
            raise ValueError(f"--workers {workers}: must be >= 0 (0: in this process)")
        if retries < 0:
            raise ValueError(f"--retries {retries}: must be >= 0")
        self.folder = check_writable_folder(folder)
        self.client, self.workers, self.scheduler = client, workers, scheduler
        if not no_worker_timeout_s > 0:
            raise ValueError(f"--no-worker-timeout {no_worker_timeout_s}: must be > 0 s")
        self.retries, self.progress, self.log = retries, progress, log
        self.no_worker_timeout_s = no_worker_timeout_s
        self._own_client = False

    def run(self, tasks: list[dict], name: str = "tasks") -> list[dict]:
        """Results of ``tasks`` in their order (``status`` done or failed, ``summary``, ``error``)."""
        with FolderLock(self.folder, "sweep"):
            cat = Catalog(self.folder)
            try:
                todo = []
                for t in tasks:
                    cat.add(t["run_id"], t["sweep"], t["kind"], t["label"], t["seed"], t["model_key"], t["params"],
                            t["out_dir"])
                    row = cat.get(t["run_id"])
                    if row["status"] == "done":
                        problem = verify_done(row, t)
                        if problem is None:
                            continue
                        quarantine(t["out_dir"], RUN_FILES + ("point.json",), f"catalog check: {problem}", self.log)
                        cat.reset(t["run_id"], problem)
                    todo.append(t)
                self.log(f"{name}: {len(tasks)} run(s), {len(tasks) - len(todo)} already done, {len(todo)} to run "
                         f"-> {self.folder}")
                if todo:
                    bar = SweepProgress(len(todo), name, self.progress)
                    if self.client is None and self.workers == 0 and not self.scheduler:
                        _run_here(cat, todo, bar, self.log)
                    else:
                        if self.client is None:
                            self.client, self._own_client = make_client(self.scheduler, self.workers), True
                        _submit_all(self.client, cat, todo, self.retries, bar, self.log, self.no_worker_timeout_s)
                out = []
                for t in tasks:
                    row = cat.get(t["run_id"])
                    out.append({"run_id": t["run_id"], "status": row["status"], "error": row["error"],
                                "summary": json.loads(row["summary"] or "[]"), "out_dir": t["out_dir"]})
                return out
            finally:
                cat.close()

    def close(self):
        if self._own_client and self.client is not None:
            close_client(self.client)
            self.client, self._own_client = None, False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def run_sweep(name: str, out, scale: str = "full", engine: EngineSettings | None = None, workers: int | None = None,
              threads_per_run: int = 1, scheduler: str | None = None, retries: int = 2, seed=None, overrides=None,
              plugins=(), progress: bool = True, log=print, client=None, replicates: int | None = None,
              no_worker_timeout_s: float = 600.0):
    """Run every missing run of protocol ``name`` into the sweep folder ``out``; returns the catalog's
    results table (pandas, one row per run and summary observable)."""
    if workers is not None and workers < 1:
        raise ValueError(f"--workers {workers}: at least one worker is needed")
    if threads_per_run < 1:
        raise ValueError(f"--threads-per-run {threads_per_run}: at least one thread is needed")
    if not no_worker_timeout_s > 0:  # before the folder is made
        raise ValueError(f"--no-worker-timeout {no_worker_timeout_s}: must be > 0 s")
    out = check_writable_folder(out)
    load_plugins(plugins)
    proto = Protocol(name, scale)
    if replicates is not None:
        if replicates < 1 or seed is not None:
            raise ValueError(f"--replicates {replicates}: must be >= 1 and not given with --seed")
        proto.design.seeds = list(range(1, replicates + 1))
    engine = replace(engine or EngineSettings(), threads=threads_per_run)
    tasks = build_tasks(proto, out, engine, seed, overrides, [str(Path(p).resolve()) for p in plugins])
    with TaskRunner(out, client=client, workers=workers, scheduler=scheduler, retries=retries, progress=progress,
                    log=log, no_worker_timeout_s=no_worker_timeout_s) as runner:
        runner.run(tasks, f"sweep {proto.name} (scale {scale})")
    cat = Catalog(out)
    counts = cat.counts()
    log(f"sweep {proto.name}: {counts['done']} done, {counts['failed']} failed "
        f"(python -m riceomm sweep status {out})")
    results = cat.results(proto.name)
    cat.close()
    return results


def _run_here(cat: Catalog, todo, bar: SweepProgress, log) -> None:
    """Tasks one after another in this process (no retries: an error of the machinery propagates)."""
    try:
        for t in todo:
            cat.mark_submitted(t["run_id"])
            _record(cat, t, execute(t, lock_wait_s=0.0), bar, log)
    finally:
        bar.close()


def _record(cat: Catalog, task: dict, res: dict, bar: SweepProgress, log) -> None:
    """A task's result into the catalog and the progress display."""
    if res["status"] == "done":
        cat.mark_done(task["run_id"], res)
    else:
        cat.mark_failed(task["run_id"], res["error"], res)
    bar.update(task, res, log)


def _submit_all(client, cat: Catalog, todo, retries: int, bar: SweepProgress, log, no_worker_timeout_s=600.0,
                poll_s: float = 2.0) -> None:
    """Every task on ``client``; a cluster left with no worker is restarted or, failing that, its
    waiting runs are marked failed with the reason (they resume from their checkpoints next time).
    Futures are polled (not ``distributed.wait``: it waits on the default client, and a lost
    scheduler cancels every future at once, which it raises)."""
    watch = WorkerWatch(client, no_worker_timeout_s, log=log)
    futures = {}
    for t in todo:
        cat.mark_submitted(t["run_id"])
        fut = client.submit(execute, t, key=f"riceomm-{t['run_id']}-{time.time_ns()}", pure=False, retries=retries)
        futures[fut] = t
    pending = list(futures)
    try:
        while pending:
            done = [f for f in pending if f.done()]
            for fut in done:
                _record(cat, futures[fut], _result(fut, retries), bar, log)
            pending = [f for f in pending if f not in done]
            why = watch.check() if pending else None
            if why:
                log(f"giving up {len(pending)} waiting run(s): {why}; run the sweep again to resume them")
                for fut in pending:
                    fut.cancel()
                    _record(cat, futures[fut], {"status": "failed", "error": f"{why} (resumable: run again)",
                                                "finished_at": time.time()}, bar, log)
                pending = []
            elif pending and not done:
                time.sleep(poll_s)
    finally:
        bar.close()


def _result(fut, retries: int) -> dict:
    """A finished future's result, or a failed one saying why the machinery gave it none."""
    if fut.cancelled():  # the scheduler was lost, or the future cancelled from outside
        error = "cancelled by Dask (the scheduler's connection was lost?) (resumable: run again)"
    else:
        try:
            return fut.result()
        except Exception as exc:  # the machinery failed after its retries (a worker died each time, ...)
            error = f"{type(exc).__name__}: {exc} (after {retries} retries)"
    return {"status": "failed", "error": error, "finished_at": time.time()}
