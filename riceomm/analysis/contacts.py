"""Grain-grain contacts and the coordination number."""

from __future__ import annotations

import numpy as np

from .pairs import interacting_pairs

#: Default contact distance [sigma]: 1.1 x the LJ minimum 2^(1/6) sigma, past thermal rattling
#: (kT = 0.026 epsilon) but well inside the 2.5 sigma cutoff.
CONTACT_DISTANCE = 1.1 * 2.0 ** (1.0 / 6.0)


def grain_contacts(positions, box, n_beads: int, contact_distance: float = CONTACT_DISTANCE):
    """Pairs of distinct grains with at least one bead pair closer than ``contact_distance`` [sigma].

    Returns
    -------
    ndarray of int, shape (n_contacts, 2)
        Grain pairs (I < J).
    """
    x = np.asarray(positions, dtype=float)
    i, j, _ = interacting_pairs(x, box, contact_distance)
    gi, gj = i // n_beads, j // n_beads
    keep = gi != gj
    pairs = np.stack([np.minimum(gi, gj)[keep], np.maximum(gi, gj)[keep]], axis=1)
    return np.unique(pairs, axis=0) if len(pairs) else pairs.reshape(0, 2)


def coordination_number(contacts, n_grains: int) -> float:
    """Mean contacts per grain (dimensionless): 2 n_contacts / n_grains."""
    return 2.0 * len(contacts) / n_grains
