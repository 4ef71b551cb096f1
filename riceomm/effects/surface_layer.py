"""A soft surface layer (gelatinised starch) around each grain: a compliant shell before the hard contact."""

from __future__ import annotations

from .adhesion import WCA_CUTOFF, soft_pair
from .base import LIBRARY_PLAUSIBLE_STRENGTH, Effect, Parameter
from .intergrain import inter_grain_force


class SoftSurfaceLayer(Effect):
    r"""Soft repulsion of a gel shell of thickness t between beads of different grains.

    .. math::

        U(r) = s\,A\,(1 - r/r_s)^2, \qquad r < r_s = 2^{1/6}\sigma + 2t

    The shells meet before the beads do and carry load at a small stiffness (Singh, Magnanimo and
    Luding's soft shell on a stiff core): the small-strain stress and the density of a moulded
    ball fall, the contacts per grain fall, the grain itself is as hard as before.
    """

    parameters = {
        "A": Parameter(2.0, "epsilon", "energy of two shells pressed to r = 0", low=0.0),
        "thickness": Parameter(0.15, "sigma", "shell thickness t", low=0.0, high=1.0, low_open=True),
    }
    prefix = "shell"
    plausible_strength = LIBRARY_PLAUSIBLE_STRENGTH
    stress_role = "pair"
    physics = "soft gelatinised-starch shell: soft repulsion between grains out to 2^(1/6) sigma + 2t"
    moves = {"rice_ball_void_fraction": "+", "rice_ball_coordination_number": "-",
             "rice_ball_inflection_strain": "+", "grain_apparent_modulus": "0"}

    @property
    def cutoff(self) -> float:
        return WCA_CUTOFF + 2 * self["thickness"]

    def add_to(self, system, assembly) -> None:
        f = inter_grain_force(self, f"{self.strength_name}*{self['A']:.17g}*(1 - r/{self.cutoff:.17g})^2",
                              self.cutoff, assembly)
        system.addForce(f)
        self._forces = [f]

    def pair_energy_force(self, r, strength=None):
        """Energy [epsilon] and -dU/dr [epsilon/sigma] at r [sigma] (n,). Intra-grain pairs carry it here
        too; in the grain-level stress they cancel (R = 0), as in the force they are absent."""
        return soft_pair(r, self["A"], self.cutoff, self.strength if strength is None else strength)
