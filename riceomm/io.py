"""Output files: atomic writes, the per-frame CSV table, the mdtraj HDF5 trajectory."""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path

import mdtraj as md
import numpy as np


def atomic_write_bytes(path, data: bytes) -> None:
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:  # a full disk or a read-only folder: no .tmp left, the old file kept
        tmp.unlink(missing_ok=True)
        raise OSError(exc.errno, f"cannot write {path}: {exc.strerror or exc}", str(path)) from None


def atomic_write_json(path, obj) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=True, default=_jsonable) + "\n").encode())


def _jsonable(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON serialisable: {type(x)}")


class CsvTable:
    """Append-only CSV with a fixed header; rows are flushed as they come. Resuming
    (``keep_until_step``) keeps the rows up to that step, rewritten atomically, so a kill while
    resuming loses nothing."""

    def __init__(self, path, columns, keep_until_step=None):
        self.path, self.columns = Path(path), list(columns)
        rows = []
        if keep_until_step is not None and self.path.exists():
            with open(self.path, newline="") as f:
                rows = [r for r in csv.DictReader(f) if whole_row_up_to(r, keep_until_step)]
        text = io.StringIO(newline="")
        kept = csv.DictWriter(text, fieldnames=self.columns)
        kept.writeheader()
        kept.writerows(rows)
        atomic_write_bytes(self.path, text.getvalue().encode())
        self._f = open(self.path, "a", newline="")
        self._w = csv.DictWriter(self._f, fieldnames=self.columns)
        self.n_rows = len(rows)

    def write(self, row: dict) -> None:
        self._w.writerow({k: row[k] for k in self.columns})
        self._f.flush()
        self.n_rows += 1

    def sync(self) -> None:
        """Down to the disk (before a checkpoint that counts these rows is written)."""
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self):
        self._f.close()


def whole_row_up_to(row: dict, step: int) -> bool:
    """A csv.DictReader row that is whole (not cut short by a kill) and of ``step`` or before."""
    if None in row.values():  # rows up to a checkpoint are whole
        return False
    try:
        return int(row["step"]) <= step
    except ValueError:
        return False


def _fsync_folder(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class TrajectoryDamagedError(ValueError):
    """A run's frames file is shorter than its checkpoint says, or unreadable."""


class Hdf5Trajectory:
    """mdtraj HDF5 trajectory (topology, box and velocities in every frame), in sigma and tau.

    mdtraj reads lengths as nm and times as ps; riceomm maps 1 sigma = 1 nm, 1 tau = 1 ps.

    HDF5 is not safe against a kill while it appends: a process killed while writing leaves a file
    that cannot be appended to (measured: 2 of 3 random kills) and may crash its reader. So the
    frames go to an append-only raw file ``<name>.frames`` (a header, then fixed-size records,
    flushed per frame), which a kill can only leave with a partial last record, and ``close()``
    writes the HDF5 file from it atomically. Resuming (``keep_frames``) cuts the raw file back to
    that many frames; :meth:`discard_frames_file` removes it once the run is finished.
    """

    MAGIC = b"RICEFRM1"
    HEADER = 16  # magic, then the number of atoms (uint64)

    def __init__(self, path, topology, keep_frames=None):
        self.path = Path(path)
        self.raw = self.frames_path(self.path)
        self.topology = topology if isinstance(topology, md.Topology) else md.Topology.from_openmm(topology)
        self.dtype = self.record_dtype(self.topology.n_atoms)
        if keep_frames is None:
            self._f = open(self.raw, "wb")
            self._f.write(self.MAGIC + np.uint64(self.topology.n_atoms).tobytes())
        else:
            have = self.frames_on_disk(self.path)
            if have is None or have < keep_frames:
                raise TrajectoryDamagedError(
                    f"{self.raw} holds {have or 0} of the checkpoint's {keep_frames} frames")
            self._f = open(self.raw, "r+b")
            self._f.truncate(self.HEADER + keep_frames * self.dtype.itemsize)
            self._f.seek(0, os.SEEK_END)
        self._f.flush()

    @staticmethod
    def frames_path(path) -> Path:
        path = Path(path)
        return path.with_name(path.stem + ".frames")

    @staticmethod
    def record_dtype(n_atoms: int) -> np.dtype:
        return np.dtype([("coordinates", "<f4", (n_atoms, 3)), ("velocities", "<f4", (n_atoms, 3)),
                         ("cell_lengths", "<f8", (3,)), ("time", "<f8"), ("potentialEnergy", "<f4"),
                         ("kineticEnergy", "<f4")])

    @classmethod
    def frames_on_disk(cls, path) -> int | None:
        """Complete frames in the raw frames file of trajectory ``path`` (None: missing or not one)."""
        raw = cls.frames_path(path)
        try:
            with open(raw, "rb") as f:
                head = f.read(cls.HEADER)
                size = os.fstat(f.fileno()).st_size
        except OSError:
            return None
        if len(head) < cls.HEADER or head[:8] != cls.MAGIC:
            return None
        n_atoms = int(np.frombuffer(head[8:], np.uint64)[0])
        return (size - cls.HEADER) // cls.record_dtype(n_atoms).itemsize

    @classmethod
    def frames_from_hdf5(cls, path, n_frames: int, chunk: int = 32) -> None:
        """Write the raw frames file of ``path`` (an mdtraj HDF5 file of a run begun before the raw
        frames file) from its first ``n_frames`` frames; a ValueError if it holds fewer."""
        path = Path(path)
        with md.formats.HDF5TrajectoryFile(str(path), "r") as f:
            traj = cls(path.with_name(path.stem + "-legacy.h5"), f.topology)
            try:
                done = 0
                while done < n_frames:  # in chunks: a full-size run's frames need not fit in memory at once
                    data = f.read(n_frames=min(chunk, n_frames - done))
                    if isinstance(data, list) or len(data.coordinates) == 0:  # mdtraj: [] past the end
                        raise ValueError(f"{path} holds {done} of {n_frames} frames")
                    for i in range(len(data.coordinates)):
                        traj.write(data.coordinates[i], data.velocities[i], data.cell_lengths[i], data.time[i],
                                   data.potentialEnergy[i], data.kineticEnergy[i])
                    done += len(data.coordinates)
            except BaseException:
                traj._f.close()
                traj.raw.unlink(missing_ok=True)
                raise
        traj._f.close()
        os.replace(traj.raw, cls.frames_path(path))

    def write(self, positions, velocities, box, time_tau, potential, kinetic):
        rec = np.zeros(1, self.dtype)
        rec["coordinates"], rec["velocities"] = positions, velocities
        rec["cell_lengths"], rec["time"] = box, time_tau
        rec["potentialEnergy"], rec["kineticEnergy"] = potential, kinetic
        self._f.write(rec.tobytes())
        self._f.flush()

    def sync(self) -> None:
        """Down to the disk (before a checkpoint that counts these frames is written)."""
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self, chunk: int = 64):
        """Close the frames file and write the HDF5 trajectory from it (atomically); an OSError
        naming both files if that fails (the frames file is kept, no temporary file is left)."""
        if not self._f.closed:
            self._f.close()
        tmp = self.path.with_name(self.path.stem + ".tmp.h5")
        try:
            n = self.frames_on_disk(self.path) or 0
            frames = np.memmap(self.raw, self.dtype, "r", offset=self.HEADER, shape=(n,)) if n else None
            f = md.formats.HDF5TrajectoryFile(str(tmp), "w")
            try:
                f.topology = self.topology
                for i in range(0, n, chunk):
                    r = frames[i:i + chunk]
                    f.write(coordinates=r["coordinates"], time=r["time"], cell_lengths=r["cell_lengths"],
                            cell_angles=np.full((len(r), 3), 90.0), velocities=r["velocities"],
                            potentialEnergy=r["potentialEnergy"], kineticEnergy=r["kineticEnergy"])
            finally:
                f.close()
            del frames
            with open(tmp, "rb") as g:
                os.fsync(g.fileno())
            os.replace(tmp, self.path)
            _fsync_folder(self.path.parent)
        except Exception as exc:
            tmp.unlink(missing_ok=True)
            raise OSError(f"cannot write {self.path} from {self.raw.name} (its frames are kept): "
                          f"{type(exc).__name__}: {exc}") from None

    def discard_frames_file(self):
        self.raw.unlink(missing_ok=True)
