"""Bead-bead non-bonded effects: the cut-and-shifted LJ adhesion and the soft packing repulsion."""

from __future__ import annotations

import numpy as np
import openmm

from .base import Effect, Parameter

WCA_CUTOFF = 2.0 ** (1.0 / 6.0)  # sigma: purely repulsive setting
ATTRACTIVE_CUTOFF = 2.5  # sigma: the paper's "gravitational" (attractive) setting


def periodic_pair_force(expression: str, name: str, group: int, cutoff: float, model, global_params: dict):
    """A CustomNonbondedForce over all beads of ``model``, periodic cut-off [sigma], its exclusions, no
    long-range correction, with the given global parameters."""
    force = openmm.CustomNonbondedForce(expression)
    force.setName(name)
    force.setForceGroup(group)
    for key, value in global_params.items():
        force.addGlobalParameter(key, value)
    force.setNonbondedMethod(openmm.CustomNonbondedForce.CutoffPeriodic)
    force.setCutoffDistance(cutoff)
    force.setUseLongRangeCorrection(False)
    for _ in range(model.n_particles):
        force.addParticle([])
    for i, j in model.excluded_pairs():
        force.addExclusion(int(i), int(j))
    return force


class _PairEffect(Effect, register=False):
    """A CustomNonbondedForce between all non-excluded bead pairs (inter-grain and far intra-grain)."""

    stress_role = "pair"

    def expression(self) -> str:  # pragma: no cover - abstract
        raise NotImplementedError

    def globals(self) -> dict:
        return {}

    @property
    def cutoff(self) -> float:
        return self["cutoff"]

    @property
    def context_parameters(self):
        return [self.strength_name, *self.globals()]

    def add_to(self, system, model) -> None:
        force = periodic_pair_force(self.expression(), type(self).__name__, self.group, self.cutoff, model,
                                    {self.strength_name: self.strength, **self.globals()})
        system.addForce(force)
        self._forces = [force]

    def pair_energy_force(self, r: np.ndarray, strength: float | None = None):
        """Energy [epsilon] and force magnitude -dU/dr [epsilon/sigma] at distances r [sigma], shape (n,)."""
        raise NotImplementedError


class LJAdhesion(_PairEffect):
    r"""Lennard-Jones adhesion between beads, cut and shifted to zero at the cutoff.

    .. math::

        U(r) = s\,4\varepsilon\left[\left(\tfrac{\sigma}{r}\right)^{12} - \left(\tfrac{\sigma}{r}\right)^{6}
               - \left(\tfrac{\sigma}{r_c}\right)^{12} + \left(\tfrac{\sigma}{r_c}\right)^{6}\right],
        \qquad r < r_c

    ``cutoff = 2.5`` sigma is the paper's attractive setting, ``2**(1/6)`` sigma the purely
    repulsive one (WCA). Epsilon is a global parameter ``adhesion_epsilon`` of the Context, so an
    epsilon sweep can reuse one System.

    Parameters
    ----------
    epsilon : float
        Well depth [epsilon units], >= 0 (paper: 0.5 ... 2.0).
    sigma : float
        Bead diameter [sigma], > 0 (1 by definition of the unit).
    cutoff : float
        Cut-off radius [sigma], >= 2^(1/6) sigma.
    """

    parameters = {
        "epsilon": Parameter(1.0, "epsilon", "LJ well depth (the paper's adhesion, 0.5 ... 2.0)", low=0.0),
        "sigma": Parameter(1.0, "sigma", "LJ diameter (1 by definition of the unit)", low=0.0, low_open=True),
        "cutoff": Parameter(ATTRACTIVE_CUTOFF, "sigma", "cut-off radius: 2.5 attractive, 2^(1/6) purely repulsive",
                            low=WCA_CUTOFF * (1 - 1e-9)),
    }
    group = 2
    prefix = "adhesion"
    physics = "cut-and-shifted 12-6 Lennard-Jones between beads: the paper's stickiness epsilon"
    moves = {"grain_adhesion_force": "+", "rice_ball_stress": "+", "rice_ball_void_fraction": "-"}

    def _validate(self, v):
        if v["cutoff"] < WCA_CUTOFF * v["sigma"] * (1 - 1e-9):
            raise ValueError(f"LJAdhesion.cutoff={v['cutoff']!r} is below 2^(1/6) sigma={WCA_CUTOFF * v['sigma']:.6g}")
        return v

    @property
    def epsilon_name(self) -> str:
        return f"{self.prefix}_epsilon"

    def _shift(self) -> float:
        sr6 = (self["sigma"] / self.cutoff) ** 6
        return sr6 * sr6 - sr6

    def expression(self) -> str:
        return (f"{self.strength_name}*4*{self.epsilon_name}*(sr6*sr6 - sr6 - ({self._shift():.17g}));"
                f"sr6=({self['sigma']:.17g}/r)^6")

    def globals(self):
        return {self.epsilon_name: self["epsilon"]}

    def set_epsilon(self, context, epsilon: float) -> None:
        """Change epsilon in a live Context [epsilon units]."""
        self.params["epsilon"] = self.parameters["epsilon"].check("LJAdhesion.epsilon", epsilon)
        context.setParameter(self.epsilon_name, self["epsilon"])

    def pair_energy_force(self, r, strength=None):
        s = self.strength if strength is None else strength
        r = np.asarray(r, dtype=float)
        sr6 = (self["sigma"] / r) ** 6
        e = 4 * self["epsilon"] * s * (sr6 * sr6 - sr6 - self._shift())
        f = 24 * self["epsilon"] * s * (2 * sr6 * sr6 - sr6) / r
        inside = r < self.cutoff
        return np.where(inside, e, 0.0), np.where(inside, f, 0.0)


class SoftRepulsion(_PairEffect):
    r"""Soft, force-capped repulsion used to pack overlapping grains before the real LJ.

    .. math::

        U(r) = s\,A\,(1 - r/r_c)^2, \qquad r < r_c

    The force is at most 2A/r_c, so overlapping grains are pushed apart without blowing up.

    Parameters
    ----------
    A : float
        Energy at full overlap [epsilon], >= 0.
    cutoff : float
        Range [sigma], > 0 (default 2^(1/6) sigma, the LJ contact distance).
    """

    parameters = {"A": Parameter(10.0, "epsilon", "energy at full overlap", low=0.0),
                  "cutoff": Parameter(WCA_CUTOFF, "sigma", "range", low=0.0, low_open=True)}
    group = 3
    prefix = "soft"
    physics = "force-capped soft repulsion that separates overlapping grains while a packing is built"
    moves = {}

    def expression(self) -> str:
        return f"{self.strength_name}*{self['A']:.17g}*(1 - r/{self.cutoff:.17g})^2"

    def pair_energy_force(self, r, strength=None):
        return soft_pair(r, self["A"], self.cutoff, self.strength if strength is None else strength)


def soft_pair(r, A: float, cutoff: float, s: float = 1.0):
    """Energy [epsilon] and -dU/dr [epsilon/sigma] of U = s A (1 - r/cutoff)^2 (r < cutoff) at r [sigma] (n,)."""
    r = np.asarray(r, dtype=float)
    x = 1 - r / cutoff
    inside = r < cutoff
    return np.where(inside, s * A * x * x, 0.0), np.where(inside, 2 * s * A * x / cutoff, 0.0)
