"""Helpers of the inter-grain effects: a pair force that acts between beads of different grains only,
the inter-grain bead pairs of a configuration, an updater that calls an effect every N steps, and
the base of pair effects that carry one state value per bead."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import openmm

from ..analysis.pairs import image_pairs
from .. import units
from ..kernels import plugin
from .base import Effect


def grain_index_of(assembly) -> np.ndarray:
    """Each bead's grain (n,): the assembly's ``grain_index``, or every bead its own grain where it has none."""
    return assembly.grain_index if hasattr(assembly, "grain_index") else np.arange(assembly.n_particles)


def inter_grain_force(effect, expression: str, cutoff: float, assembly, per_particle=(), values=None, **globals_):
    """A periodic CustomNonbondedForce (cut-off [sigma]) of ``expression`` between beads of different
    grains (``grain1 != grain2``); the exclusions are the model's (all non-bonded forces share them).
    ``per_particle`` names further per-bead parameters, ``values`` their (n, k) array."""
    main, _, defs = expression.partition(";")
    force = openmm.CustomNonbondedForce(f"(1 - delta(grain1 - grain2))*({main})" + (f";{defs}" if defs else ""))
    effect._own(force, **globals_)
    force.setNonbondedMethod(openmm.CustomNonbondedForce.CutoffPeriodic)
    force.setCutoffDistance(cutoff)
    force.setUseLongRangeCorrection(False)
    force.addPerParticleParameter("grain")
    for name in per_particle:
        force.addPerParticleParameter(name)
    grain = grain_index_of(assembly)
    vals = np.zeros((assembly.n_particles, len(per_particle))) if values is None else np.asarray(values, float)
    for i in range(assembly.n_particles):
        force.addParticle([float(grain[i]), *map(float, vals[i])])
    for i, j in assembly.excluded_pairs():
        force.addExclusion(int(i), int(j))
    return force


def set_per_particle(force, context, grain, values, indices=None) -> None:
    """Write per-bead parameters ``values`` (n, k) after the grain index into ``force`` in ``context``
    (only the beads ``indices`` when given: the ones whose state changed)."""
    values = np.asarray(values, dtype=float)
    for i in (range(len(values)) if indices is None else np.asarray(indices).tolist()):
        force.setParticleParameters(i, [float(grain[i]), *map(float, values[i])])
    force.updateParametersInContext(context)


def inter_grain_pairs(positions, box, cutoff: float, n_beads: int):
    """Bead pairs of different grains closer than ``cutoff`` [sigma] at any image (a box down to one cutoff,
    as the pair kernel's image shifts; a pair that interacts through two images is listed once per image):
    i, j (n_pairs,), rij (n_pairs, 3) [sigma]."""
    i, j, rij = image_pairs(positions, box, cutoff)
    keep = (i // n_beads) != (j // n_beads)
    return i[keep], j[keep], rij[keep]


#: Margin [sigma] of the effects' own pair lists (:class:`PairList`; cost only: the pairs inside the
#: range are those of a full search).
PAIR_SKIN = 0.3


def sorted_pairs(i, j, rij):
    """The pairs ordered by (i, j) (a fixed order for the force sums)."""
    order = np.lexsort((j, i))
    return i[order], j[order], rij[order]


class PairList:
    """Verlet list of the inter-grain pairs within ``cutoff + skin`` [sigma], rebuilt as riceomm's pair
    kernel does: when the two largest bead displacements since the build (in box-scaled coordinates)
    exceed lambda (cutoff + skin) - cutoff, lambda the smallest edge ratio now / at the build, so an
    affine rescale of the box alone does not rebuild it. :meth:`pairs` gives what
    ``inter_grain_pairs(x, box, cutoff)`` gives, ordered by (i, j); a box below twice (cutoff + skin)
    takes the full search every time."""

    def __init__(self, cutoff: float, skin: float = PAIR_SKIN):
        self.cutoff, self.skin, self.builds = float(cutoff), float(skin), 0
        self._s0 = self._box0 = self._i = self._j = None

    def _stale(self, x, box) -> bool:
        if self._s0 is None or len(self._s0) != len(x):
            return True
        d = np.linalg.norm((x / box - self._s0) * box, axis=1)
        d1, d2 = np.partition(d, len(d) - 2)[-2:] if len(d) > 1 else (0.0, d.max(initial=0.0))
        return d1 + d2 >= np.min(box / self._box0) * (self.cutoff + self.skin) - self.cutoff

    def pairs(self, x, box, n_beads: int):
        """i < j (n_pairs,), rij = x_i - x_j [sigma] (n_pairs, 3) of the inter-grain pairs closer than
        the cut-off, ordered by (i, j). x (n, 3) [sigma] as the Context gives them; box (3,) [sigma]."""
        x, box = np.asarray(x, float), np.asarray(box, float)
        rl = self.cutoff + self.skin
        if np.any(box < 2 * rl):
            self._s0 = None
            return sorted_pairs(*inter_grain_pairs(x, box, self.cutoff, n_beads))
        if self._stale(x, box):
            i, j, _ = sorted_pairs(*inter_grain_pairs(x, box, rl, n_beads))
            self._i, self._j, self._s0, self._box0 = i, j, x / box, box.copy()
            self.builds += 1
        i, j = self._i, self._j
        rij = x[i] - x[j]
        rij -= box * np.round(rij / box)  # as interacting_pairs
        keep = np.einsum("ij,ij->i", rij, rij) <= self.cutoff * self.cutoff  # cKDTree's query_pairs: r <= cutoff
        return i[keep], j[keep], rij[keep]


def near_pairs(effect, positions, box, n_beads: int, cutoff: float):
    """``inter_grain_pairs(positions, box, cutoff, n_beads)`` ordered by (i, j), from a :class:`PairList`
    that ``effect`` keeps across its updates (one per cut-off)."""
    lists = effect.__dict__.setdefault("_pair_lists", {})
    if cutoff not in lists:
        lists[cutoff] = PairList(cutoff)
    return lists[cutoff].pairs(positions, box, n_beads)


def state_arrays(context, velocities: bool = False):
    """Positions [sigma] (n, 3), box edges [sigma] (3,) and optionally velocities [sigma/tau] of a Context."""
    st = context.getState(getPositions=True, getVelocities=velocities)
    x = st.getPositions(asNumpy=True).value_in_unit(units.LENGTH)
    box = np.diag(st.getPeriodicBoxVectors(asNumpy=True).value_in_unit(units.LENGTH)).copy()
    v = st.getVelocities(asNumpy=True).value_in_unit(units.LENGTH / units.TIME) if velocities else None
    return x, box, v


class EveryNSteps:
    """Reporter-shaped updater: calls ``effect.update(context, assembly)`` every ``interval`` steps."""

    def __init__(self, effect, assembly, interval: int):
        self.effect, self.assembly, self.interval = effect, assembly, int(interval)

    def describeNextReport(self, simulation):
        r = simulation.currentStep % self.interval
        return {"steps": self.interval - r, "periodic": False, "include": []}

    def report(self, simulation, state):
        self.effect.update(simulation.context, self.assembly)


class BeadStateEffect(Effect, register=False):
    """An inter-grain pair force whose expression reads one per-bead state value (``<state_key>1``,
    ``<state_key>2``), updated every ``interval`` steps by :meth:`next_state`; only changed beads are
    written to the Context. Subclasses give ``state_key``, ``cutoff``, :meth:`expression` and :meth:`next_state`.

    A subclass whose pair term riceomm's C++ GrainPairForce computes exactly names its ``pair_kind``
    ("history", "bridge") and :meth:`pair_kernel_params`; ``build_system(lj="plugin")`` then builds it
    there (no CustomNonbondedForce: the run may stay on the Reference platform). A further subclass
    that gives its own ``expression`` or ``cutoff`` falls back to the CustomNonbondedForce."""

    state_key = "h"
    stress_role = "general"
    #: The GrainPairForce kind of this pair term (``riceomm.kernels.plugin.STATE_PAIR_KINDS``), or None.
    pair_kind: ClassVar[str | None] = None

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        if "pair_kind" not in cls.__dict__ and ("expression" in cls.__dict__ or "cutoff" in cls.__dict__):
            cls.pair_kind = None  # its own pair term: the kernel's would not be it

    def pair_kernel_params(self) -> dict:
        """The kernel's k [epsilon/sigma], r0 [sigma] and (bridge) lb [sigma] for :attr:`pair_kind`."""
        raise NotImplementedError  # pragma: no cover - with pair_kind

    def initial_state(self, n: int) -> np.ndarray:
        """The per-bead state (n,) a new System starts from: the saved one where it fits, else zeros."""
        key = self.state_key
        if key not in self.state or len(self.state[key]) != n:
            self.state = {key: np.zeros(n)}
        return self.state[key]

    def expression(self) -> str:  # pragma: no cover - abstract
        raise NotImplementedError

    def next_state(self, positions, box, n_beads, old) -> np.ndarray:  # pragma: no cover - abstract
        """New per-bead state (n,) from positions [sigma], box [sigma] and the old state."""
        raise NotImplementedError

    def add_to(self, system, assembly) -> None:
        f = inter_grain_force(self, self.expression(), self.cutoff, assembly, per_particle=[self.state_key],
                              values=self.initial_state(assembly.n_particles).reshape(-1, 1))
        self._grain = grain_index_of(assembly)
        system.addForce(f)
        self._forces = [f]

    def updaters(self, simulation, assembly):
        return [EveryNSteps(self, assembly, self["interval"])]

    def update(self, context, assembly) -> None:
        x, box, _ = state_arrays(context)
        old = self.state[self.state_key]
        new = self.next_state(x, box, assembly.n_beads, old)
        changed = np.nonzero(new != old)[0]
        if len(changed):
            self.state[self.state_key] = new
            self.push_state(context, changed)

    def push_state(self, context, indices=None) -> None:
        if getattr(self, "_plugin", False):  # the GrainPairForce reads it at its next evaluation
            plugin.set_pair_state(self._forces[0], self.state[self.state_key])
            return
        set_per_particle(self._forces[0], context, self._grain, self.state[self.state_key].reshape(-1, 1), indices)
