"""A set of grains in a periodic box, and its OpenMM System and Topology."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import openmm
from openmm import app

from .. import units
from ..effects import FastLJAdhesion, LJAdhesion
from ..effects.fast_lj import ENERGY_ONLY_GROUP
from ..effects.intergrain import grain_index_of
from ..kernels import plugin
from .grain import Grain


class BoxTooSmallError(ValueError):
    """A periodic box edge fell below twice the largest cut-off."""


def check_box(box, cutoff: float, what: str = "box", factor: float = 2.0) -> None:
    """Raise BoxTooSmallError unless every box edge [sigma] is at least ``factor`` x cutoff [sigma]
    (2: minimum image; 1: riceomm's pair kernel, whose list holds image shifts)."""
    box = np.asarray(box, dtype=float)
    if np.any(box < factor * cutoff):
        axis = "xyz"[int(np.argmin(box))]
        times = "twice the cutoff (2" if factor == 2.0 else f"{factor:g} x the cutoff ({factor:g}"
        raise BoxTooSmallError(
            f"{what} edge L{axis}={box.min():.4g} sigma is below {times} x {cutoff:.4g} sigma); "
            f"box={np.round(box, 4).tolist()} sigma. Replicate the cell (replicate_z) or stop at a lower strain."
        )


@dataclass
class GrainAssembly:
    """``n_grains`` copies of one grain template in an orthorhombic periodic box.

    Attributes
    ----------
    grain : Grain
        The template (reference geometry, bonds, angles, exclusions).
    positions : ndarray, shape (n_grains * n_beads, 3)
        Bead positions [sigma], stored grain by grain, each grain unwrapped (contiguous).
    box : ndarray, shape (3,)
        Box edge lengths [sigma].
    """

    grain: Grain
    positions: np.ndarray
    box: np.ndarray

    def __post_init__(self):
        self.positions = np.asarray(self.positions, dtype=float)
        self.box = np.asarray(self.box, dtype=float)
        nb = self.grain.n_beads
        if self.positions.ndim != 2 or self.positions.shape[1] != 3 or len(self.positions) % nb:
            raise ValueError(f"positions shape {self.positions.shape} is not (n_grains*{nb}, 3)")
        if self.box.shape != (3,) or np.any(self.box <= 0):
            raise ValueError(f"box={self.box!r} must be three positive edge lengths [sigma]")

    @property
    def n_beads(self) -> int:
        return self.grain.n_beads

    @property
    def n_grains(self) -> int:
        return len(self.positions) // self.grain.n_beads

    @property
    def n_particles(self) -> int:
        return len(self.positions)

    @property
    def grain_index(self) -> np.ndarray:
        """Grain of each bead, shape (n_particles,)."""
        return np.arange(self.n_particles) // self.n_beads

    def _tile(self, pairs: np.ndarray) -> np.ndarray:
        off = (np.arange(self.n_grains) * self.n_beads)[:, None, None]
        return (pairs[None] + off).reshape(-1, pairs.shape[1])

    def bonds(self) -> np.ndarray:
        return self._tile(self.grain.bonds)

    def excluded_pairs(self) -> np.ndarray:
        return self._tile(self.grain.excluded_pairs)

    def angle_table(self):
        """All angles as arrays: (i, j, k) shape (n, 3) int (j the vertex) and theta0 [rad] shape (n,),
        in the order of :meth:`angles`."""
        return self._tile(self.grain.angles), np.tile(self.grain.theta0, self.n_grains)

    def angles(self):
        """Yield (i, j, k, theta0 [rad]) for every angle of every grain."""
        tri, th = self.grain.angles, self.grain.theta0
        for g in range(self.n_grains):
            o = g * self.n_beads
            for (i, j, k), t in zip(tri, th):
                yield int(i + o), int(j + o), int(k + o), float(t)

    def centres(self, positions=None) -> np.ndarray:
        """Grain centres of mass [sigma], shape (n_grains, 3) (equal bead masses)."""
        p = self.positions if positions is None else positions
        return p.reshape(self.n_grains, self.n_beads, 3).mean(axis=1)

    def replicated(self, nx: int = 1, ny: int = 1, nz: int = 1) -> "GrainAssembly":
        """The same packing tiled nx x ny x nz times (grains stay whole)."""
        blocks = []
        for ix in range(nx):
            for iy in range(ny):
                for iz in range(nz):
                    blocks.append(self.positions + self.box * np.array([ix, iy, iz]))
        return GrainAssembly(self.grain, np.concatenate(blocks), self.box * np.array([nx, ny, nz]))


#: The grains' bond representations: stiff harmonic springs, or rigid OpenMM constraints (the reference).
BOND_KINDS = ("harmonic", "constraints")


def build_system(assembly: GrainAssembly, effects, *, bead_mass: float = 1.0,
                 bonds: str = "constraints", bond_k: float = 5000.0, lj: str = "custom",
                 bonded: str = "native") -> openmm.System:
    """The OpenMM System of an assembly: beads, bonds, and the forces of each effect.

    Parameters
    ----------
    effects : iterable of Effect
        Physical terms; each adds its own forces.
    bead_mass : float
        Mass of one bead [m].
    bonds : {"constraints", "harmonic"}
        Rigid bonds as OpenMM constraints (the reference model of the design card), or stiff
        harmonic bonds of stiffness ``bond_k`` [epsilon/sigma^2].
    lj : {"custom", "nonbonded", "plugin"}
        Kernel of the LJ adhesion: "custom" (``LJAdhesion``'s CustomNonbondedForce, reference),
        "nonbonded" (every plain ``LJAdhesion`` is built as its ``FastLJAdhesion`` twin on OpenMM's
        NonbondedForce: identical forces and energies, cheaper; see ``riceomm.effects.fast_lj``) or
        "plugin" (every plain ``LJAdhesion`` as riceomm's C++ ``GrainPairForce``, a Verlet list
        without the excluded pairs: identical energies and forces, Reference and CPU platforms; so is
        every inter-grain effect with a ``pair_kind``, LoadHistoryAdhesion, CapillaryBridge and
        SoftSurfaceLayer, in a GrainPairForce of that kind of its own).
    bonded : {"native", "plugin"}
        Kernel of the grain's bonded terms: "native" (OpenMM's HarmonicBondForce, the hardness'
        HarmonicAngleForce, GrainCore's CustomBondForce; reference) or "plugin" (the stiff bonds and
        every effect with ``plugin_rows`` - GrainHardness, GrainCore - in one C++
        ``GrainBondedForce``, ``riceomm.kernels``: identical energies and forces, Reference and CPU
        platforms only); an effect of ``plugin_kind`` "own_angles" (MoistureHardness, PlasticCreep) gets a
        GrainBondedForce of its angles alone, in its own force group. With constraints the angles
        stay a HarmonicAngleForce, and the System gets, before every effect, the zero-stiffness
        HarmonicAngleForce ``ConstraintCoupling`` (:func:`constraint_coupling_force`) from which
        OpenMM's constraint solver takes its coupling matrix.
    """
    if bonds not in BOND_KINDS:
        raise ValueError(f"bonds={bonds!r} must be 'constraints' or 'harmonic'")
    if lj not in ("custom", "nonbonded", "plugin"):
        raise ValueError(f"lj={lj!r} must be 'custom', 'nonbonded' or 'plugin'")
    if bonded not in ("native", "plugin"):
        raise ValueError(f"bonded={bonded!r} must be 'native' or 'plugin'")
    effects = list(effects)
    base_lj = next((e for e in effects if type(e) is LJAdhesion and e.prefix == LJAdhesion.prefix), None)
    if lj == "nonbonded" and base_lj is not None:
        effects = [FastLJAdhesion.like(e) if e is base_lj else e for e in effects]
    _check_distinct(effects)
    system = openmm.System()
    for _ in range(assembly.n_particles):
        system.addParticle(units.mass(bead_mass))
    b = assembly.grain.spec.bond_length
    if bonds == "constraints":
        for i, j in assembly.bonds():
            system.addConstraint(int(i), int(j), b)
        # first of the System's HarmonicAngleForces: the one whose angles CCMA reads
        system.addForce(constraint_coupling_force(assembly))
    elif bonded == "native":
        hb = openmm.HarmonicBondForce()
        hb.setName("StiffBonds")
        hb.setForceGroup(4)
        for i, j in assembly.bonds():
            hb.addBond(int(i), int(j), b, bond_k)
        system.addForce(hb)
    set_box(system, assembly.box)
    plugged = []
    if bonded == "plugin":  # the model's own hardness and core (one of each kind); further ones stay native
        kinds = set()
        for e in effects:
            kind = getattr(e, "plugin_kind", None)
            # OpenMM's constraint solver (CCMA) builds its coupling matrix from the System's
            # HarmonicAngleForce: without it the rigid grain network diverges in one step
            if kind in ("angles", "cores") and kind not in kinds and e.prefix == type(e).prefix and \
                    not (bonds == "constraints" and kind == "angles"):
                kinds.add(kind)
                plugged.append(e)
    for effect in effects:
        if lj == "plugin" and effect is base_lj:
            _add_grain_pairs(system, assembly, effect)
        elif lj == "plugin" and getattr(effect, "pair_kind", None):
            _add_state_pairs(system, assembly, effect)
        elif bonded == "plugin" and bonds == "harmonic" and getattr(effect, "plugin_kind", None) == "own_angles":
            _add_own_angles(system, assembly, effect)
        elif effect not in plugged:
            effect._plugin = False
            effect.add_to(system, assembly)
    if bonded == "plugin":
        _add_grain_bonded(system, assembly, plugged, bond_k if bonds == "harmonic" else None)
    cutoffs = [e.cutoff for e in effects if getattr(e, "cutoff", None) is not None]
    if cutoffs:  # riceomm's pair kernel alone takes a box down to one cutoff (image shifts)
        check_box(assembly.box, max(cutoffs), factor=1.0 if plugin.handles_small_boxes(system) else 2.0)
    return system


#: Name of the zero-stiffness HarmonicAngleForce that tells OpenMM's constraint solver the grains' angles.
CONSTRAINT_COUPLING = "ConstraintCoupling"


def bond_angles(positions, triplets, box=None) -> np.ndarray:
    """Angles [rad] (n,) at bead j of the triplets (i, j, k) (n, 3) in ``positions`` [sigma]; with ``box``
    [sigma] (3,) the bond vectors are taken to their minimum image."""
    p = np.asarray(positions, dtype=float)
    t = np.asarray(triplets, dtype=int)
    u, v = p[t[:, 0]] - p[t[:, 1]], p[t[:, 2]] - p[t[:, 1]]
    if box is not None:
        box = np.asarray(box, dtype=float)
        u, v = u - box * np.round(u / box), v - box * np.round(v / box)
    cos = (u * v).sum(1) / np.sqrt((u * u).sum(1) * (v * v).sum(1))
    return np.arccos(np.clip(cos, -1.0, 1.0))


def constraint_coupling_force(assembly: GrainAssembly) -> openmm.HarmonicAngleForce:
    """A HarmonicAngleForce of stiffness 0 (no energy, no force; in the energy-only force group, left out
    of integration) on every angle of every grain, at its reference angle theta0.

    OpenMM's constraint solver (CCMA; ``ReferenceConstraints``, Reference and CPU platforms) builds its
    coupling matrix once, when a Context is made, from the angles of the System's first
    HarmonicAngleForce holding each pair of constraints at a bead (element 0.5 cos(theta)), and uses
    its inverse, cut at 0.02, as a fixed approximate Newton matrix: the iteration converges only while
    the grains stay close to those angles. A soft grain (K = 10) bends its angles 40-50 degrees from
    theta0 under compression, the iteration's contraction rate passes 1 (its 150 iterations stop
    unconverged, without an error) and the bond-length error grows ten-fold a step until NaN
    (benchmarks/constraints_soft.py). This force carries the angles the solver reads, apart from the
    hardness' own reference angles, so that ``riceomm.engine.ConstraintCouplingRefresh`` can set them
    to the grains' current ones and rebuild the solver as the grains deform. Until it does, the
    solver's matrix is the one it took from the hardness before (the same theta0)."""
    force = openmm.HarmonicAngleForce()
    force.setName(CONSTRAINT_COUPLING)
    force.setForceGroup(ENERGY_ONLY_GROUP)
    idx, theta0 = assembly.angle_table()
    for (i, j, k), t in zip(idx, theta0):
        force.addAngle(int(i), int(j), int(k), float(t), 0.0)
    return force


def _check_distinct(effects) -> None:
    """Two effects may not share a force group or a Context parameter (each is counted, and set, alone)."""
    seen = {}
    for e in effects:
        for key in [("force group", e.group), *(("Context parameter", p) for p in e.context_parameters)]:
            if key in seen and key[0] == "Context parameter":
                raise ValueError(f"effects {seen[key]} and {type(e).__name__} both own {key[0]} {key[1]!r}; "
                                 "give one another prefix (a Model does)")
            if key in seen and key[1] != 0:
                raise ValueError(f"effects {seen[key]} and {type(e).__name__} share {key[0]} {key[1]}; "
                                 "a Model gives every extra effect its own")
            seen[key] = type(e).__name__


def _add_grain_bonded(system, assembly, effects, bond_k) -> None:
    """One C++ GrainBondedForce (group 4) for the stiff bonds (``bond_k`` [epsilon/sigma^2], None: the
    bonds are constraints) and the ``plugin_rows`` of ``effects``; each effect's live strength becomes
    the force's Context parameter."""
    rows = {"angles": None, "cores": None}
    strengths = {}
    for e in effects:
        kind, r = e.plugin_kind, e.plugin_rows(assembly)
        if rows[kind] is not None:
            raise ValueError(f"two effects give GrainBondedForce {kind}: {type(e).__name__} and another")  # pragma: no cover
        rows[kind] = r
        strengths[e.plugin_parameter] = e.strength
    bonds = None
    if bond_k is not None:
        ij = assembly.bonds()
        bonds = np.column_stack([ij, np.full(len(ij), assembly.grain.spec.bond_length), np.full(len(ij), bond_k)])
    force = plugin.grain_bonded_force(bonds, rows["angles"], rows["cores"], group=4, name="GrainBonded", **strengths)
    system.addForce(force)
    for e in effects:
        e._forces, e._plugin = [force], True


def _add_own_angles(system, assembly, effect) -> None:
    """``effect``'s angle terms (``plugin_rows``: (n, 5) rows i, j, k, theta0 [rad], K [epsilon/rad^2], or
    (n, 7) with the linear terms L [epsilon/rad], C [epsilon]: PlasticCreep) as a C++ GrainBondedForce of
    angles alone, in the effect's force group, its live strength the Context parameter
    ``effect.strength_name``."""
    force = plugin.grain_bonded_force(None, effect.plugin_rows(assembly), None, group=effect.group,
                                      name=type(effect).__name__, hardness_name=effect.strength_name,
                                      hardness_strength=effect.strength)
    system.addForce(force)
    effect._forces, effect._plugin = [force], True


def _add_state_pairs(system, assembly, effect) -> None:
    """An inter-grain effect with a ``pair_kind`` as a C++ GrainPairForce of that kind in its force
    group, its live strength the Context parameter ``effect.strength_name``: a bead-state effect
    (LoadHistoryAdhesion, CapillaryBridge) with its state, pushed by ``effect.push_state``, or the
    stateless "soft" kind (SoftSurfaceLayer)."""
    n = assembly.n_particles
    grain = grain_index_of(assembly)
    common = dict(cutoff=effect.cutoff, strength=effect.strength, strength_name=effect.strength_name,
                  group=effect.group, name=type(effect).__name__, **effect.pair_kernel_params())
    if effect.pair_kind == "soft":
        force = plugin.grain_soft_pair_force(n, assembly.excluded_pairs(), grain, **common)
    else:
        force = plugin.grain_state_pair_force(effect.pair_kind, n, assembly.excluded_pairs(), grain,
                                              effect.initial_state(n), **common)
    system.addForce(force)
    effect._forces, effect._plugin, effect._grain = [force], True, grain


def _add_grain_pairs(system, assembly, lj) -> None:
    """``lj`` (a plain LJAdhesion) as one C++ GrainPairForce in its force group, with the same Context
    parameters (``adhesion_strength``, ``adhesion_epsilon``), so its ``set_strength``/``set_epsilon`` work."""
    force = plugin.grain_pair_force(assembly.n_particles, assembly.excluded_pairs(), epsilon=lj["epsilon"],
                                    sigma=lj["sigma"], cutoff=lj.cutoff, strength=lj.strength, group=lj.group,
                                    name="LJAdhesion")
    system.addForce(force)
    lj._forces = [force]


def box_vectors(box):
    """Orthorhombic box edges [sigma] -> OpenMM box vectors."""
    lx, ly, lz = (float(x) for x in box)
    return (openmm.Vec3(lx, 0, 0) * units.LENGTH, openmm.Vec3(0, ly, 0) * units.LENGTH,
            openmm.Vec3(0, 0, lz) * units.LENGTH)


def set_box(system_or_context, box) -> None:
    a, b, c = box_vectors(box)
    if isinstance(system_or_context, openmm.System):
        system_or_context.setDefaultPeriodicBoxVectors(a, b, c)
    else:
        system_or_context.setPeriodicBoxVectors(a, b, c)


def build_topology(assembly: GrainAssembly) -> app.Topology:
    """OpenMM Topology: one chain, one residue ``GRN`` per grain, one atom per bead, bonds as in the grain."""
    top = app.Topology()
    chain = top.addChain()
    atoms = []
    for g in range(assembly.n_grains):
        res = top.addResidue("GRN", chain, id=str(g + 1))
        for k in range(assembly.n_beads):
            atoms.append(top.addAtom(f"B{k}", None, res))
    for i, j in assembly.bonds():
        top.addBond(atoms[int(i)], atoms[int(j)])
    top.setPeriodicBoxVectors(box_vectors(assembly.box))
    return top
