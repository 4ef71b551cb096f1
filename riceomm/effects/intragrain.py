"""Helper of the intra-grain effects: an angle term on every bonded triplet of the grains."""

from __future__ import annotations

import numpy as np
import openmm


def every_angle_force(effect, expression: str, assembly, **globals_):
    """A CustomAngleForce of ``expression`` (in ``theta`` and the triplet's rest angle ``theta0`` [rad])
    on every bonded triplet of ``assembly``, named, grouped and given the live strength by the effect."""
    force = effect._own(openmm.CustomAngleForce(expression), **globals_)
    force.addPerAngleParameter("theta0")
    idx, th = assembly.angle_table()
    for (i, j, k), t in zip(np.asarray(idx).tolist(), np.asarray(th).tolist()):
        force.addAngle(i, j, k, [t])
    return force
