"""Reduced model units <-> physical units (mm, s, g, kPa, N): the one place where they meet.

The paper's own statement (epsilon = 1 eV for millimetre grains) cannot be taken literally: it
would put stresses at 1e-10 Pa. riceomm therefore maps units through measurable anchors, each
a named parameter of :class:`PhysicalScale`:

* length   sigma [mm] = Table 1 major axis of the longitudinal section / model grain length
  (bead centres' extent + one bead diameter) - the grain has its measured size;
* stress   epsilon/sigma^3 [kPa] = fitted: measured apparent grain modulus at the reference
  water ratio / simulated single-grain modulus of the model (``riceomm.compare.calibration``);
  every other stress, and force = stress x sigma^2, follows;
* time     tau [s] = a chosen time scale, default 0.1 s: the paper's model rate 0.005/tau then
  corresponds to the rice-ball test's 1 mm/s on a 20 mm ball (0.05/s);
* mass     bead mass [g] = grain density x ellipsoid volume of the Table 1 axes / 125, with the
  grain density from the bulk density and void fraction (0.845 g/cm^3 / (1 - 0.30) = 1.21 g/cm^3).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .effects.base import check_number
from .model.grain import GrainSpec, build_grain, grain_axes_mm

#: Mould of the paper: cylinder 40 mm diameter x 20 mm height.
MOULD_DIAMETER_MM = 40.0
MOULD_HEIGHT_MM = 20.0
#: Grain density [g/cm^3]: mid bulk density 0.845 over (1 - void fraction 0.30).
GRAIN_DENSITY_G_CM3 = 0.845 / (1 - 0.30)
#: Reference of the stress calibration: water ratio 1.4, apparent modulus 70.0 kPa (paper text).
REFERENCE_WATER_RATIO = 1.4
REFERENCE_MODULUS_KPA = {1.2: 100.4, 1.4: 70.0, 1.6: 60.8}


@dataclass(frozen=True)
class PhysicalScale:
    """Physical value of one reduced unit.

    Parameters
    ----------
    sigma_mm : float
        Length unit [mm].
    stress_kpa : float
        Stress unit epsilon/sigma^3 [kPa].
    tau_s : float
        Time unit [s].
    bead_mass_g : float
        Mass unit (one bead) [g].
    """

    sigma_mm: float
    stress_kpa: float
    tau_s: float = 0.1
    bead_mass_g: float = 1.0

    def __post_init__(self):
        for name in ("sigma_mm", "stress_kpa", "tau_s", "bead_mass_g"):
            check_number(name, getattr(self, name), low=0.0, low_open=True)

    # reduced -> physical
    def length_mm(self, x_sigma):
        return np.asarray(x_sigma) * self.sigma_mm

    def stress_kPa(self, s_reduced):
        return np.asarray(s_reduced) * self.stress_kpa

    def force_N(self, f_reduced):
        """epsilon/sigma -> N (stress unit x sigma^2)."""
        return np.asarray(f_reduced) * self.stress_kpa * 1e3 * (self.sigma_mm * 1e-3) ** 2

    def time_s(self, t_tau):
        return np.asarray(t_tau) * self.tau_s

    def rate_per_s(self, rate_per_tau):
        return np.asarray(rate_per_tau) / self.tau_s

    # physical -> reduced
    def force_reduced(self, f_newton):
        return np.asarray(f_newton) / self.force_N(1.0)

    def stress_reduced(self, s_kpa):
        return np.asarray(s_kpa) / self.stress_kpa

    def rate_reduced(self, rate_per_s):
        return np.asarray(rate_per_s) * self.tau_s

    def speed_to_rate(self, speed_mm_s, height_mm: float = MOULD_HEIGHT_MM):
        """Plunger speed [mm/s] on a sample of height [mm] -> engineering strain rate [1/tau]."""
        return self.rate_reduced(np.asarray(speed_mm_s) / height_mm)

    def to_dict(self):
        return asdict(self)


def sigma_mm_for(spec: GrainSpec) -> float:
    """Length unit [mm] that gives the model grain its Table 1 length."""
    g = build_grain(spec)
    return grain_axes_mm(spec.water_ratio)[0] / (float(g.extent[0]) + 1.0)


def bead_mass_g_for(spec: GrainSpec) -> float:
    a, b, c = grain_axes_mm(spec.water_ratio)
    volume_cm3 = np.pi / 6 * a * b * c * 1e-3
    return GRAIN_DENSITY_G_CM3 * volume_cm3 / spec.n_beads
