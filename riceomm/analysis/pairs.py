"""Bead pairs within a cut-off under periodic boundaries."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def _pair_keys(i, j, n):
    lo, hi = np.minimum(i, j), np.maximum(i, j)
    return lo.astype(np.int64) * n + hi


def interacting_pairs(positions, box, cutoff: float, excluded=None):
    """Pairs of beads closer than ``cutoff`` in the minimum image, less excluded pairs.

    Parameters
    ----------
    positions : ndarray, shape (n, 3)
        Bead positions [sigma] (any image).
    box : ndarray, shape (3,) or (3, 3)
        Orthorhombic edge lengths, or box vectors as rows (OpenMM reduced triclinic form) [sigma].
    cutoff : float
        [sigma]; must be below half of every box height.
    excluded : ndarray of int, shape (m, 2), optional
        Pairs that do not interact.

    Returns
    -------
    i, j : ndarray of int, shape (n_pairs,)
    rij : ndarray, shape (n_pairs, 3)
        Minimum-image separation x_i - x_j [sigma].
    """
    x = np.asarray(positions, dtype=float)
    n = len(x)
    box = np.asarray(box, dtype=float)
    heights = box if box.shape == (3,) else np.diag(box)  # reduced triclinic: the heights are the diagonal
    if np.any(heights < 2 * cutoff):
        raise ValueError(f"interacting_pairs: box {np.round(heights, 4).tolist()} sigma has a height below twice the "
                         f"cutoff {cutoff} sigma, where the minimum image misses pairs; analyse the stacked copies "
                         "(run frames are written so) or a larger cell")
    if box.shape == (3,):
        wrapped = np.mod(x, box)
        wrapped[wrapped >= box] = 0.0  # guard float round-up at the edge
        pairs = cKDTree(wrapped, boxsize=box).query_pairs(cutoff, output_type="ndarray")
        i, j = pairs[:, 0], pairs[:, 1]
        rij = x[i] - x[j]
        rij -= box * np.round(rij / box)
    else:
        i, j, rij = _triclinic_pairs(x, box, cutoff)
    if excluded is not None and len(excluded) and len(i):
        ex = np.unique(_pair_keys(excluded[:, 0], excluded[:, 1], n))
        keep = ~np.isin(_pair_keys(i, j, n), ex)
        i, j, rij = i[keep], j[keep], rij[keep]
    return i, j, rij


def _triclinic_pairs(x, vectors, cutoff):
    """Brute-force minimum image in a reduced triclinic box (as OpenMM applies it); O(n^2), for small tests."""
    a, b, c = vectors
    i, j = np.triu_indices(len(x), k=1)
    d = x[i] - x[j]
    d -= np.outer(np.round(d[:, 2] / c[2]), c)
    d -= np.outer(np.round(d[:, 1] / b[1]), b)
    d -= np.outer(np.round(d[:, 0] / a[0]), a)
    r = np.linalg.norm(d, axis=1)
    keep = r < cutoff
    return i[keep], j[keep], d[keep]


def image_pairs(positions, box, cutoff: float):
    """Pairs of beads closer than ``cutoff`` [sigma] at any periodic image, in an orthorhombic box down
    to one cutoff per edge (riceomm's pair kernel's floor).

    Where every edge is at least twice the cutoff this is :func:`interacting_pairs` (the minimum
    image). Below, a pair of beads may interact through two images: it is listed once per image,
    each with its own separation; a bead and its own image are not paired. positions (n, 3) [sigma],
    box (3,) [sigma]. Returns i < j (n_pairs,) and rij = x_i - x_j at that image (n_pairs, 3) [sigma].
    """
    x = np.asarray(positions, dtype=float)
    box = np.asarray(box, dtype=float)
    if box.shape != (3,):
        raise ValueError(f"image_pairs: an orthorhombic box (3 edges) expected, got shape {box.shape}")
    if np.all(box >= 2 * cutoff):
        i, j, rij = interacting_pairs(x, box, cutoff)
        flip = i > j
        return np.where(flip, j, i), np.where(flip, i, j), np.where(flip[:, None], -rij, rij)
    if np.any(box < cutoff):
        raise ValueError(f"image_pairs: box {np.round(box, 4).tolist()} sigma has an edge below the cutoff {cutoff} sigma")
    reps = np.where(box < 2 * cutoff, np.ceil(2 * cutoff / box), 1).astype(int)
    offsets = np.indices(reps).reshape(3, -1).T * box  # copy 0 first: the cell itself
    n = len(x)
    a, b, rab = interacting_pairs((x[None] + offsets[:, None]).reshape(-1, 3), box * reps, cutoff)
    ia, ib, ca, cb = a % n, b % n, a // n, b // n
    # one stacked pair per image: the one whose lower-index bead sits in the cell itself
    keep = ((ia < ib) & (ca == 0)) | ((ib < ia) & (cb == 0))
    ia, ib, rab = ia[keep], ib[keep], rab[keep]
    flip = ia > ib
    return np.where(flip, ib, ia), np.where(flip, ia, ib), np.where(flip[:, None], -rab, rab)
