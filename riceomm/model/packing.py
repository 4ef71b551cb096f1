"""Grain-filling model: grains on a voxel grid, random orientations (the dynamics that compress them
to a free volume: :mod:`riceomm.protocols.packing`).

One grain per voxel of an nx x ny x nz grid (paper: 3 x 3 x 3 = 27), each turned by a uniformly
random rotation (seeded), in a loose periodic box. The box is then shrunk isotropically with a
soft force-capped repulsion under Langevin dynamics (grain centres follow the box affinely),
the real LJ is switched on, the energy minimised and the packing relaxed. The free-volume
fraction is measured (:func:`riceomm.analysis.free_volume_fraction`) and the box corrected
until it is within ``tolerance`` of the target.
"""

from __future__ import annotations

from dataclasses import dataclass, asdict

import numpy as np
from scipy.spatial.transform import Rotation

from ..analysis.freevolume import BEAD_RADIUS, PROBE_RADIUS, free_volume_fraction
from ..effects.base import check_number
from .assembly import GrainAssembly
from .grain import Grain


@dataclass(frozen=True)
class PackingSpec:
    """How to build a grain-filling model.

    Parameters
    ----------
    grid : tuple of 3 int
        Voxels (= grains) per axis.
    free_volume : float
        Target free-volume fraction, in (0, 1) (paper: 0.20 ... 0.45, default 0.30).
    seed : int
        Seed of the orientations and of the packing dynamics.
    tolerance : float
        Accepted |measured - target| free-volume fraction (<= 0.01).
    compress_time : float
        Duration of the soft isotropic compression [tau].
    relax_time : float
        Langevin relaxation with the real potentials after each minimisation [tau].
    probe_radius : float
        Probe radius of the free-volume measure [sigma].
    max_iterations : int
        Box corrections before giving up.
    """

    grid: tuple = (3, 3, 3)
    free_volume: float = 0.30
    seed: int = 1
    tolerance: float = 0.005
    compress_time: float = 4.0
    relax_time: float = 1.0
    probe_radius: float = PROBE_RADIUS
    max_iterations: int = 12

    def __post_init__(self):
        check_number("free_volume", self.free_volume, low=0.0, high=1.0, low_open=True, high_open=True)
        check_number("tolerance", self.tolerance, low=0.0, high=0.01, low_open=True)
        if len(self.grid) != 3 or any(int(g) != g or g < 1 for g in self.grid):
            raise ValueError(f"grid={self.grid!r} must be three positive integers")

    def to_dict(self):
        d = asdict(self)
        d["grid"] = list(self.grid)
        return d

    @classmethod
    def from_dict(cls, d):
        d = dict(d)
        d["grid"] = tuple(d.get("grid", (3, 3, 3)))
        return cls(**d)


def loose_assembly(grain: Grain, grid, seed: int) -> GrainAssembly:
    """Grains at voxel centres with seeded random orientations, voxels large enough for no overlap."""
    rng = np.random.default_rng(seed)
    n = int(np.prod(grid))
    rots = Rotation.random(n, random_state=rng).as_matrix()
    reach = np.linalg.norm(grain.positions, axis=1).max()
    voxel = 2 * reach + 1.5
    idx = np.stack(np.meshgrid(*[np.arange(g) for g in grid], indexing="ij"), -1).reshape(-1, 3)
    pos = np.concatenate([grain.positions @ r.T + (c + 0.5) * voxel for r, c in zip(rots, idx)])
    return GrainAssembly(grain, pos, voxel * np.asarray(grid, dtype=float))


def measure_free_volume(assembly: GrainAssembly, probe_radius: float = PROBE_RADIUS, spacing: float = 0.2) -> float:
    """The paper's free-volume fraction of an assembly (bead radius sigma/2, probe radius given)."""
    return free_volume_fraction(assembly.positions, assembly.box, BEAD_RADIUS, probe_radius, spacing)
