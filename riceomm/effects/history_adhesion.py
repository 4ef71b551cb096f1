"""Adhesion that grows with the load a contact has carried (Luding's adhesive elasto-plastic contact)."""

from __future__ import annotations

import numpy as np

from .adhesion import WCA_CUTOFF
from .base import LIBRARY_PLAUSIBLE_STRENGTH, Parameter
from .intergrain import BeadStateEffect, near_pairs


class LoadHistoryAdhesion(BeadStateEffect):
    r"""Cohesion between grains proportional to the largest overlap the beads have carried.

    Each bead keeps :math:`h_i = \max_t \max_j (r_0 - r_{ij})_+` over beads j of other grains
    (r_0 = 2^(1/6) sigma, the LJ contact), updated every ``interval`` steps. Between beads of
    different grains:

    .. math::

        U(r) = -s\,k_c\,\tfrac12 (h_i + h_j)\, w(r),\quad
        w = \begin{cases} 1 & r \le r_0 \\ \left[1 - \left(\frac{r - r_0}{r_c - r_0}\right)^2\right]^2 & r_0 < r < r_c \end{cases}

    As in Luding's contact (MercuryDPM ``LinearPlasticViscoelasticInteraction``), a harder press
    leaves a stickier contact: the pull-off force rises with the preload, and a moulded ball keeps
    more of its compression. History is per bead, not per pair: a bead pressed by one neighbour is
    sticky to all (the cheap form OpenMM's per-particle parameters allow).
    """

    parameters = {
        "k_c": Parameter(20.0, "epsilon/sigma", "cohesion per unit of carried overlap", low=0.0),
        "range": Parameter(1.5, "sigma", "r_c: where the cohesion ends", low=WCA_CUTOFF, high=2.5, low_open=True),
        "interval": Parameter(50, "steps", "steps between history updates", low=1, high=100000),
    }
    prefix = "history"
    plausible_strength = LIBRARY_PLAUSIBLE_STRENGTH
    state_key = "h"
    pair_kind = "history"
    physics = "contacts get stickier with the largest overlap they carried (load-history cohesion)"
    moves = {"grain_adhesion_force": "+", "grain_adhesion_force slope in preload": "+", "spring_back": "-",
             "rice_ball_void_fraction": "-"}

    @property
    def cutoff(self) -> float:
        return self["range"]

    def expression(self) -> str:
        r0, rc = WCA_CUTOFF, self["range"]
        return (f"-{self.strength_name}*{self['k_c']:.17g}*0.5*(h1 + h2)*w;"
                f"w = select(step(r - {r0:.17g}), (1 - x^2)^2, 1); x = (r - {r0:.17g})/{rc - r0:.17g}")

    def pair_kernel_params(self) -> dict:
        return {"k": self["k_c"], "r0": WCA_CUTOFF}

    def next_state(self, positions, box, n_beads, old) -> np.ndarray:
        i, j, rij = near_pairs(self, positions, box, n_beads, WCA_CUTOFF)  # order-free maxima below
        delta = WCA_CUTOFF - np.linalg.norm(rij, axis=1)
        now = np.zeros(len(positions))
        np.maximum.at(now, i, delta)
        np.maximum.at(now, j, delta)
        return np.maximum(old, now)
