"""Free-volume fraction of a packing: the space in which a probe bead can move freely.

The paper (Simulation 3) defines the free volume fraction as "the ratio of the space in which
rigid particles of a specified size can move freely" in the cell. Here a point is free if a
probe sphere of radius ``probe_radius`` centred there overlaps no bead sphere of radius
``bead_radius``, i.e. if every bead centre is at least ``bead_radius + probe_radius`` away.
The default probe is one bead of the model (radius sigma/2, beads of radius sigma/2), so a
point is free if a bead could sit there: the space inside a grain is not free (the largest
hole of the FCC grain is sigma/sqrt(2) from its sites, below sigma), as the paper requires.

:func:`void_fraction` is the other measure, closer to the experiments' Eq. (1),
1 - (grain volume)/(cell volume): each bead stands for a sphere of radius
bond_length/sqrt(2) (the smallest radius for which FCC spheres fill space) and the probe is a point.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


#: Defaults of the paper's free-volume measure [sigma].
BEAD_RADIUS = 0.5
PROBE_RADIUS = 0.5


def body_radius(bond_length: float = 1.0) -> float:
    """Body-sphere radius [sigma] of an FCC bead of nearest-neighbour distance ``bond_length`` [sigma]."""
    return bond_length / np.sqrt(2.0)


def free_volume_fraction(positions, box, radius: float = BEAD_RADIUS, probe_radius: float = PROBE_RADIUS,
                         spacing: float = 0.2) -> float:
    """Free-volume fraction (dimensionless) of an orthorhombic periodic cell, on a grid.

    Parameters
    ----------
    positions : ndarray, shape (n, 3)
        Bead centres [sigma].
    box : ndarray, shape (3,)
        Edge lengths [sigma].
    radius : float
        Radius of a bead [sigma].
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


def void_fraction(positions, box, bond_length: float = 1.0, spacing: float = 0.2) -> float:
    """Void fraction (dimensionless): 1 - grain body volume / cell volume (see module docstring)."""
    return free_volume_fraction(positions, box, body_radius(bond_length), 0.0, spacing)
