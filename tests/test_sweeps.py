"""Sweeps on a real Dask LocalCluster (two workers): the catalog, reuse, damage, faults, a killed driver,
and the designs (grid, list, Latin hypercube, Sobol, replicate seeds)."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from riceomm.cli import main
from riceomm.engine import EngineSettings
from riceomm.protocols import compression as C
from riceomm.protocols.design import Design, DesignError
from riceomm.protocols.integrity import FolderLock, RunBusyError
from riceomm.protocols.sweep import Protocol
from riceomm.effects import Model
from riceomm.sweeps import Catalog, run_sweep
from riceomm.sweeps import tasks as T
from riceomm.sweeps.runner import close_client, make_client

ROOT = Path(__file__).resolve().parents[1]
FAULTS = ROOT / "tests" / "plugins" / "faults.py"

SYSTEM = """
[grain]
n_beads = 30
[packing]
grid = [2, 2, 2]
seed = 3
compress_time = 1.0
relax_time = 0.5
"""
RUN = """
[run]
K = 100.0
epsilon = 1.0
cutoff = 2.5
free_volume = 0.30
compression_rate = 0.5
total_steps = 400
output_interval = 100
max_strain = 0.5
relax_time = 0.1
packing_seed = 3
"""


def write_protocol(folder: Path, sweep: str, extra: str = "", name="tiny") -> Path:
    (folder / "tiny_system.toml").write_text(SYSTEM)
    path = folder / f"{name}.toml"
    path.write_text(f'name = "{name}"\nsystem = "{folder / "tiny_system.toml"}"\n{extra}\n{RUN}\n[sweep]\n{sweep}\n')
    return path


@pytest.fixture(scope="module")
def client():
    c = make_client(None, 2)
    yield c
    close_client(c)


@pytest.fixture(scope="module")
def packings(tmp_path_factory):
    """The one packing every sweep here uses (packing_seed 3), built once."""
    folder = tmp_path_factory.mktemp("proto")
    proto = Protocol(str(write_protocol(folder, "K = [100.0]")))
    path = tmp_path_factory.mktemp("packings")
    C.get_packing(proto.configs(EngineSettings(platform="CPU", threads=1))[0], path, log=lambda *a: None)
    return path


def sweep_folder(tmp_path, packings) -> Path:
    out = tmp_path / "sweep"
    (out / "packings").mkdir(parents=True)
    for f in packings.iterdir():
        (out / "packings" / f.name).write_bytes(f.read_bytes())
    return out


def quiet(*_a):
    pass


def test_sweep_on_two_workers_fills_the_catalog_and_reuses_only_intact_runs(tmp_path, client, packings):
    proto = write_protocol(tmp_path, "K = [50.0, 100.0]\nseeds = [1, 2]")
    out = sweep_folder(tmp_path, packings)
    res = run_sweep(str(proto), out, client=client, log=quiet, progress=False)
    cat = Catalog(out)
    table = cat.table()
    assert sorted(zip(table["label"], table["seed"])) == [("K100", 1), ("K100", 2), ("K50", 1), ("K50", 2)]
    assert (table["status"] == "done").all() and (table["attempts"] == 1).all()
    # the packing is cached: every run used "auto"'s choice for the model alone, and the catalog says which
    from riceomm.kernels import plugin
    assert set(table["threads"]) == {1} and set(table["platform"]) == {"Reference" if plugin.available() else "CPU"}
    assert len({json.loads(s)["frames.csv"] for s in table["checksums"]}) == 4
    # the results table: tidy, units named, one value per run and observable
    peak = res[res["observable"] == "stress_zz_max"]
    assert len(peak) == 4 and set(peak["unit"]) == {"epsilon/sigma^3"} and np.isfinite(peak["value"]).all()
    # a run of the sweep is the run made in-process: same seed, platform and threads -> the same bytes
    cfg = [c for c in Protocol(str(proto)).configs(EngineSettings(platform="CPU", threads=1)) if c.name == "K50_seed2"][0]
    alone = tmp_path / "alone"
    C.run_compression(cfg, alone, packing_cache=out / "packings", log=quiet, progress=False)
    assert (alone / "frames.csv").read_bytes() == (out / "K50" / "seed2" / "frames.csv").read_bytes()

    # damage after the fact: a truncated frames table, an edited run.json -> those two run again
    csv = out / "K50" / "seed1" / "frames.csv"
    csv.write_text("\n".join(csv.read_text().splitlines()[:3]) + "\n")
    rj = out / "K100" / "seed2" / "run.json"
    rj.write_text(rj.read_text().replace('"status": "done"', '"status": "done", "edited": 1'))
    h5 = out / "K50" / "seed2" / "trajectory.h5"  # not in the catalog's sums: run.json's own
    h5.write_bytes(h5.read_bytes()[:-10])
    run_sweep(str(proto), out, client=client, log=quiet, progress=False)
    table = cat.table().set_index(["label", "seed"])
    assert len(table) == 4 and (table["status"] == "done").all()
    assert table.loc[("K50", 1), "attempts"] == 2 and table.loc[("K100", 2), "attempts"] == 2
    assert table.loc[("K50", 2), "attempts"] == 2 and table.loc[("K100", 1), "attempts"] == 1
    assert list((out / "K50" / "seed1").glob("damaged-*/frames.csv"))  # moved aside, not deleted
    assert list((out / "K50" / "seed2").glob("damaged-*/trajectory.h5"))
    assert len(pd.read_csv(csv)) == 5
    cat.close()


def test_a_second_sweep_into_the_folder_is_refused(tmp_path, packings, capsys):
    proto = write_protocol(tmp_path, "K = [100.0]")
    out = sweep_folder(tmp_path, packings)
    with FolderLock(out, "sweep"):
        with pytest.raises(RunBusyError, match="another riceomm process"):
            run_sweep(str(proto), out, log=quiet, progress=False)
        assert main(["sweep", str(proto), "--out", str(out), "--no-progress"]) == 2
    assert "is writing this sweep" in capsys.readouterr().err
    assert not (out / "catalog.sqlite").exists()


def test_a_blow_up_is_marked_failed_and_a_dead_worker_is_replaced(tmp_path, client, packings, monkeypatch):
    marker = tmp_path / "killed-once"
    client.run(lambda m=str(marker): os.environ.__setitem__("RICEOMM_TEST_KILL_ONCE", m))
    proto = write_protocol(tmp_path, '"Detonator.push" = [0.0, 1000.0]',
                           f'plugins = ["{FAULTS}"]\n[[effects]]\ntype = "Detonator"\n[[effects]]\ntype = "WorkerKiller"')
    out = sweep_folder(tmp_path, packings)
    run_sweep(str(proto), out, client=client, log=quiet, progress=False)
    assert marker.exists()  # a worker died building its run
    table = Catalog(out).table().set_index("label")
    assert table.loc["Detonator.push0", "status"] == "done"  # retried on a live worker
    assert table.loc["Detonator.push1000", "status"] == "failed"
    assert "blew up" in table.loc["Detonator.push1000", "error"]
    assert "last good frame: none written" in table.loc["Detonator.push1000", "error"]  # blew up in the relaxation


def test_a_killed_driver_loses_nothing_and_the_rerun_completes_only_what_is_missing(tmp_path, client, packings):
    proto = write_protocol(tmp_path, "K = [50.0, 75.0, 100.0, 125.0]")
    out = sweep_folder(tmp_path, packings)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.Popen([sys.executable, "-m", "riceomm", "sweep", str(proto), "--out", str(out), "--workers", "1",
                          "--no-progress"], env=env, start_new_session=True, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    done = 0
    while time.monotonic() - t0 < 120 and done < 1:
        time.sleep(0.5)
        if (out / "catalog.sqlite").exists():
            try:
                done = Catalog(out).counts()["done"]
            except Exception:  # the driver may be creating it
                done = 0
    os.killpg(p.pid, signal.SIGKILL)
    p.wait()
    assert done >= 1
    before = Catalog(out).table().set_index("label")
    finished = set(before.index[before["status"] == "done"])
    run_sweep(str(proto), out, client=client, log=quiet, progress=False)
    after = Catalog(out).table().set_index("label")
    assert len(after) == 4 and (after["status"] == "done").all()
    for label in finished:  # not run again
        assert after.loc[label, "attempts"] == 1
        assert after.loc[label, "finished_at"] == before.loc[label, "finished_at"]


# ---- designs ---------------------------------------------------------------------------------------

def wait_for_workers(client, n, timeout_s=60.0):
    t0 = time.monotonic()
    while len(client.nthreads()) != n:
        assert time.monotonic() - t0 < timeout_s, f"{len(client.nthreads())} workers, {n} wanted"
        time.sleep(0.2)


def test_a_cluster_that_lost_every_worker_is_restarted_and_the_sweep_completes(tmp_path, client, packings):
    """All workers gone (the cluster scaled to none underneath the sweep): after the no-worker
    timeout the LocalCluster gets workers again, says so, and every run finishes."""
    proto = write_protocol(tmp_path, "K = [50.0, 100.0]")
    out = sweep_folder(tmp_path, packings)
    client.cluster.scale(0)
    wait_for_workers(client, 0)
    said = []
    try:
        run_sweep(str(proto), out, client=client, log=said.append, progress=False, no_worker_timeout_s=1.0)
    finally:
        client.cluster.scale(2)
        wait_for_workers(client, 2)
    assert any(s.startswith("no Dask worker for") and "starting 1 worker(s) again" in s for s in said), said
    assert (Catalog(out).table()["status"] == "done").all()


def test_a_worker_lost_for_good_is_started_again(tmp_path, client, packings):
    """One of two workers gone and not restarted by its nanny (as after a restart for missed
    heartbeats): after the timeout the LocalCluster gets it back, and the runs finish."""
    proto = write_protocol(tmp_path, "K = [50.0, 75.0, 100.0, 125.0, 150.0, 175.0]")
    out = sweep_folder(tmp_path, packings)
    cluster = client.cluster
    name = list(cluster.workers)[0]
    cluster.sync(cluster.workers[name].close)
    wait_for_workers(client, 1)
    said = []
    try:
        run_sweep(str(proto), out, client=client, log=said.append, progress=False, no_worker_timeout_s=0.5)
        assert any(s.startswith("1 of 2 Dask workers for") and "starting 1 worker(s) again" in s for s in said), said
        assert (Catalog(out).table()["status"] == "done").all()
        wait_for_workers(client, 2)
    finally:
        if len(client.nthreads()) != 2:
            cluster.scale(2)
            wait_for_workers(client, 2)


def test_runs_waiting_on_a_scheduler_with_no_worker_are_given_up_with_the_reason_and_resume(tmp_path, client,
                                                                                          packings, capsys):
    """A scheduler of another process with no worker: the sweep cannot restart it, so after the
    timeout its waiting runs are marked failed, saying why, the command exits 1, and the next sweep runs them."""
    from distributed import Client, LocalCluster

    proto = write_protocol(tmp_path, "K = [50.0, 100.0]")
    out = sweep_folder(tmp_path, packings)
    with LocalCluster(n_workers=0, processes=False, dashboard_address=":0") as empty:
        assert main(["sweep", str(proto), "--out", str(out), "--scheduler", empty.scheduler_address,
                     "--no-progress", "--no-worker-timeout", "1"]) == 1
    said = capsys.readouterr().out
    assert "giving up 2 waiting run(s): no Dask worker for" in said
    table = Catalog(out).table()
    assert (table["status"] == "failed").all()
    assert table["error"].str.contains("the cluster is not this process's to restart").all()
    run_sweep(str(proto), out, client=client, log=quiet, progress=False)
    assert (Catalog(out).table()["status"] == "done").all()


def test_a_lost_scheduler_ends_the_sweep_with_its_runs_failed_and_resumable(tmp_path, packings, capsys):
    """The scheduler (another process, no worker yet) dies while runs wait: Dask cancels every
    future; the sweep records them failed, saying so, and exits 1 without a traceback."""
    import threading

    proto = write_protocol(tmp_path, "K = [50.0, 100.0]")
    out = sweep_folder(tmp_path, packings)
    sf = tmp_path / "scheduler.json"
    p = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--scheduler-file", str(sf),
                          "--port", "0", "--dashboard-address", ":0"], stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    try:
        t0 = time.monotonic()
        while not sf.exists() and time.monotonic() - t0 < 60:
            time.sleep(0.2)
        address = json.loads(sf.read_text())["address"]
        threading.Timer(4.0, p.kill).start()
        t0 = time.monotonic()
        assert main(["sweep", str(proto), "--out", str(out), "--scheduler", address, "--no-progress",
                     "--no-worker-timeout", "300"]) == 1
        assert time.monotonic() - t0 < 120  # ended by the cancellation, not by the no-worker timeout
    finally:
        p.kill()
        p.wait()
    table = Catalog(out).table()
    assert (table["status"] == "failed").all()
    assert table["error"].str.contains("cancelled by Dask").all() and table["error"].str.contains("resumable").all()


def test_the_worker_watch_counts_an_unanswering_scheduler_as_no_worker():
    from riceomm.sweeps.watch import WorkerWatch

    class Gone:
        def nthreads(self):
            raise OSError("connection refused")

    now = [0.0]
    watch = WorkerWatch(Gone(), timeout_s=10.0, log=quiet, clock=lambda: now[0])
    assert watch.check() is None
    now[0] = 9.9
    assert watch.check() is None
    now[0] = 10.0
    why = watch.check()
    assert why.startswith("no Dask worker for 10 s (OSError: connection refused)")
    with pytest.raises(ValueError, match="--no-worker-timeout 0: must be > 0 s"):
        WorkerWatch(Gone(), timeout_s=0)


@pytest.mark.parametrize("value", ["0", "-5", "nan"])
def test_a_bad_no_worker_timeout_is_refused_before_the_sweep_folder_is_made(tmp_path, value, capsys):
    proto = write_protocol(tmp_path, "K = [100.0]")
    assert main(["sweep", str(proto), "--out", str(tmp_path / "never"), "--no-worker-timeout", value]) != 0
    assert f"--no-worker-timeout {float(value)}: must be > 0 s" in capsys.readouterr().err
    assert not (tmp_path / "never").exists()


def test_grid_list_and_replicates():
    g = Design({"K": [1, 2], "epsilon": [0.5, 1.0, 2.0], "replicates": 2}, "f")
    assert len(g.points()) == 6 and len(g.seeded_points(9)) == 12 and {s for _p, s in g.seeded_points(9)} == {1, 2}
    z = Design({"mode": "zip", "K": [1, 2], "epsilon": [0.5, 1.0]}, "f")
    assert z.points() == [{"K": 1, "epsilon": 0.5}, {"K": 2, "epsilon": 1.0}]
    assert Design({}, "f").seeded_points(4) == [({}, 4)]


@pytest.mark.parametrize("mode,n", [("lhs", 10), ("sobol", 16)])
def test_space_filling_designs_are_seeded_stratified_and_in_range(mode, n):
    spec = {"mode": mode, "samples": n, "design_seed": 5, "K": [10.0, 1000.0], "epsilon": [0.5, 2.0], "log": ["K"]}
    a, b = Design(spec, "f").points(), Design(spec, "f").points()
    assert a == b and len(a) == n
    other = Design({**spec, "design_seed": 6}, "f").points()
    assert a != other
    K, eps = np.array([p["K"] for p in a]), np.array([p["epsilon"] for p in a])
    assert (K >= 10).all() and (K <= 1000).all() and (eps >= 0.5).all() and (eps <= 2).all()
    u = np.log(K / 10) / np.log(100)  # back to the unit interval
    if mode == "lhs":  # one sample in each of the n strata of every axis
        assert sorted(np.floor(u * n).astype(int)) == list(range(n))
        assert sorted(np.floor((eps - 0.5) / 1.5 * n).astype(int)) == list(range(n))
    else:  # a scrambled Sobol set: every half and quarter of each axis holds its share
        for q in (2, 4):
            assert np.bincount(np.floor(u * q).astype(int), minlength=q).tolist() == [n // q] * q


@pytest.mark.parametrize("table,match", [
    ({"K": 100}, "must be a non-empty list"),
    ({"K": []}, "must be a non-empty list"),
    ({"mode": "grid", "K": [1]}, "mode='grid' must be one of"),
    ({"mode": "zip", "K": [1, 2], "epsilon": [1]}, "zipped lists differ"),
    ({"mode": "lhs", "K": [1, 2]}, "needs samples"),
    ({"mode": "sobol", "samples": 10, "K": [1, 2]}, "power of two"),
    ({"mode": "lhs", "samples": 4, "K": [2, 1]}, "low < high"),
    ({"mode": "lhs", "samples": 4, "K": [0, 1], "log": ["K"]}, "needs low > 0"),
    ({"K": [1], "samples": 4}, "applies to mode"),
    ({"K": [1], "seeds": [1, 1]}, "repeats a seed"),
    ({"K": [1], "seeds": 3}, "list of integers"),
    ({"K": [1], "replicates": 0}, "positive integer"),
    ({"K": [1], "seeds": [1], "replicates": 2}, "not both"),
])
def test_bad_sweep_tables_are_named(table, match):
    with pytest.raises(DesignError, match=match):
        Design(table, "my.toml")


def test_a_sweep_runs_on_a_given_scheduler_address(tmp_path, client, packings, capsys):
    """--scheduler tcp://HOST:PORT: the same sweep on an existing Dask cluster, with no other change."""
    proto = write_protocol(tmp_path, "K = [100.0]")
    out = sweep_folder(tmp_path, packings)
    address = client.scheduler.address
    assert main(["sweep", str(proto), "--out", str(out), "--scheduler", address, "--no-progress"]) == 0
    table = Catalog(out).table()
    assert list(table["status"]) == ["done"]
    capsys.readouterr()
    assert main(["sweep", "status", str(out), "--format", "json"]) == 0
    status = json.loads(capsys.readouterr().out)
    assert status["counts"]["done"] == 1 and status["runs"][0]["label"] == "K100"


def test_a_virtual_test_protocol_is_swept_in_process(tmp_path):
    """Virtual tests go through the same engine: the single-grain test at two K, in this process."""
    from riceomm.sweeps.runner import TaskRunner
    from riceomm.sweeps.tasks import build_tasks

    proto = Protocol("virtual_single_grain", "quick")
    tasks = build_tasks(proto, tmp_path, EngineSettings(platform="CPU", threads=1))
    got = TaskRunner(tmp_path, workers=0, log=quiet).run(tasks, "virtual")
    assert [r["status"] for r in got] == ["done"] * len(tasks) and len(tasks) >= 2
    assert all(any(row["unit"] for row in r["summary"]) for r in got)
    table = Catalog(tmp_path).table()
    assert set(table["kind"]) == {"single_grain"} and len(table) == len(tasks)
    again = TaskRunner(tmp_path, workers=0, log=quiet).run(tasks, "virtual")  # reused, not rerun
    assert (Catalog(tmp_path).table()["attempts"] == 1).all() and [r["status"] for r in again] == ["done"] * len(tasks)


def test_progress_is_a_bar_in_a_terminal_and_one_line_per_run_otherwise():
    import io
    from riceomm.sweeps.runner import SweepProgress

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    runs = [({"label": "K50", "seed": 1}, {"status": "done", "started_at": 0.0, "finished_at": 2.5}),
            ({"label": "K100", "seed": 1}, {"status": "failed", "error": "SimulationBlewUpError: NaN"})]
    term, lines = Terminal(), []
    bar = SweepProgress(2, "sim1", stream=term)
    for task, res in runs:
        bar.update(task, res, lines.append)
    bar.close()
    out = term.getvalue()
    assert lines == []  # a terminal gets the bar, not log lines
    assert "\r[###############               ] 1/2 runs, 0 failed" in out
    assert "2/2 runs, 1 failed" in out and "[2/2] K100 seed 1: failed (SimulationBlewUpError: NaN)\n" in out
    assert out.endswith("\n")
    plain, lines = io.StringIO(), []
    bar = SweepProgress(2, "sim1", stream=plain)
    for task, res in runs:
        bar.update(task, res, lines.append)
    assert plain.getvalue() == ""
    assert lines == ["[1/2] K50 seed 1: done in 2.5 s", "[2/2] K100 seed 1: failed (SimulationBlewUpError: NaN)"]
    quiet_lines = []
    SweepProgress(2, "sim1", enabled=False, stream=Terminal()).update(*runs[0], quiet_lines.append)
    assert quiet_lines == []  # --no-progress: nothing


def test_a_raised_method_version_gives_a_virtual_test_other_run_ids(tmp_path, monkeypatch):
    """A test whose code changed its results raises its METHOD_VERSION: its runs get other ids (the
    old ones are not reused); version 1 keeps the ids of the runs made before versions existed."""
    params = {"water_ratio": 1.4, "preload": 20.0, "seed": 3}
    monkeypatch.setitem(T.METHOD_VERSIONS, "adhesion", 1)
    made = lambda: T.virtual_task("adhesion", params, Model(), EngineSettings(), tmp_path, "s", "p")["run_id"]  # noqa: E731
    v1 = made()
    ident = {"kind": "adhesion", "params": params, "model": Model().to_dict(), "kwargs": {},
             "engine": EngineSettings().physics_dict()}
    assert v1 == hashlib.sha1(json.dumps(ident, sort_keys=True, default=str).encode()).hexdigest()[:16]
    monkeypatch.setitem(T.METHOD_VERSIONS, "adhesion", 2)
    v2 = made()
    assert v2 != v1
    monkeypatch.setitem(T.METHOD_VERSIONS, "adhesion", 3)
    assert made() not in (v1, v2)


def test_a_sweep_runs_the_constrained_reference_as_its_own_runs(tmp_path, packings):
    """``sweep --bonds constraints``: the runs hold rigid bonds (OpenMM constraints, lengths kept to the
    solver's tolerance) and are other runs than the stiff-bond ones (another run id, another folder)."""
    proto = write_protocol(tmp_path, "K = [100.0]")
    runs = {}
    for bonds in ("harmonic", "constraints"):
        out = sweep_folder(tmp_path / bonds, packings)
        assert main(["sweep", str(proto), "--out", str(out), "--workers", "1", "--bonds", bonds,
                     "--platform", "CPU", "--no-progress"]) == 0
        table = Catalog(out).table()
        assert list(table["status"]) == ["done"]
        run_json = json.loads((Path(table["out_dir"][0]) / "run.json").read_text())
        assert run_json["config"]["engine"]["bonds"] == bonds
        runs[bonds] = (table["run_id"][0], pd.read_csv(Path(table["out_dir"][0]) / "frames.csv"))
    assert runs["harmonic"][0] != runs["constraints"][0]
    stress = "stress_zz [epsilon/sigma^3]"
    assert not np.allclose(runs["harmonic"][1][stress], runs["constraints"][1][stress])
