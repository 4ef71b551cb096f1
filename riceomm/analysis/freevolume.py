"""Free-volume fraction of a packing: the space in which a probe can move freely.

Each bead stands for the piece of grain around its lattice site: a sphere of radius
``body_radius = bond_length / sqrt(2)`` about each bead centre, the smallest radius for which
the spheres of a perfect FCC lattice with that nearest-neighbour distance leave no holes. The
union of these spheres is the grains' body (the space inside a grain is not free, as the paper
requires). A point is free if a probe sphere of radius ``probe_radius`` centred there overlaps
no body sphere; the free-volume fraction is the free share of the cell. With probe_radius = 0 it
is the void fraction of Eq. (1) of the paper: 1 - (grain volume) / (cell volume).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def body_radius(bond_length: float = 1.0) -> float:
    """Body-sphere radius [sigma] of an FCC bead of nearest-neighbour distance ``bond_length`` [sigma]."""
    return bond_length / np.sqrt(2.0)


def free_volume_fraction(positions, box, radius: float, probe_radius: float = 0.0,
                         spacing: float = 0.2) -> float:
    """Free-volume fraction (dimensionless) of an orthorhombic periodic cell, on a grid.

    Parameters
    ----------
    positions : ndarray, shape (n, 3)
        Bead centres [sigma].
    box : ndarray, shape (3,)
        Edge lengths [sigma].
    radius : float
        Body radius of a bead [sigma].
    probe_radius : float
        Radius of the probe [sigma] (0: a point probe).
    spacing : float
        Target grid spacing [sigma]; points sit at cell centres, so the error for smooth shapes
        falls as spacing^2 (see tests).
    """
    box = np.asarray(box, dtype=float)
    if radius <= 0 or probe_radius < 0 or spacing <= 0:
        raise ValueError(f"radius={radius}, probe_radius={probe_radius}, spacing={spacing} sigma must be "
                         "> 0, >= 0 and > 0")
    n = np.maximum(np.ceil(box / spacing).astype(int), 1)
    axes = [(np.arange(k) + 0.5) * (L / k) for k, L in zip(n, box)]
    tree = cKDTree(np.mod(np.asarray(positions, dtype=float), box) % box, boxsize=box)
    reach = radius + probe_radius
    free = 0
    gx, gy = np.meshgrid(axes[0], axes[1], indexing="ij")
    for z in axes[2]:  # slab by slab keeps memory small
        pts = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, z)])
        d, _ = tree.query(pts, k=1, distance_upper_bound=reach)
        free += int(np.count_nonzero(~(d < reach)))
    return free / float(np.prod(n))
