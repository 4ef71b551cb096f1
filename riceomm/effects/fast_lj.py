"""The LJ adhesion on OpenMM's built-in ``NonbondedForce``: same forces, a cheaper kernel.

``LJAdhesion`` is a ``CustomNonbondedForce`` (expression evaluated per pair). OpenMM's native
``NonbondedForce`` evaluates the same truncated 12-6 potential with a hand-vectorised kernel;
on the CPU platform it is the cheaper non-bonded path (see ``benchmarks/README.md``).

Exactly the same model:

* forces: ``NonbondedForce`` with ``CutoffPeriodic`` truncates LJ at the cut-off without a
  shift; the shift of ``LJAdhesion`` is a constant per pair inside the cut-off, so the forces
  are identical (the force has the same jump at the cut-off in both);
* energy: the shift constant per pair is carried by a separate ``CustomNonbondedForce`` of
  constant energy in force group :data:`ENERGY_ONLY_GROUP`. ``engine.make_simulation`` leaves
  that group out of the integration force groups, so it costs nothing per step and is
  evaluated only when an energy is asked for (frames, minimiser): the reported potential
  energy equals the reference exactly;
* exclusions: the excluded intra-grain pairs become exceptions with zero epsilon;
* live strength: particle epsilon = ``adhesion_strength`` x epsilon through a particle
  parameter offset, so pair epsilon = sqrt(eps_i eps_j) = strength x epsilon; the global
  parameter has the same name as ``LJAdhesion``'s, so ``set_strength`` of either object
  works on the Context. ``set_epsilon`` must be called on the ``FastLJAdhesion`` object
  (it rewrites the offsets); on a plain ``LJAdhesion`` it fails loudly (unknown parameter
  ``adhesion_epsilon``) instead of silently changing only part of the force.

The stress analysis uses ``pair_energy_force``, inherited unchanged from ``LJAdhesion``.
"""

from __future__ import annotations

import openmm

from .adhesion import LJAdhesion, periodic_pair_force

#: Force group of the energy-only shift term (left out of integration by ``make_simulation``).
ENERGY_ONLY_GROUP = 30


class FastLJAdhesion(LJAdhesion, register=False):
    """Cut-and-shifted LJ adhesion on ``NonbondedForce`` (same parameters as :class:`LJAdhesion`)."""

    energy_only_group = ENERGY_ONLY_GROUP

    @property
    def epsilon_name(self) -> str:
        # not LJAdhesion's name: a plain LJAdhesion.set_epsilon on this kernel must fail, not half-work
        return f"{self.prefix}_fastlj_epsilon"

    @classmethod
    def like(cls, lj: LJAdhesion) -> "FastLJAdhesion":
        """The fast twin of an ``LJAdhesion`` (same parameters and strength)."""
        twin = cls(strength=lj.strength, **lj.params)
        twin.prefix, twin.group = lj.prefix, lj.group
        return twin

    def add_to(self, system, model) -> None:
        eps, sig, rc = self["epsilon"], self["sigma"], self.cutoff
        nb = openmm.NonbondedForce()
        nb.setName("FastLJAdhesion")
        nb.setForceGroup(self.group)
        nb.setNonbondedMethod(openmm.NonbondedForce.CutoffPeriodic)
        nb.setCutoffDistance(rc)
        nb.setUseDispersionCorrection(False)
        nb.setUseSwitchingFunction(False)
        nb.addGlobalParameter(self.strength_name, self.strength)
        for i in range(model.n_particles):
            nb.addParticle(0.0, sig, 0.0)
            nb.addParticleParameterOffset(self.strength_name, i, 0.0, 0.0, eps)
        for i, j in model.excluded_pairs():
            nb.addException(int(i), int(j), 0.0, sig, 0.0)
        system.addForce(nb)

        shift = periodic_pair_force(f"-{self.strength_name}*4*{self.epsilon_name}*({self._shift():.17g})",
                                    "FastLJAdhesionShift", self.energy_only_group, rc, model,
                                    {self.strength_name: self.strength, self.epsilon_name: eps})
        system.addForce(shift)
        self._forces = [nb, shift]

    def set_epsilon(self, context, epsilon: float) -> None:
        """Change epsilon in a live Context [epsilon units] (rewrites the particle offsets)."""
        self.params["epsilon"] = self.parameters["epsilon"].check("LJAdhesion.epsilon", epsilon)
        nb = self._forces[0]
        for n in range(nb.getNumParticleParameterOffsets()):
            param, i, _, _, _ = nb.getParticleParameterOffset(n)
            nb.setParticleParameterOffset(n, param, i, 0.0, 0.0, self["epsilon"])
        nb.updateParametersInContext(context)
        context.setParameter(self.epsilon_name, self["epsilon"])


#: Force groups an integrator needs (all but the energy-only one), for ``setIntegrationForceGroups``.
INTEGRATION_GROUPS = frozenset(range(32)) - {ENERGY_ONLY_GROUP}
