"""The benchmark's paper run: the paper's Simulation 1 at K = 100, timed in riceomm and in LAMMPS."""

from __future__ import annotations

import math

#: The paper's Simulation 1 at K = 100: true strain rate, steps cap, output interval, rescale interval.
PAPER_RUN = dict(K=100.0, epsilon=1.0, cutoff=2.5, compression_rate=0.005, total_time=400.0,
                 max_strain=0.8, output_interval_tau=1.0, rescale_interval=10)


def paper_run_steps(dt: float) -> int:
    """Steps of Simulation 1 (K = 100) at time step dt: to strain 0.8 at true rate 0.005/tau,
    rounded up to whole output frames (1 tau), capped at 400 tau."""
    p = PAPER_RUN
    t_end = min(p["total_time"], -math.log(1 - p["max_strain"]) / p["compression_rate"])
    frame = p["output_interval_tau"]
    return int(round(math.ceil(t_end / frame - 1e-9) * frame / dt))
