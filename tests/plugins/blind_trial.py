"""Two hidden effects for a blind test of riceomm's diagnosis loop (outside its library), written by a
helper session on 2026-12-20 for a blind trial (README: "Tried on effects none of the loop's authors
wrote").

YieldSoftening  (intra): the grain's starch network cracks once an angle is bent past a yield
    angle: beyond theta_y each bonded triplet loses part of its stiffness,
    U = -s * 0.5 * k_y * max(0, |theta - theta0| - theta_y)^2   (k_y < K keeps the grain stable).
    Small strains (the modulus) untouched; the grain curve sags at large compression.

AmyloseBridging (pair): leached amylose strands bridge two grains a little apart: a weak attraction
    whose well lies at r0 = 2.1 sigma, well beyond LJ's (1.12 sigma), zero at contact,
    U(r) = -s * A * (1 - x^2)^2,  x = (r - r0)/h,  |x| < 1   (C1-smooth at both ends).
"""

import numpy as np

from riceomm.effects import Effect, Parameter
from riceomm.effects.intergrain import inter_grain_force
from riceomm.effects.intragrain import every_angle_force


class YieldSoftening(Effect):
    parameters = {"k_y": Parameter(60.0, "epsilon/rad^2", "stiffness lost beyond the yield angle", low=0.0),
                  "theta_y": Parameter(0.08, "rad", "yield angle of a bonded triplet", low=0.0, high=1.0)}
    prefix = "yieldsoft"
    stress_role = "intra"
    physics = "grains soften once bent past a yield angle (starch network cracks at large compression)"
    moves = {"grain_compression_stress at large strain": "-"}
    plausible_strength = (0.0, 1.6)  # k_y * s must stay below K = 100

    def add_to(self, system, assembly):
        expr = f"-{self.strength_name}*0.5*{self['k_y']:.17g}*max(0, abs(theta - theta0) - {self['theta_y']:.17g})^2"
        force = every_angle_force(self, expr, assembly)
        system.addForce(force)
        self._forces = [force]


class AmyloseBridging(Effect):
    parameters = {"A": Parameter(0.3, "epsilon", "depth of the bridging well", low=0.0),
                  "r0": Parameter(2.1, "sigma", "centre of the well", low=1.2, high=3.0),
                  "h": Parameter(0.8, "sigma", "half width of the well", low=0.05, high=1.0)}
    prefix = "amylose"
    stress_role = "pair"
    physics = "amylose strands bridge grains a little apart: weak attraction centred at 2.1 sigma"
    moves = {"grain_adhesion_force": "+", "pull_off_displacement": "+"}
    plausible_strength = (0.0, 10.0)

    @property
    def cutoff(self):
        return self["r0"] + self["h"]

    def add_to(self, system, assembly):
        r0, h = f"{self['r0']:.17g}", f"{self['h']:.17g}"
        expr = f"-{self.strength_name}*{self['A']:.17g}*step(1 - x*x)*(1 - x*x)^2; x = (r - {r0})/{h}"
        self._forces = [inter_grain_force(self, expr, self.cutoff, assembly)]
        system.addForce(self._forces[0])

    def pair_energy_force(self, r, strength=None):
        s = self.strength if strength is None else strength
        a, r0, h = self["A"], self["r0"], self["h"]
        r = np.asarray(r, dtype=float)
        x = (r - r0) / h
        inside = np.abs(x) < 1
        q = np.where(inside, 1 - x * x, 0.0)
        u = -s * a * q * q
        f = np.where(inside, -4 * s * a * x * q / h, 0.0)  # -dU/dr
        return u, f
