"""Recompute a saved run's stress and contacts from its files alone, through mdtraj.

A run folder holds ``trajectory.h5`` (mdtraj HDF5: topology with one residue per grain, box and
velocities in every frame, lengths in sigma = nm, time in tau = ps), ``run.json`` (every
parameter) and ``excluded_pairs.npy``. ``trajectory.h5`` is written when a run ends or stops; while
it runs, its frames are in ``trajectory.frames`` (see :class:`riceomm.io.Hdf5Trajectory`).
"""

from __future__ import annotations

import json
from pathlib import Path

import mdtraj as md
import numpy as np
import pandas as pd

from .compression import RunConfig, frame_row
from .schedule import UniaxialTrueStrain


def load_run(run_dir):
    """Return ``(config, trajectory, velocities, info)`` of a run folder.

    velocities : ndarray, shape (n_frames, n_atoms, 3) [sigma/tau].
    """

    run_dir = Path(run_dir)
    info = json.loads((run_dir / "run.json").read_text())
    config = RunConfig.from_dict(info["config"])
    traj = md.load(str(run_dir / "trajectory.h5"))
    with md.formats.HDF5TrajectoryFile(str(run_dir / "trajectory.h5"), "r") as f:
        velocities = np.asarray(f.root.velocities[:], dtype=float)
    return config, traj, velocities, info


def grains_of(traj: md.Trajectory) -> np.ndarray:
    """Grain (residue) index of each atom, shape (n_atoms,)."""
    return np.array([a.residue.index for a in traj.topology.atoms])


def recompute_frames(run_dir) -> pd.DataFrame:
    """The run's frame table recomputed from its trajectory (same columns as ``frames.csv``)."""

    config, traj, vel, info = load_run(run_dir)
    grains = grains_of(traj)
    n_beads = int(np.bincount(grains)[0])
    excluded = np.load(Path(run_dir) / "excluded_pairs.npy")
    schedule = UniaxialTrueStrain(tuple(info["box0 [sigma]"]), config.compression.compression_rate,
                                  config.compression.poisson_ratio)
    effects = config.effects()  # a "general" effect needs a live Context: frame_row says so
    with md.formats.HDF5TrajectoryFile(str(Path(run_dir) / "trajectory.h5"), "r") as f:
        pe = np.asarray(f.root.potentialEnergy[:], dtype=float)
        ke = np.asarray(f.root.kineticEnergy[:], dtype=float)
    rows = []
    dt = config.engine.dt
    for k in range(traj.n_frames):
        step = int(round(traj.time[k] / dt))
        rows.append(frame_row(config, n_beads, traj.n_residues, traj.xyz[k].astype(float), vel[k],
                              traj.unitcell_lengths[k].astype(float), step, schedule, effects, excluded,
                              pe[k], ke[k]))
    return pd.DataFrame(rows)
