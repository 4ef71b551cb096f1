"""Benchmarks of the riceomm engine (``python -m riceomm bench``): steps/s per representation,
set-up time vs system size, where a step's time goes, and the same model in LAMMPS when the
optional ``lammps`` package is installed. Nothing here is imported by the simulation code."""

from .core import REPRESENTATIONS, run_bench

__all__ = ["REPRESENTATIONS", "run_bench"]
