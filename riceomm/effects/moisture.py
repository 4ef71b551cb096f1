"""Moisture-dependent hardness: a drier grain is harder (Fig. 2's grain moduli fall with the water ratio)."""

from __future__ import annotations

import numpy as np
import openmm

from .base import LIBRARY_PLAUSIBLE_STRENGTH, Effect, Parameter, check_number
from .hardness import set_angle_stiffness


class MoistureHardness(Effect):
    r"""Extra bond-angle stiffness that follows the grain's water ratio w (its Table 1 shape).

    .. math::

        U = s \sum_{(i,j,k)} \tfrac12\,\Delta K\,(\theta_{ijk} - \theta^0_{ijk})^2, \qquad
        \Delta K = K_\mathrm{ref}\left[\left(w_\mathrm{ref}/w\right)^{n} - 1\right]

    Zero at the reference water ratio (the calibration anchor), positive for drier rice, negative
    for wetter (``K + Delta K >= 0`` is required). The paper's moduli 100.4, 70.0, 60.8 kPa at
    w = 1.2, 1.4, 1.6 against a model whose modulus does not depend on w point to n of about 2.3.
    """

    parameters = {
        "K_ref": Parameter(100.0, "epsilon/rad^2", "stiffness the moisture law multiplies (the model's K)", low=0.0),
        "n": Parameter(2.3, "1", "exponent of the water-ratio law", low=0.0, high=20.0),
        "w_ref": Parameter(1.4, "1", "water ratio where the term vanishes", low=0.5, high=3.0),
    }
    prefix = "moisture"
    plausible_strength = LIBRARY_PLAUSIBLE_STRENGTH
    stress_role = "intra"
    physics = "grain hardness K rises as the water ratio falls: K (w_ref/w)^n"
    moves = {"grain_apparent_modulus at water_ratio < w_ref": "+",
             "grain_apparent_modulus at water_ratio > w_ref": "-", "rice_ball_stress at water_ratio < w_ref": "+"}

    def delta_K(self, water_ratio: float) -> float:
        """Extra stiffness [epsilon/rad^2] at ``water_ratio``."""
        return self["K_ref"] * ((self["w_ref"] / water_ratio) ** self["n"] - 1.0)

    def vanishes_for(self, water_ratio: float) -> bool:
        """At w_ref (Delta K = 0 exactly) or at strength 0 the angles' extra stiffness is 0."""
        return self.strength == 0.0 or self.delta_K(float(water_ratio)) == 0.0

    #: With bonded="plugin" (harmonic bonds) the engine builds its angles as a C++ GrainBondedForce of
    #: angles alone in its own group (``plugin_rows``; 3x cheaper than OpenMM's HarmonicAngleForce);
    #: its live strength is then a Context parameter.
    plugin_kind = "own_angles"

    @property
    def context_parameters(self):
        # plugged: the live strength; native: it is in the angles' k (OpenMM's HarmonicAngleForce, 2x
        # cheaper than a custom one)
        return [self.strength_name] if getattr(self, "_plugin", False) else []

    def plugin_rows(self, assembly) -> np.ndarray:
        """(n_angles, 5) rows i, j, k, theta0 [rad], Delta K [epsilon/rad^2] at the assembly's water ratio."""
        self._dk = self.delta_K(assembly.grain.spec.water_ratio)
        idx, th = assembly.angle_table()
        return np.column_stack([idx, th, np.full(len(th), self._dk)]).astype(float)

    def add_to(self, system, assembly) -> None:
        self._dk = self.delta_K(assembly.grain.spec.water_ratio)
        force = openmm.HarmonicAngleForce()
        force.setName("MoistureHardness")
        force.setForceGroup(self.group)
        idx, th = assembly.angle_table()
        for (i, j, k), t in zip(np.asarray(idx).tolist(), np.asarray(th).tolist()):
            force.addAngle(i, j, k, t, self._dk * self.strength)
        system.addForce(force)
        self._forces = [force]

    def set_strength(self, context, value: float) -> None:
        self.strength = check_number("MoistureHardness.strength", value, low=0.0)
        if getattr(self, "_plugin", False):
            context.setParameter(self.strength_name, self.strength)
            return
        set_angle_stiffness(self._forces[0], context, self._dk * self.strength)
