r"""Grain-level stress tensor: what grains transmit to each other.

.. math::

    P_{ab} = \frac{1}{V}\Big[\sum_I M_I V_{I,a} V_{I,b} + \sum_{\text{bead pairs } (i,j)} R^{ij}_{a} f^{ij}_{b}\Big],
    \qquad R^{ij} = r_{ij} - d_i + d_j

with :math:`r_{ij}` the minimum-image bead separation, :math:`d_i = x_i - R_{I(i)}` a bead's
offset from its grain centre, and :math:`f^{ij}` the force on bead i from bead j. For a pair of
one grain in the same image :math:`R^{ij} = 0`: intra-grain forces (and constraint forces) cancel.
Compressive stress is positive. Units: epsilon / sigma^3.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .pairs import interacting_pairs


@dataclass
class GrainStress:
    """Stress parts [epsilon/sigma^3], each shape (3, 3); ``virial`` [epsilon] is W = sum R (x) f."""

    virial: np.ndarray
    kinetic: np.ndarray
    volume: float

    @property
    def configurational(self) -> np.ndarray:
        return self.virial / self.volume

    @property
    def total(self) -> np.ndarray:
        return (self.kinetic + self.virial) / self.volume


def grain_stress(positions, box, n_beads: int, pair_effects, excluded, velocities=None,
                 bead_mass: float = 1.0) -> GrainStress:
    """Grain-level stress of one configuration.

    Parameters
    ----------
    positions : ndarray, shape (n, 3)
        Bead positions [sigma], grain by grain, each grain unwrapped.
    box : ndarray, shape (3,) or (3, 3)
        Box edges or vectors [sigma].
    n_beads : int
        Beads per grain.
    pair_effects : iterable
        Objects with ``cutoff`` [sigma] and ``pair_energy_force(r) -> (U, -dU/dr)``.
    excluded : ndarray of int, shape (m, 2)
        Pairs without pair interaction.
    velocities : ndarray, shape (n, 3), optional
        Bead velocities [sigma/tau] for the kinetic part.
    bead_mass : float
        [m].
    """
    x = np.asarray(positions, dtype=float)
    ng = len(x) // n_beads
    centres = x.reshape(ng, n_beads, 3).mean(axis=1)
    d = x - np.repeat(centres, n_beads, axis=0)
    box = np.asarray(box, dtype=float)
    volume = float(np.prod(box)) if box.shape == (3,) else float(abs(np.linalg.det(box)))
    w = np.zeros((3, 3))
    for eff in pair_effects:
        i, j, rij = interacting_pairs(x, box, eff.cutoff, excluded)
        if not len(i):
            continue
        r = np.linalg.norm(rij, axis=1)
        _, fmag = eff.pair_energy_force(r)
        f = rij * (fmag / r)[:, None]
        big_r = rij - d[i] + d[j]
        w += big_r.T @ f
    k = np.zeros((3, 3))
    if velocities is not None:
        v = np.asarray(velocities, dtype=float).reshape(ng, n_beads, 3).mean(axis=1)
        k = (n_beads * bead_mass) * v.T @ v
    return GrainStress(virial=w, kinetic=k, volume=volume)
