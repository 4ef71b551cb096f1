"""Liquid bridges between grains (Willett's capillary force): form at contact, break at a rupture distance."""

from __future__ import annotations

import math

import numpy as np

from .adhesion import WCA_CUTOFF
from .base import LIBRARY_PLAUSIBLE_STRENGTH, Parameter
from .intergrain import BeadStateEffect, near_pairs

A_WILLETT, B_WILLETT = 1.05, 2.5
Q_WILLETT = math.sqrt(4 * B_WILLETT - A_WILLETT ** 2)


def _g(x):
    """Antiderivative of 1/(1 + a x + b x^2) (Willett's separation law)."""
    return 2.0 / Q_WILLETT * np.arctan((2 * B_WILLETT * x + A_WILLETT) / Q_WILLETT)


class CapillaryBridge(BeadStateEffect):
    r"""Willett's liquid-bridge force between wetted beads of different grains, with hysteresis.

    .. math::

        F(s) = \frac{F_0}{1 + 1.05\,\hat S + 2.5\,\hat S^2}, \quad \hat S = \frac{s}{L},\quad s = r - r_0,

    attractive for r_0 < r < r_0 + s_c (the bridge; F_0 = 2 pi R gamma cos(theta), L = sqrt(V/R)),
    F_0 below contact. A bead is *wet* (per-bead state, updated every ``interval`` steps) once it has
    touched a bead of another grain (r < r_0) and until no such bead is within r_0 + s_c: bridges
    form at contact and break only at rupture (MercuryDPM ``LiquidBridgeWilletInteraction``).
    Energy: U = -s F_0 [L (G(S_c) - G(S)) + (r_0 - r)_+], G the antiderivative of the law.
    """

    parameters = {
        "F0": Parameter(1.0, "epsilon/sigma", "bridge force at contact, 2 pi R gamma cos(theta)", low=0.0),
        "L": Parameter(0.2, "sigma", "length scale sqrt(V/R) of the bridge volume", low=0.0, low_open=True),
        "rupture": Parameter(0.5, "sigma", "separation s_c where the bridge breaks", low=0.0, high=1.3,
                             low_open=True),
        "interval": Parameter(20, "steps", "steps between updates of the wet state", low=1, high=100000),
    }
    prefix = "bridge"
    plausible_strength = LIBRARY_PLAUSIBLE_STRENGTH
    state_key = "wet"
    pair_kind = "bridge"
    physics = "liquid bridges: Willett's capillary force, formed at contact, broken at a rupture distance"
    moves = {"grain_adhesion_force": "+", "rice_ball_void_fraction": "-", "pull_off_displacement": "+"}

    @property
    def cutoff(self) -> float:
        return WCA_CUTOFF + self["rupture"]

    def expression(self) -> str:
        r0, L = WCA_CUTOFF, self["L"]
        gc = float(_g(self["rupture"] / L))
        return (f"-{self.strength_name}*{self['F0']:.17g}*wet1*wet2*({L:.17g}*({gc:.17g} - g) + max(0, {r0:.17g} - r));"
                f"g = 2/{Q_WILLETT:.17g}*atan((2*{B_WILLETT}*S + {A_WILLETT})/{Q_WILLETT:.17g});"
                f"S = max(0, r - {r0:.17g})/{L:.17g}")

    def pair_kernel_params(self) -> dict:
        return {"k": self["F0"], "r0": WCA_CUTOFF, "lb": self["L"]}

    def next_state(self, positions, box, n_beads, old) -> np.ndarray:
        i, j, rij = near_pairs(self, positions, box, n_beads, self.cutoff)  # order-free sums below
        r = np.linalg.norm(rij, axis=1)
        touch = np.zeros(len(positions), bool)
        near = np.zeros(len(positions), bool)
        c = r < WCA_CUTOFF
        touch[i[c]] = touch[j[c]] = True
        near[i] = near[j] = True
        return np.where(touch, 1.0, np.where(near, old, 0.0))
