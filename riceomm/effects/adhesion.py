"""Bead-bead non-bonded effects: the cut-and-shifted LJ adhesion and the soft packing repulsion."""

from __future__ import annotations

import numpy as np
import openmm

from .base import Effect, check_number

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


class _PairEffect(Effect):
    """A CustomNonbondedForce between all non-excluded bead pairs (inter-grain and far intra-grain)."""

    pairwise = True
    global_name = ""

    def expression(self) -> str:  # pragma: no cover - abstract
        raise NotImplementedError

    def globals(self) -> dict:
        return {}

    @property
    def cutoff(self) -> float:
        return self["cutoff"]

    def add_to(self, system, model) -> None:
        force = periodic_pair_force(self.expression(), type(self).__name__, self.group, self.cutoff, model,
                                    {f"{self.global_name}_strength": self.strength, **self.globals()})
        system.addForce(force)
        self._forces = [force]

    def set_strength(self, context, value: float) -> None:
        self.strength = check_number(f"{type(self).__name__}.strength", value, low=0.0)
        context.setParameter(f"{self.global_name}_strength", self.strength)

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
        "epsilon": (1.0, "LJ well depth [epsilon]"),
        "sigma": (1.0, "LJ diameter [sigma]"),
        "cutoff": (ATTRACTIVE_CUTOFF, "cut-off radius [sigma]"),
    }
    group = 2
    global_name = "adhesion"

    def _validate(self, v):
        eps = check_number("epsilon", v["epsilon"], low=0.0)
        sig = check_number("sigma", v["sigma"], low=0.0, low_open=True)
        rc = check_number("cutoff", v["cutoff"], low=WCA_CUTOFF * sig * (1 - 1e-9))
        return {"epsilon": eps, "sigma": sig, "cutoff": rc}

    def _shift(self) -> float:
        sr6 = (self["sigma"] / self.cutoff) ** 6
        return sr6 * sr6 - sr6

    def expression(self) -> str:
        return (f"adhesion_strength*4*adhesion_epsilon*(sr6*sr6 - sr6 - ({self._shift():.17g}));"
                f"sr6=({self['sigma']:.17g}/r)^6")

    def globals(self):
        return {"adhesion_epsilon": self["epsilon"]}

    def set_epsilon(self, context, epsilon: float) -> None:
        """Change epsilon in a live Context [epsilon units]."""
        self.params["epsilon"] = check_number("epsilon", epsilon, low=0.0)
        context.setParameter("adhesion_epsilon", self["epsilon"])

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

    parameters = {"A": (10.0, "energy at full overlap [epsilon]"),
                  "cutoff": (WCA_CUTOFF, "range [sigma]")}
    group = 3
    global_name = "soft"

    def _validate(self, v):
        return {"A": check_number("A", v["A"], low=0.0),
                "cutoff": check_number("cutoff", v["cutoff"], low=0.0, low_open=True)}

    def expression(self) -> str:
        return f"soft_strength*{self['A']:.17g}*(1 - r/{self.cutoff:.17g})^2"

    def pair_energy_force(self, r, strength=None):
        s = self.strength if strength is None else strength
        r = np.asarray(r, dtype=float)
        x = 1 - r / self.cutoff
        inside = r < self.cutoff
        return (np.where(inside, s * self["A"] * x * x, 0.0),
                np.where(inside, 2 * s * self["A"] * x / self.cutoff, 0.0))
