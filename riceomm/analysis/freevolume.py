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
    reach = radius + probe_radius
    covered = covered_points(np.asarray(positions, dtype=float), box, n, reach)
    return float(np.count_nonzero(~covered)) / float(np.prod(n))


def covered_points(positions, box, n, reach: float, chunk: int = 256) -> np.ndarray:
    """Which points of the grid of cell centres lie closer than ``reach`` [sigma] to a bead centre
    (any periodic image); bool array of shape ``n`` (points per edge, (3,) ints).

    Each bead marks the points of the box of cells around it that it reaches: about 30 x fewer
    distances than a nearest-bead search per point at the free-volume defaults, the same points
    (tests/test_freevolume.py: against the search over periodic images). A reach beyond half an edge
    marks a point through each image that reaches it."""
    box, n = np.asarray(box, dtype=float), np.asarray(n, dtype=int)
    h = box / n  # point spacing per edge [sigma]
    covered = np.zeros(int(np.prod(n)), dtype=bool)
    if reach <= 0 or len(positions) == 0:
        return covered.reshape(n)
    x = np.mod(positions, box)
    width = np.ceil(2 * reach / h).astype(int) + 2  # points per edge a bead can reach, and a margin
    reach2 = reach * reach
    for s in range(0, len(x), chunk):
        xs = x[s:s + chunk]
        first = np.floor((xs - reach) / h - 0.5).astype(int)  # (m, 3) lowest candidate point per edge
        d2, idx = [], []
        for k in range(3):
            i = first[:, k:k + 1] + np.arange(width[k])  # (m, w_k) unwrapped point indices
            d2.append(((i + 0.5) * h[k] - xs[:, k:k + 1]) ** 2)
            idx.append(np.mod(i, n[k]))
        inside = (d2[0][:, :, None, None] + d2[1][:, None, :, None] + d2[2][:, None, None, :]) < reach2
        flat = (idx[0][:, :, None, None] * n[1] + idx[1][:, None, :, None]) * n[2] + idx[2][:, None, None, :]
        covered[flat[inside]] = True
    return covered.reshape(n)


def void_fraction(positions, box, bond_length: float = 1.0, spacing: float = 0.2) -> float:
    """Void fraction (dimensionless): 1 - grain body volume / cell volume (see module docstring)."""
    return free_volume_fraction(positions, box, body_radius(bond_length), 0.0, spacing)
