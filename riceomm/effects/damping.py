"""Viscous dissipation between grains in contact: a velocity-dependent normal damping force."""

from __future__ import annotations

import numpy as np
import openmm

from ..kernels import plugin
from .base import LIBRARY_PLAUSIBLE_STRENGTH, Effect, Parameter
from .intergrain import EveryNSteps, near_pairs, state_arrays


class ContactDamping(Effect):
    r"""Normal viscous damping between beads of different grains (the dissipative part of DPD or of a
    Kuwabara-Kono contact):

    .. math::

        \mathbf F_i = -s\,\gamma_n \sum_{j \notin I} w(r_{ij})\,(\mathbf v_{ij}\cdot\hat{\mathbf r}_{ij})\,
        \hat{\mathbf r}_{ij}, \qquad w = (1 - r/r_c)^2,\ r < r_c

    Integration: OpenMM's custom forces cannot depend on velocities, so the force is computed from
    the positions and velocities every ``interval`` steps and held as a per-bead constant force
    (a ``CustomExternalForce``) until the next update - an explicit operator split, stable while
    gamma_n * interval * dt / m << 1, with no thermal noise of its own (the Langevin bath keeps the
    temperature). Its potential energy is the work of the held force since its update (small, and
    0 at strength 0). Stress: its own pair sum R f from the current velocities.
    """

    parameters = {
        "gamma_n": Parameter(2.0, "m/tau", "normal damping coefficient", low=0.0),
        "range": Parameter(1.3, "sigma", "r_c: range of the damping", low=0.5, high=2.5),
        "interval": Parameter(5, "steps", "steps between force updates", low=1, high=1000),
    }
    prefix = "damping"
    plausible_strength = LIBRARY_PLAUSIBLE_STRENGTH
    stress_role = "dissipative"
    physics = "viscous normal damping between grains in contact: stress rises with the compression rate"
    moves = {"rice_ball_stress slope in compression_rate": "+", "rice_ball_void_fraction at high speed": "+",
             "spring_back": "-"}
    integration = ("velocity-dependent: held per-bead force from the velocities every `interval` steps "
                   "(explicit split) under any integrator; Reference and CPU tested")

    @property
    def cutoff(self) -> float:
        return self["range"]

    def add_to(self, system, assembly) -> None:
        n = assembly.n_particles
        f = self._own(openmm.CustomExternalForce(f"-{self.strength_name}*(fx*(x - x0) + fy*(y - y0) + fz*(z - z0))"))
        for name in ("fx", "fy", "fz", "x0", "y0", "z0"):
            f.addPerParticleParameter(name)
        if "force" not in self.state or len(self.state["force"]) != n:
            self.state = {"force": np.zeros((n, 3)), "x0": np.asarray(assembly.positions, float).copy()}
        for i in range(n):
            f.addParticle(i, [*self.state["force"][i], *self.state["x0"][i]])
        self._n_beads = assembly.n_beads
        system.addForce(f)
        self._forces = [f]

    def stack_state(self, copies: int, box_z: float = 0.0) -> None:
        self.state = {"force": np.concatenate([self.state["force"]] * copies),
                      "x0": np.concatenate([self.state["x0"] + [0.0, 0.0, k * box_z] for k in range(copies)])}

    def pair_forces(self, positions, velocities, box, n_beads):
        """i, j, rij [sigma] and the damping force on i from j [epsilon/sigma] (at strength 1), (n_pairs, 3)."""
        i, j, rij = near_pairs(self, positions, box, n_beads, self.cutoff)
        r = np.linalg.norm(rij, axis=1)
        n = rij / r[:, None]
        vn = np.einsum("ij,ij->i", velocities[i] - velocities[j], n)
        f = -(self["gamma_n"] * (1 - r / self.cutoff) ** 2 * vn)[:, None] * n
        return i, j, rij, f

    def bead_forces(self, positions, velocities, box, n_beads) -> np.ndarray:
        """Damping force on every bead [epsilon/sigma] (n, 3), at strength 1."""
        i, j, _, f = self.pair_forces(positions, velocities, box, n_beads)
        out = np.zeros_like(np.asarray(positions, float))
        np.add.at(out, i, f)
        np.add.at(out, j, -f)
        return out

    def virial(self, positions, velocities, box, n_beads) -> np.ndarray:
        x = np.asarray(positions, float)
        i, j, rij, f = self.pair_forces(x, np.asarray(velocities, float), box, n_beads)
        ng = len(x) // n_beads
        d = x - np.repeat(x.reshape(ng, n_beads, 3).mean(axis=1), n_beads, axis=0)
        return self.strength * (rij - d[i] + d[j]).T @ f

    def updaters(self, simulation, assembly):
        return [EveryNSteps(self, assembly, self["interval"])]

    def update(self, context, assembly) -> None:
        x, box, v = state_arrays(context, velocities=True)
        old = self.state["force"]
        new = self.bead_forces(x, v, box, assembly.n_beads)
        # beads without damping force before and now keep their (unused) reference positions
        changed = np.nonzero(np.any(new != 0, axis=1) | np.any(old != 0, axis=1))[0]
        x0 = self.state["x0"].copy()
        x0[changed] = x[changed]
        self.state = {"force": new, "x0": x0}
        self.push_state(context, changed)

    def push_state(self, context, indices=None) -> None:
        (f,) = self._forces
        rows = np.arange(f.getNumParticles()) if indices is None else np.asarray(indices, dtype=int)
        values = np.hstack([self.state["force"][rows], self.state["x0"][rows]])
        if plugin.available():  # one call instead of one per bead (the same parameters)
            plugin.set_external_parameters(f, rows, values)
        else:
            for i, v in zip(rows.tolist(), values.tolist()):
                f.setParticleParameters(i, i, v)
        f.updateParametersInContext(context)
