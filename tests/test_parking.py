"""Parking runs without their trajectories (a git repository) and resuming them elsewhere."""

from __future__ import annotations

import json
import shutil

import mdtraj as md
import numpy as np
import pandas as pd
import pytest

from riceomm.analysis.run_folder import load_run
from riceomm.cli import main
from riceomm.protocols import compression as C
from riceomm.protocols.parking import MANIFEST, park, unpark

from test_run import cache, finished_run, interrupt_at_step_300, small_config  # noqa: F401 (fixtures)

QUIET = dict(log=lambda *a: None, progress=False)


@pytest.fixture
def source(tmp_path, cache, finished_run, monkeypatch):  # noqa: F811
    """A sweep-like folder: an interrupted run (checkpoint at step 200 of 400), a finished one, their packings."""
    src = tmp_path / "sweep"
    shutil.copytree(cache, src / "packings")
    interrupt_at_step_300(src / "a" / "seed3", src / "packings", monkeypatch)
    shutil.copytree(finished_run[0], src / "b" / "seed3")
    return src


def test_a_parked_run_resumes_elsewhere_as_the_same_run(source, tmp_path, finished_run):  # noqa: F811
    _, reference = finished_run
    manifest = park(source, tmp_path / "repo" / "parked", log=lambda *a: None)
    parked = tmp_path / "repo" / "parked"
    assert manifest["runs"]["a/seed3"]["status"] == "running" and manifest["runs"]["a/seed3"]["step"] == 200
    assert manifest["runs"]["b/seed3"]["status"] == "done" and manifest["not_parked"] == {}
    assert not list(parked.rglob("trajectory*"))  # the trajectories stay behind
    assert sorted(p.name for p in (parked / "a" / "seed3").iterdir()) == [
        "checkpoint.chk", "checkpoint.json", "frames.csv", "run.json"]
    dest = tmp_path / "new-machine"
    unpark(parked, dest, log=lambda *a: None)
    done = C.run_compression(small_config(), dest / "a" / "seed3", packing_cache=dest / "packings", **QUIET)
    # the checkpoint carries positions, velocities and the random-number state: the same run
    assert done["step"].tolist() == [0, 100, 200, 300, 400]
    np.testing.assert_allclose(done["stress_zz [epsilon/sigma^3]"], reference["stress_zz [epsilon/sigma^3]"],
                               rtol=1e-6, atol=1e-8)
    info = json.loads((dest / "a" / "seed3" / "run.json").read_text())
    assert info["status"] == "done" and info["trajectory_first_frame"] == 3
    traj, frames = load_run(dest / "a" / "seed3")  # the trajectory from the resumed frame on, aligned
    assert traj.n_frames == 2 and frames["step"].tolist() == [300, 400]
    np.testing.assert_allclose(traj.time / 0.001, frames["step"], atol=1e-6)
    np.testing.assert_allclose(traj.unitcell_lengths[:, 2], frames["box_z [sigma]"], rtol=1e-6)
    # the finished run comes back finished and is reused, not run again
    again = C.run_compression(small_config(), dest / "b" / "seed3", packing_cache=dest / "packings", **QUIET)
    pd.testing.assert_frame_equal(again, reference)
    info = json.loads((dest / "b" / "seed3" / "run.json").read_text())
    assert "trajectory_left_behind" in info and not (dest / "b" / "seed3" / "trajectory.h5").exists()


def test_a_changed_parked_file_restores_nothing(source, tmp_path):
    parked = tmp_path / "parked"
    park(source, parked, log=lambda *a: None)
    with open(parked / "a" / "seed3" / "frames.csv", "a") as f:
        f.write("\n")
    with pytest.raises(ValueError, match=r"a/seed3/frames\.csv: missing or changed since it was parked"):
        unpark(parked, tmp_path / "dest", log=lambda *a: None)
    assert not (tmp_path / "dest").exists()
    (parked / MANIFEST).write_text("{")
    assert main(["unpark", str(parked), "--to", str(tmp_path / "dest")]) == 2


def test_a_run_further_along_is_kept_and_one_behind_replaced(source, tmp_path, cache):  # noqa: F811
    parked = tmp_path / "parked"
    park(source, parked, log=lambda *a: None)
    dest = tmp_path / "dest"
    shutil.copytree(source, dest)
    C.run_compression(small_config(), dest / "a" / "seed3", packing_cache=dest / "packings", **QUIET)  # finished
    what = unpark(parked, dest, log=lambda *a: None)
    assert what["a/seed3"].startswith("kept") and what["b/seed3"].startswith("kept")
    assert json.loads((dest / "a" / "seed3" / "run.json").read_text())["status"] == "done"
    behind = tmp_path / "behind"
    shutil.copytree(cache, behind / "packings")
    (behind / "a" / "seed3").mkdir(parents=True)
    (behind / "a" / "seed3" / "frames.csv").write_text("step\n0\n")  # a run just begun, damaged
    what = unpark(parked, behind, log=lambda *a: None)
    assert what["a/seed3"].startswith("restored (running, step 200")
    assert list((behind / "a" / "seed3").glob("damaged-*/frames.csv"))  # moved aside, not deleted


def test_a_damaged_run_is_not_parked_and_says_why(source, tmp_path, capsys):
    chk = source / "a" / "seed3" / "checkpoint.chk"
    chk.write_bytes(chk.read_bytes()[:-8])
    assert main(["park", str(source), "--to", str(tmp_path / "parked")]) == 1
    out = capsys.readouterr().out
    assert "a/seed3: not parked (checkpoint.chk is damaged (checksum))" in out
    manifest = json.loads((tmp_path / "parked" / MANIFEST).read_text())
    assert list(manifest["runs"]) == ["b/seed3"]
    assert main(["park", str(source), "--to", str(source / "inside")]) == 2
    assert main(["park", str(source), "--to", str(source.parent)]) == 2  # it holds the runs
    other = tmp_path / "results"
    (other / "keep.txt").parent.mkdir()
    (other / "keep.txt").write_text("a user's file")
    assert main(["park", str(source), "--to", str(other)]) == 2  # not park's: nothing replaced
    assert (other / "keep.txt").read_text() == "a user's file" and (source / "a" / "seed3" / "run.json").exists()


def test_parking_again_keeps_what_was_parked_where_a_run_cannot_be_now(source, tmp_path):
    parked = tmp_path / "parked"
    park(source, parked, log=lambda *a: None)
    chk = source / "a" / "seed3" / "checkpoint.chk"
    chk.write_bytes(b"x" + chk.read_bytes()[1:])
    manifest = park(source, parked, log=lambda *a: None)
    assert manifest["runs"]["a/seed3"]["step"] == 200
    assert "its state parked at step 200 is kept" in manifest["not_parked"]["a/seed3"]
    unpark(parked, tmp_path / "dest", log=lambda *a: None)  # every checksum still holds
