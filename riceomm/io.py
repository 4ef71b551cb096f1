"""Output files: atomic writes, the per-frame CSV table, the mdtraj HDF5 trajectory."""

from __future__ import annotations

import csv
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
    """Append-only CSV with a fixed header; rows are flushed as they come."""

    def __init__(self, path, columns, keep_until_step=None):
        self.path, self.columns = Path(path), list(columns)
        rows = []
        if keep_until_step is not None and self.path.exists():
            with open(self.path, newline="") as f:
                rows = [r for r in csv.DictReader(f) if int(r["step"]) <= keep_until_step]
        self._f = open(self.path, "w", newline="")
        self._w = csv.DictWriter(self._f, fieldnames=self.columns)
        self._w.writeheader()
        for r in rows:
            self._w.writerow(r)
        self.n_rows = len(rows)
        self._f.flush()

    def write(self, row: dict) -> None:
        self._w.writerow({k: row[k] for k in self.columns})
        self._f.flush()
        self.n_rows += 1

    def close(self):
        self._f.close()


class Hdf5Trajectory:
    """mdtraj HDF5 trajectory (topology, box and velocities in every frame), in sigma and tau.

    mdtraj reads lengths as nm and times as ps; riceomm maps 1 sigma = 1 nm, 1 tau = 1 ps.
    """

    FRAME_ARRAYS = ("coordinates", "time", "cell_lengths", "cell_angles", "velocities",
                    "potentialEnergy", "kineticEnergy")

    def __init__(self, path, topology, keep_frames=None):
        self.path = Path(path)
        if keep_frames is not None and self.path.exists():
            self._f = md.formats.HDF5TrajectoryFile(str(self.path), "a")
            root = self._f._handle.root
            for name in self.FRAME_ARRAYS:
                if hasattr(root, name):
                    getattr(root, name).truncate(keep_frames)
        else:
            self._f = md.formats.HDF5TrajectoryFile(str(self.path), "w")
            self._f.topology = md.Topology.from_openmm(topology)

    def write(self, positions, velocities, box, time_tau, potential, kinetic):
        self._f.write(coordinates=np.asarray(positions, np.float32)[None],
                      time=np.array([time_tau]), cell_lengths=np.asarray(box, np.float64)[None],
                      cell_angles=np.full((1, 3), 90.0), velocities=np.asarray(velocities, np.float32)[None],
                      potentialEnergy=np.array([potential], np.float32),
                      kineticEnergy=np.array([kinetic], np.float32))
        self._f.flush()

    def close(self):
        self._f.close()
