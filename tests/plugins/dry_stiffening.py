"""A test effect beside MoistureHardness: drier grains harder, but only below the reference water ratio
(an extra angle stiffness k_d max(0, 1.4 - w) on every bonded triplet; nothing at 1.4 and above),
where MoistureHardness' power law also softens the wetter grains. On moduli at W/R 1.2 alone the two
are not told apart; the modulus at 1.6 separates them."""

from riceomm.effects import Effect, Parameter
from riceomm.effects.intragrain import every_angle_force


class DryStiffening(Effect):
    parameters = {"k_d": Parameter(300.0, "epsilon/rad^2", "extra stiffness per unit water ratio below 1.4", low=0.0)}
    prefix = "drystiff"
    stress_role = "intra"
    physics = "drier grains are harder, wetter ones unchanged (a test effect)"
    moves = {"grain_apparent_modulus at water_ratio < 1.4": "+"}

    def add_to(self, system, assembly):
        dk = self["k_d"] * max(0.0, 1.4 - assembly.grain.spec.water_ratio)
        force = every_angle_force(self, f"{self.strength_name}*0.5*{dk:.17g}*(theta - theta0)^2", assembly)
        system.addForce(force)
        self._forces = [force]
