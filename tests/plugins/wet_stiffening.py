"""An effect outside riceomm's library, for the blind test: wetter grains are *harder* (the opposite of
MoistureHardness), an extra angle stiffness k_w (w - 1.4) on every bonded triplet."""

from riceomm.effects import Effect, Parameter
from riceomm.effects.intragrain import every_angle_force


class WetStiffening(Effect):
    parameters = {"k_w": Parameter(300.0, "epsilon/rad^2", "extra stiffness per unit water ratio above 1.4")}
    prefix = "wetstiff"
    stress_role = "intra"
    physics = "wetter grains are harder (a test effect outside the library)"
    moves = {"grain_apparent_modulus at water_ratio > 1.4": "+"}

    def add_to(self, system, assembly):
        dk = self["k_w"] * (assembly.grain.spec.water_ratio - 1.4)
        force = every_angle_force(self, f"{self.strength_name}*0.5*{dk}*(theta - theta0)^2", assembly)
        system.addForce(force)
        self._forces = [force]
