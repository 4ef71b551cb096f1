"""A user's effect in one file: run it with ``--plugin tests/plugins/starch_glue.py``."""

import numpy as np

from riceomm.effects import Effect, Parameter
from riceomm.effects.intergrain import inter_grain_force


class StarchGlue(Effect):
    """Sticky starch between grains: U(r) = -s eps_g (1 - r/r_g)^2 for r < r_g, other grains only."""

    parameters = {"eps_g": Parameter(0.5, "epsilon", "glue energy at contact", low=0.0),
                  "r_g": Parameter(1.6, "sigma", "glue range", low=1.0, high=2.5)}
    prefix = "glue"
    stress_role = "pair"
    physics = "short-range starch glue between grains"
    moves = {"grain_adhesion_force": "+"}
    plausible_strength = (0.0, 10.0)  # optional: x defaults you hold physical

    @property
    def cutoff(self):
        return self["r_g"]

    def add_to(self, system, assembly):
        expr = f"-{self.strength_name}*{self['eps_g']}*(1 - r/{self['r_g']})^2"
        self._forces = [inter_grain_force(self, expr, self.cutoff, assembly)]
        system.addForce(self._forces[0])

    def pair_energy_force(self, r, strength=None):
        s, e, rg = self.strength if strength is None else strength, self["eps_g"], self["r_g"]
        x = np.where(r < rg, 1 - r / rg, 0.0)
        return -s * e * x * x, -2 * s * e * x / rg
