"""Plastic flow of grains: rest angles that yield and creep toward the deformed shape."""

from __future__ import annotations

import numpy as np
import openmm

from ..kernels import plugin
from .base import LIBRARY_PLAUSIBLE_STRENGTH, Effect, Parameter
from .intergrain import EveryNSteps, state_arrays


def bond_angles(x, idx) -> np.ndarray:
    """Angles [rad] (n,) of the triplets ``idx`` (n, 3) (j the vertex) at positions x [sigma]."""
    a = x[idx[:, 0]] - x[idx[:, 1]]
    b = x[idx[:, 2]] - x[idx[:, 1]]
    c = np.einsum("ij,ij->i", a, b) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    return np.arccos(np.clip(c, -1.0, 1.0))


class PlasticCreep(Effect):
    r"""Each bond angle carries a plastic shift p of its rest angle (per-angle state). Beyond a yield
    angle the rest angle creeps toward the current one (a Bingham-like flow rule):

    .. math::

        \dot p = \frac{\operatorname{sign}(e)\,(|e| - \theta_y)_+}{\tau_p},\quad e = \theta - \theta^0 - p,
        \qquad U = s\,\tfrac12 k_p\,[(\theta - \theta^0 - p)^2 - (\theta - \theta^0)^2]

    With the base term :math:`\tfrac12 K(\theta - \theta^0)^2` and k_p = K the sum at s = 1 is the
    hardness about the shifted rest angle: the grain keeps a permanent flattening after a press
    (Walton-Braun's residual overlap inside the grain). p is updated every ``interval`` steps.

    U is linear in the angle, :math:`s\,k_p\,[p^2/2 - p\,(\theta - \theta^0)]`: with bonded="plugin"
    (harmonic bonds) one row per angle of a C++ GrainBondedForce of angles alone with that linear
    term (``plugin_rows``), set live by the updater (:func:`riceomm.kernels.plugin.set_angle_linear`);
    else one CustomAngleForce.
    """

    parameters = {
        "k_p": Parameter(100.0, "epsilon/rad^2", "stiffness whose rest angle flows (the model's K)", low=0.0),
        "yield_angle": Parameter(0.05, "rad", "elastic range theta_y of an angle", low=0.0, high=1.0),
        "tau_p": Parameter(10.0, "tau", "creep time of the flow rule", low=0.0, low_open=True),
        "interval": Parameter(100, "steps", "steps between updates of the rest angles", low=1, high=100000),
    }
    prefix = "plastic"
    plausible_strength = LIBRARY_PLAUSIBLE_STRENGTH
    stress_role = "intra"
    physics = "grains flow plastically: rest angles yield and creep toward the deformed shape"
    moves = {"spring_back": "-", "rice_ball_void_fraction": "-", "rice_ball_stress at large strain": "-"}

    plugin_kind = "own_angles"

    def _angles(self, assembly) -> None:
        idx, th = assembly.angle_table()
        self._idx, self._theta0 = np.asarray(idx), np.asarray(th, float)
        if "p" not in self.state or len(self.state["p"]) != len(th):
            self.state = {"p": np.zeros(len(th))}
        self._dt = None

    def plugin_rows(self, assembly) -> np.ndarray:
        """(n_angles, 7) rows i, j, k, theta0 [rad], K = 0, L = -k_p p [epsilon/rad], C = k_p p^2/2 [epsilon]."""
        self._angles(assembly)
        n, p = len(self._theta0), self.state["p"]
        return np.column_stack([self._idx, self._theta0, np.zeros(n), *self._linear(p)]).astype(float)

    def _linear(self, p):
        return -self["k_p"] * p, 0.5 * self["k_p"] * p * p

    def add_to(self, system, assembly) -> None:
        self._angles(assembly)
        f = self._own(openmm.CustomAngleForce(
            f"{self.strength_name}*0.5*{self['k_p']:.17g}*((theta - theta0 - p)^2 - (theta - theta0)^2)"))
        f.addPerAngleParameter("theta0")
        f.addPerAngleParameter("p")
        for (i, j, k), t, p in zip(self._idx.tolist(), self._theta0.tolist(), self.state["p"].tolist()):
            f.addAngle(i, j, k, [t, p])
        system.addForce(f)
        self._forces = [f]

    def updaters(self, simulation, assembly):
        self._dt = simulation.integrator.getStepSize()._value  # ps = tau
        return [EveryNSteps(self, assembly, self["interval"])]

    def update(self, context, assembly) -> None:
        x, _, _ = state_arrays(context)
        e = bond_angles(x, self._idx) - self._theta0 - self.state["p"]
        over = np.abs(e) - self["yield_angle"]
        if not np.any(over > 0):
            return
        rate = np.sign(e) * np.clip(over, 0.0, None) / self["tau_p"]
        step = np.clip(rate * self._dt * self["interval"], -np.abs(e), np.abs(e))  # never past the current angle
        self.state["p"] = self.state["p"] + np.where(over > 0, step, 0.0)
        self.push_state(context, np.nonzero(over > 0)[0])

    def push_state(self, context, indices=None) -> None:
        (f,) = self._forces
        if getattr(self, "_plugin", False):  # the kernel reads L, C at its next evaluation
            rows = np.arange(len(self._idx)) if indices is None else np.asarray(indices)
            plugin.set_angle_linear(f, rows, *self._linear(self.state["p"][rows]))
            return
        for n in (range(len(self._idx)) if indices is None else indices.tolist()):
            i, j, k = self._idx[n].tolist()
            f.setAngleParameters(n, i, j, k, [float(self._theta0[n]), float(self.state["p"][n])])
        f.updateParametersInContext(context)
