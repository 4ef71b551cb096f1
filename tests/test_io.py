"""The run's output files survive a kill: the raw frames file, its HDF5 trajectory, the CSV table."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import mdtraj as md
import numpy as np
import openmm.app as app
import pytest

from riceomm.io import CsvTable, Hdf5Trajectory, TrajectoryDamagedError

ROOT = Path(__file__).resolve().parents[1]
N_ATOMS = 3375  # a full-size run's beads: a record of 81 kB, so a kill lands inside a write


def topology(n=N_ATOMS):
    top = app.Topology()
    res = top.addResidue("G", top.addChain())
    for _ in range(n):
        top.addAtom("B", None, res)
    return top


def frame(i, n=N_ATOMS):
    x = np.full((n, 3), i, np.float32)
    return x, -x, [10.0, 10.0, 10.0 - i], 0.1 * i, float(i), 2.0 * i


def check_frames(path, n_frames, n=N_ATOMS):
    t = md.load_hdf5(str(path))
    assert t.n_frames == n_frames and t.n_atoms == n
    np.testing.assert_array_equal(t.xyz[:, :, 0], np.repeat(np.arange(n_frames, dtype=np.float32)[:, None], n, 1))
    np.testing.assert_allclose(t.unitcell_lengths[:, 2], 10.0 - np.arange(n_frames))
    np.testing.assert_allclose(t.time, 0.1 * np.arange(n_frames))


WRITER = textwrap.dedent("""
    import sys
    sys.path.insert(0, sys.argv[2])
    from test_io import Hdf5Trajectory, frame, topology
    t = Hdf5Trajectory(sys.argv[1], topology())
    i = 0
    while True:
        t.write(*frame(i))
        i += 1
        print(i, flush=True)
""")


@pytest.mark.parametrize("trial", range(3))
def test_a_writer_killed_while_writing_resumes_with_every_frame_it_flushed(tmp_path, trial):
    """SIGKILL at a random moment of a writer that writes frames without pause: the resume keeps
    the frames it had reported written and appends after them (in place, HDF5 failed to append
    after 2 of 3 such kills)."""
    path = tmp_path / "trajectory.h5"
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{ROOT / 'tests'}"}
    p = subprocess.Popen([sys.executable, "-c", WRITER, str(path), str(ROOT / "tests")], stdout=subprocess.PIPE,
                         text=True, env=env)
    n = int(p.stdout.readline())
    time.sleep(np.random.default_rng(trial).uniform(0.05, 0.5))
    p.send_signal(signal.SIGKILL)
    p.wait()
    said = p.stdout.read().split()
    n = int(said[-1]) if said else n
    assert Hdf5Trajectory.frames_on_disk(path) in (n, n + 1)  # the next record may be whole too
    t = Hdf5Trajectory(path, topology(), keep_frames=n)
    for i in range(n, n + 3):
        t.write(*frame(i))
    t.close()
    check_frames(path, n + 3)


def test_a_partial_last_record_is_not_a_frame_and_resume_cuts_it(tmp_path):
    path = tmp_path / "t.h5"
    t = Hdf5Trajectory(path, topology(10))
    for i in range(4):
        t.write(*frame(i, 10))
    t._f.close()  # killed: no close()
    raw = Hdf5Trajectory.frames_path(path)
    raw.write_bytes(raw.read_bytes()[:-7])
    assert Hdf5Trajectory.frames_on_disk(path) == 3
    with pytest.raises(TrajectoryDamagedError, match=r"t.frames holds 3 of the checkpoint's 4 frames"):
        Hdf5Trajectory(path, topology(10), keep_frames=4)
    t = Hdf5Trajectory(path, topology(10), keep_frames=2)
    t.write(*frame(2, 10))
    t.close()
    check_frames(path, 3, 10)
    t.discard_frames_file()
    assert not raw.exists() and Hdf5Trajectory.frames_on_disk(path) is None


def test_frames_from_an_hdf5_trajectory(tmp_path):
    """A trajectory written by mdtraj directly (a run begun before the raw file) becomes the raw
    frames file, cut at the checkpoint's frame count."""
    path = tmp_path / "trajectory.h5"
    with md.formats.HDF5TrajectoryFile(str(path), "w") as f:
        f.topology = md.Topology.from_openmm(topology(10))
        for i in range(5):
            x, v, box, t, pe, ke = frame(i, 10)
            f.write(coordinates=x[None], time=np.array([t]), cell_lengths=np.array([box]),
                    cell_angles=np.full((1, 3), 90.0), velocities=v[None], potentialEnergy=np.array([pe], np.float32),
                    kineticEnergy=np.array([ke], np.float32))
    with pytest.raises(ValueError, match="holds 5 of 6 frames"):
        Hdf5Trajectory.frames_from_hdf5(path, 6, chunk=2)
    assert not Hdf5Trajectory.frames_path(path).exists() and not list(tmp_path.glob("*legacy*"))
    Hdf5Trajectory.frames_from_hdf5(path, 4, chunk=3)  # read in chunks of 3, 1
    assert Hdf5Trajectory.frames_on_disk(path) == 4
    t = Hdf5Trajectory(path, topology(10), keep_frames=4)
    t.write(*frame(4, 10))
    t.close()
    check_frames(path, 5, 10)
    np.testing.assert_allclose(md.formats.HDF5TrajectoryFile(str(path)).read().kineticEnergy, 2.0 * np.arange(5))


def test_csv_resume_drops_a_row_cut_short_and_keeps_the_rest(tmp_path):
    path = tmp_path / "frames.csv"
    t = CsvTable(path, ["step", "x [sigma]"])
    for s in (0, 100, 200):
        t.write({"step": s, "x [sigma]": s / 10})
    t.close()
    path.write_text(path.read_text() + "30")  # a kill inside the next row
    t = CsvTable(path, ["step", "x [sigma]"], keep_until_step=200)
    assert t.n_rows == 3
    t.write({"step": 300, "x [sigma]": 30.0})
    t.close()
    assert path.read_text().splitlines() == ["step,x [sigma]", "0,0.0", "100,10.0", "200,20.0", "300,30.0"]
    assert not list(tmp_path.glob("*.tmp"))


def test_a_failed_close_names_both_files_keeps_the_frames_and_leaves_no_temporary(tmp_path, monkeypatch):
    import riceomm.io as io

    path = tmp_path / "trajectory.h5"
    t = Hdf5Trajectory(path, topology(10))
    for i in range(2):
        t.write(*frame(i, 10))
    t.sync()

    real = io.md.formats.HDF5TrajectoryFile

    class FailsOnWrite(real):
        def write(self, *a, **k):
            raise OSError(28, "No space left on device")

    monkeypatch.setattr(io.md.formats, "HDF5TrajectoryFile", FailsOnWrite)
    with pytest.raises(OSError, match=r"cannot write .*trajectory.h5 from trajectory.frames \(its frames are kept\)"):
        t.close()
    assert not path.exists() and not list(tmp_path.glob("*.tmp.h5"))
    assert Hdf5Trajectory.frames_on_disk(path) == 2
    monkeypatch.setattr(io.md.formats, "HDF5TrajectoryFile", real)
    t.close()
    check_frames(path, 2, 10)
