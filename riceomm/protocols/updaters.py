"""OpenMM-reporter-shaped updaters that act on the Context inside ``Simulation.step``."""

from __future__ import annotations

import numpy as np

from ..model.assembly import check_box, set_box
from .. import units


def rescale_grains(context, positions_nm, old_box, new_box, n_beads: int) -> np.ndarray:
    """Move each grain rigidly so that its centre follows the affine map old_box -> new_box.

    positions_nm : ndarray (n, 3) [sigma], unwrapped grains. Returns the new positions.
    """
    x = positions_nm.reshape(-1, n_beads, 3)
    centres = x.mean(axis=1, keepdims=True)
    scale = np.asarray(new_box) / np.asarray(old_box)
    x = x + centres * (scale - 1.0)
    new = x.reshape(-1, 3)
    set_box(context, new_box)
    context.setPositions(new)
    return new


class BoxResize:
    """Set the box from a schedule on every trigger firing; grain centres follow affinely.

    Parameters
    ----------
    trigger : Periodic
    schedule : callable t [tau] -> box (3,) [sigma]
    dt : float
        Time step [tau].
    n_beads : int
        Beads per grain.
    cutoff : float
        Largest pair cut-off [sigma]; a box below twice it raises BoxTooSmallError.
    start_step : int
        Step at which schedule time is 0.
    images : bool
        The Context's periodic forces hold image shifts (riceomm's pair kernel alone): the box may
        shrink to one cutoff instead of two.
    """

    def __init__(self, trigger, schedule, dt, n_beads, cutoff, start_step=0, images=False):
        self.trigger, self.schedule, self.dt = trigger, schedule, dt
        self.n_beads, self.cutoff, self.start_step = n_beads, cutoff, start_step
        self.images = images

    def describeNextReport(self, simulation):
        return {"steps": self.trigger.steps_to_next(simulation.currentStep - self.start_step),
                "periodic": False, "include": ["positions"]}

    def box_at(self, step: int) -> np.ndarray:
        return self.schedule((step - self.start_step) * self.dt)

    def report(self, simulation, state):
        new_box = self.box_at(simulation.currentStep)
        check_box(new_box, self.cutoff, what=f"box at step {simulation.currentStep}",
                  factor=1.0 if self.images else 2.0)
        old = np.array([v[i] for i, v in enumerate(state.getPeriodicBoxVectors(asNumpy=True).value_in_unit(units.LENGTH))])
        pos = state.getPositions(asNumpy=True).value_in_unit(units.LENGTH)
        rescale_grains(simulation.context, pos, old, new_box, self.n_beads)
