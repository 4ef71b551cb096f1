"""Grain hardness: bond-angle stiffness K on every bonded triplet of a grain."""

from __future__ import annotations

import numpy as np
import openmm

from .base import Effect, Parameter, check_number


class GrainHardness(Effect):
    r"""Harmonic bond-angle potential inside each grain (OpenMM ``HarmonicAngleForce``).

    .. math::

        U = \sum_{(i,j,k)} \tfrac{1}{2}\, s K\, (\theta_{ijk} - \theta^0_{ijk})^2

    with :math:`\theta^0` the angle in the undeformed grain and :math:`s` the live strength.

    Parameters
    ----------
    K : float
        Angle stiffness [epsilon / rad^2], >= 0. Paper's Simulation 1: 10 ... 1000.
    """

    parameters = {"K": Parameter(100.0, "epsilon/rad^2", "bond-angle stiffness: the grain's hardness "
                                 "(paper: 10 ... 1000)", low=0.0)}
    group = 1
    prefix = "hardness"
    stress_role = "intra"
    physics = "harmonic bond-angle stiffness K on every bonded triplet: the paper's grain hardness"
    moves = {"grain_apparent_modulus": "+", "rice_ball_stress": "+", "rice_ball_void_fraction": "+"}

    plugin_kind = "angles"
    #: Context parameter of the live strength when the angles run in the C++ GrainBondedForce.
    plugin_parameter = "hardness_strength"

    @property
    def context_parameters(self):
        return [self.plugin_parameter] if getattr(self, "_plugin", False) else []

    def plugin_rows(self, model):
        """Rows (i, j, k, theta0 [rad], K [epsilon/rad^2]) for the C++ ``GrainBondedForce``; shape (n, 5)."""
        if hasattr(model, "angle_table"):
            idx, th = model.angle_table()
            return np.column_stack([idx, th, np.full(len(th), self["K"])]).astype(float)
        rows = np.array([(i, j, k, th, self["K"]) for i, j, k, th in model.angles()], dtype=float)
        return rows.reshape(-1, 5)

    def add_to(self, system, model) -> None:
        self._plugin = False
        force = openmm.HarmonicAngleForce()
        force.setForceGroup(self.group)
        force.setName("GrainHardness")
        k = self["K"] * self.strength
        for i, j, l, th in model.angles():
            force.addAngle(i, j, l, th, k)
        system.addForce(force)
        self._forces = [force]

    def set_strength(self, context, value: float) -> None:
        self.strength = check_number("GrainHardness.strength", value, low=0.0)
        if getattr(self, "_plugin", False):
            context.setParameter(self.plugin_parameter, self.strength)
            return
        set_angle_stiffness(self._forces[0], context, self["K"] * self.strength)


def set_angle_stiffness(force, context, k: float) -> None:
    """Give every angle of a HarmonicAngleForce the stiffness ``k`` [epsilon/rad^2] in a live Context."""
    for n in range(force.getNumAngles()):
        i, j, l, th, _ = force.getAngleParameters(n)
        force.setAngleParameters(n, i, j, l, th, k)
    force.updateParametersInContext(context)
