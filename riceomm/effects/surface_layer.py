"""A soft surface layer (gelatinised starch) around each grain: a compliant shell before the hard contact."""

from __future__ import annotations

from typing import ClassVar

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

    With ``build_system(lj="plugin")`` the term is riceomm's C++ GrainPairForce of kind "soft" (the
    same energy and forces; the run may stay on the Reference platform), else an OpenMM
    CustomNonbondedForce. A subclass that gives its own ``add_to``, ``cutoff`` or pair term keeps the
    CustomNonbondedForce.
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
    #: The GrainPairForce kind that computes this term (``riceomm.model.assembly``), or None.
    pair_kind: ClassVar[str | None] = "soft"

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        if "pair_kind" not in cls.__dict__ and any(k in cls.__dict__ for k in ("add_to", "cutoff", "pair_energy_force")):
            cls.pair_kind = None  # its own term: the kernel's would not be it

    def pair_kernel_params(self) -> dict:
        """The kernel's k [epsilon] (the term's A)."""
        return {"k": self["A"]}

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
