"""Time dependence as objects: a Trigger says when, a BoxSchedule says how much.

A compression is ``BoxResize(Periodic(n), UniaxialTrueStrain(...))``: every n steps the box is
set to the schedule's value at the current time and the grain centres follow affinely.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..effects.base import check_number


@dataclass(frozen=True)
class Periodic:
    """Fires every ``period`` steps (step % period == phase)."""

    period: int
    phase: int = 0

    def __post_init__(self):
        if int(self.period) != self.period or self.period < 1:
            raise ValueError(f"period={self.period!r} steps must be a positive integer")

    def steps_to_next(self, step: int) -> int:
        """Steps from ``step`` to the next firing (> 0)."""
        r = (step - self.phase) % self.period
        return self.period - r if r else self.period


@dataclass(frozen=True)
class UniaxialTrueStrain:
    r"""Uniaxial compression along ``axis`` at a constant true (logarithmic) strain rate.

    .. math::

        L_z(t) = L_{z,0}\, e^{-\dot\varepsilon t}, \qquad L_{x,y}(t) = L_{x,y,0}\, e^{\nu \dot\varepsilon t}

    A true rate is used because the paper's Simulation 4 keeps rate x total time = 2.0: with an
    engineering rate the cell would reach zero height at rate x time = 1, with a true rate it
    ends at engineering strain 1 - e^-2 = 0.865, just past the measured 0.8.

    Parameters
    ----------
    box0 : array (3,)
        Box at t = 0 [sigma].
    rate : float
        True strain rate [1/tau], > 0.
    poisson_ratio : float
        Lateral true strain = -poisson_ratio x axial true strain; in [0, 0.5].
    """

    box0: tuple
    rate: float
    poisson_ratio: float = 0.2
    axis: int = 2

    def __post_init__(self):
        check_number("compression_rate", self.rate, low=0.0, low_open=True)
        check_number("poisson_ratio", self.poisson_ratio, low=0.0, high=0.5)

    def __call__(self, t: float) -> np.ndarray:
        """Box edges [sigma] at time t [tau]."""
        f = np.full(3, np.exp(self.poisson_ratio * self.rate * t))
        f[self.axis] = np.exp(-self.rate * t)
        return np.asarray(self.box0, dtype=float) * f

    def engineering_strain(self, box) -> float:
        """1 - L/L0 along the axis (compressive positive), dimensionless."""
        return 1.0 - float(np.asarray(box)[self.axis]) / float(self.box0[self.axis])

    def time_at_strain(self, strain: float) -> float:
        """Time [tau] at which the engineering strain is reached."""
        return -np.log(1.0 - strain) / self.rate


@dataclass(frozen=True)
class IsotropicRamp:
    """Box edges interpolated geometrically from ``box0`` to ``box1`` over ``duration`` [tau]."""

    box0: tuple
    box1: tuple
    duration: float

    def __call__(self, t: float) -> np.ndarray:
        s = min(max(t / self.duration, 0.0), 1.0)
        b0, b1 = np.asarray(self.box0, float), np.asarray(self.box1, float)
        return b0 * (b1 / b0) ** s
