"""A finished run folder read back for analysis: its trajectory and its frame table."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd


def load_run(run_dir):
    """(mdtraj Trajectory, frames DataFrame) of a run folder (trajectory.h5 and frames.csv; positions
    and box in sigma), row k of the frames the trajectory's frame k: a run resumed from a parked state
    (run.json ``trajectory_first_frame`` > 0) has the frames before that in frames.csv only. Raises
    ValueError naming the folder and the missing file."""
    import mdtraj as md  # slow to import: only the commands that read trajectories pay for it

    run_dir = Path(run_dir)
    if not (run_dir / "trajectory.h5").exists() and (run_dir / "trajectory.frames").exists():
        raise ValueError(f"{run_dir}: no trajectory.h5 yet: the run is going on or was killed (its frames are in "
                         "trajectory.frames; trajectory.h5 is written when it ends or stops: run it again to resume)")
    for name in ("trajectory.h5", "frames.csv"):
        if not (run_dir / name).exists():
            raise ValueError(f"{run_dir}: no {name} (a run folder of `python -m riceomm protocol`)")
    first = 0
    if (run_dir / "run.json").exists():
        first = int(json.loads((run_dir / "run.json").read_text()).get("trajectory_first_frame", 0))
    frames = pd.read_csv(run_dir / "frames.csv").iloc[first:].reset_index(drop=True)
    return md.load(str(run_dir / "trajectory.h5")), frames
