"""Excluded volume inside a grain: beads two bonds apart may not overlap."""

from __future__ import annotations

import numpy as np
import openmm

from .base import Effect, Parameter


class GrainCore(Effect):
    r"""WCA repulsion between the two outer beads of every bonded triplet (1-3 pairs) of a grain.

    .. math::

        U(r) = s\,4\varepsilon_c\left[\left(\tfrac{\sigma_c}{r}\right)^{12} - \left(\tfrac{\sigma_c}{r}\right)^{6}
               + \tfrac14\right], \qquad r < 2^{1/6}\sigma_c

    Adhesion is switched off inside a grain (its elasticity is the constraints plus K), which
    would let a soft grain fold two bonds onto each other until two beads overlap - unphysical,
    and fatal to the constraint solver. With sigma_c = 0.85 sigma the range 2^(1/6) sigma_c =
    0.954 sigma lies below the shortest 1-3 distance of the undeformed grain (1 sigma, the 60
    degree triplets), so the term is exactly zero at rest and K alone sets the small-strain hardness.

    Parameters
    ----------
    epsilon : float
        [epsilon], > 0.
    sigma : float
        [sigma], in (0, 2^(-1/6)) so that the undeformed grain feels nothing.
    """

    parameters = {"epsilon": Parameter(1.0, "epsilon", "WCA energy", low=0.0, low_open=True),
                  "sigma": Parameter(0.85, "sigma", "WCA diameter, below 2^(-1/6) so the undeformed grain feels "
                                     "nothing", low=0.0, high=2 ** (-1 / 6), low_open=True, high_open=True)}
    group = 6
    prefix = "core"
    stress_role = "intra"
    physics = "WCA repulsion of the outer beads of each bonded triplet: a grain cannot fold through itself"
    moves = {"rice_ball_stress": "+"}

    plugin_kind = "cores"
    #: Context parameter of the live strength (the same name in the C++ GrainBondedForce).
    plugin_parameter = "core_strength"

    @staticmethod
    def pairs(model) -> np.ndarray:
        """The 1-3 pairs (i < k) of every angle, sorted, shape (n, 2) int."""
        if hasattr(model, "grain") and hasattr(model, "_tile"):  # a GrainAssembly: one grain's pairs, tiled
            return model._tile(np.unique(np.sort(model.grain.angles[:, [0, 2]], axis=1), axis=0))
        return np.array(sorted({(min(i, k), max(i, k)) for i, _j, k, _th in model.angles()}), dtype=int).reshape(-1, 2)

    def plugin_rows(self, model):
        """Rows (i, k, sigma_c [sigma], eps_c [epsilon]) of the 1-3 pairs for the C++ ``GrainBondedForce``;
        shape (n, 4)."""
        pairs = self.pairs(model)
        return np.column_stack([pairs, np.full(len(pairs), self["sigma"]),
                                np.full(len(pairs), self["epsilon"])]).astype(float)

    def add_to(self, system, model) -> None:
        rc = 2 ** (1 / 6) * self["sigma"]
        force = openmm.CustomBondForce(
            f"{self.strength_name}*step({rc:.17g} - r)*4*{self['epsilon']:.17g}*(sr6*sr6 - sr6 + 0.25);"
            f"sr6=({self['sigma']:.17g}/r)^6")
        self._own(force)
        # Grains are whole in the Context (bonds and angles are not periodic either); the
        # periodic form gave the same numbers at 2.4x the cost (1.4 vs 0.6 ms/step, 27 grains).
        force.setUsesPeriodicBoundaryConditions(False)
        for i, k in self.pairs(model).tolist():
            force.addBond(i, k, [])
        system.addForce(force)
        self._forces = [force]
