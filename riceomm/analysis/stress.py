r"""Grain-level stress tensor: what grains transmit to each other.

.. math::

    P_{ab} = \frac{1}{V}\Big[\sum_I M_I V_{I,a} V_{I,b} + \sum_{\text{bead pairs } (i,j)} R^{ij}_{a} f^{ij}_{b}\Big],
    \qquad R^{ij} = r_{ij} - d_i + d_j

with :math:`r_{ij}` the minimum-image bead separation, :math:`d_i = x_i - R_{I(i)}` a bead's
offset from its grain centre, and :math:`f^{ij}` the force on bead i from bead j. For a pair of
one grain in the same image :math:`R^{ij} = 0`: intra-grain forces (and constraint forces) cancel.
Compressive stress is positive. Units: epsilon / sigma^3.

Every inter-grain effect is counted, by its ``stress_role``: "pair" effects by the pair formula
above (``pair_energy_force(r)``), "general" ones (any other conservative form, e.g. with per-bead
state) by :func:`affine_virial` on the live Context, "dissipative" ones by their own ``virial``;
"intra" effects cancel. An effect of an unknown role, or a "general" one without a Context,
raises instead of being left out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .pairs import _pair_keys, interacting_pairs


@dataclass
class GrainStress:
    """Stress parts [epsilon/sigma^3], each shape (3, 3); ``virial`` [epsilon] is W = sum R (x) f."""

    virial: np.ndarray
    kinetic: np.ndarray
    volume: float

    @property
    def configurational(self) -> np.ndarray:
        return self.virial / self.volume

    @property
    def total(self) -> np.ndarray:
        return (self.kinetic + self.virial) / self.volume


#: Strain step of the central difference in :func:`affine_virial`: measured error <= 1e-4 relative in double
#: precision where pairs cross a C1 cut-off inside the step, ~1e-6 where the energy is smooth.
AFFINE_STEP = 1e-4


def affine_virial(context, n_beads: int, groups, h: float = AFFINE_STEP, axes=(0, 1, 2)) -> np.ndarray:
    """Virial [epsilon] (3, 3), diagonal, of the force groups ``groups`` in ``context``: W_aa = -dU/de_aa
    under an affine strain e_aa of the grain centres (grains move rigidly, the box edge a scales by
    1 + e_aa), by central difference, for each axis a in ``axes`` (the others 0); the Context's
    positions and box are restored exactly."""
    import openmm

    st = context.getState(getPositions=True)
    x = st.getPositions(asNumpy=True)._value.copy()
    vecs = st.getPeriodicBoxVectors(asNumpy=True)._value.copy()
    ng = len(x) // n_beads
    centres = np.repeat(x.reshape(ng, n_beads, 3).mean(axis=1), n_beads, axis=0)
    groups = set(int(g) for g in groups)
    w = np.zeros((3, 3))

    def energy(axis, lam):
        y = x.copy()
        y[:, axis] += centres[:, axis] * (lam - 1.0)
        v = vecs.copy()
        v[axis, axis] *= lam
        context.setPeriodicBoxVectors(*(openmm.Vec3(*row) for row in v))
        context.setPositions(y)
        return context.getState(getEnergy=True, groups=groups).getPotentialEnergy()._value

    try:
        for a in axes:
            w[a, a] = -(energy(a, 1 + h) - energy(a, 1 - h)) / (2 * h)
    finally:
        context.setPeriodicBoxVectors(*(openmm.Vec3(*row) for row in vecs))
        context.setPositions(x)
    return w


def effects_virial(effects, positions, box, n_beads: int, excluded, velocities=None, context=None,
                   context_copies: int = 1) -> np.ndarray:
    """Configurational virial [epsilon] (3, 3) of every inter-grain effect (see the module docstring).

    ``context`` holds the effects' forces for "general" ones; it may hold ``positions`` as
    ``context_copies`` z-stacked copies of its own system (its virial is then multiplied)."""
    x = np.asarray(positions, dtype=float)
    ng = len(x) // n_beads
    offsets = x - np.repeat(x.reshape(ng, n_beads, 3).mean(axis=1), n_beads, axis=0)  # once for every pair effect
    w = np.zeros((3, 3))
    general = []
    for eff in effects:
        role = getattr(eff, "stress_role", "pair" if getattr(eff, "pairwise", False) else None)
        if role == "pair":
            w += _pair_virial(x, box, offsets, eff, excluded, n_beads)
        elif role == "general":
            general.append(eff)
        elif role == "dissipative":
            if velocities is None:
                raise ValueError(f"{type(eff).__name__} is dissipative: its stress needs the velocities")
            w += eff.virial(x, velocities, box, n_beads)
        elif role not in ("intra", "none"):
            raise ValueError(f"{type(eff).__name__}: stress role {role!r} is not known; it cannot be left out "
                             "of the stress")
    if general:
        if context is None:
            raise ValueError(f"{', '.join(type(e).__name__ for e in general)}: their stress needs the live Context")
        w += context_copies * affine_virial(context, n_beads, {e.group for e in general})
    return w


def _pair_virial(x, box, d, eff, excluded, n_beads: int) -> np.ndarray:
    """sum R f of one pair effect; ``d`` (n, 3) [sigma]: each bead's offset from its grain centre.

    R = r_ij - d_i + d_j is the separation of the two beads' grain centres. For two beads of one grain
    it is zero, unless the pair's minimum image crosses the box (a grain touching its own periodic
    image, as a compressed cell allows): then R is a box vector and the pair counts. So pairs of one
    grain are dropped where R vanishes, before the exclusions are looked up (kept sorted per array)."""
    i, j, rij = interacting_pairs(x, box, eff.cutoff)
    same = (i // n_beads) == (j // n_beads)
    R = rij - d[i] + d[j]
    own_image = same & (np.abs(R).max(axis=1) > 1e-6)
    keep = ~same | own_image
    i, j, rij, R = i[keep], j[keep], rij[keep], R[keep]
    ex = _sorted_exclusions(excluded, len(x))
    if len(ex) and len(i):
        keys = _pair_keys(i, j, len(x))
        at = np.minimum(np.searchsorted(ex, keys), len(ex) - 1)
        keep = ex[at] != keys
        i, j, rij, R = i[keep], j[keep], rij[keep], R[keep]
    if not len(i):
        return np.zeros((3, 3))
    r = np.linalg.norm(rij, axis=1)
    _, fmag = eff.pair_energy_force(r)
    f = rij * (fmag / r)[:, None]
    return R.T @ f


_EXCLUSIONS: dict = {}


def _sorted_exclusions(excluded, n: int) -> np.ndarray:
    """Sorted pair keys (int64) of the excluded pairs; cached per array (a run's frames share one)."""
    if excluded is None or not len(excluded):
        return np.zeros(0, np.int64)
    ex = np.asarray(excluded)
    key = (id(excluded), ex.shape, n)
    hit = _EXCLUSIONS.get(key)
    if hit is not None and hit[0] is excluded:
        return hit[1]
    keys = np.unique(_pair_keys(ex[:, 0], ex[:, 1], n))
    _EXCLUSIONS.clear()
    _EXCLUSIONS[key] = (excluded, keys)
    return keys


def context_stress_zz(context, n_beads: int, effects, positions, velocities, box, bead_mass: float = 1.0) -> float:
    """stress_zz [epsilon/sigma^3] of the state in ``context`` (``positions`` [sigma], ``velocities``
    [sigma/tau], ``box`` (3,) [sigma]: that state's, as read), without a pair search: the conservative
    inter-grain effects ("pair", "general") by :func:`affine_virial` along z on their force groups
    (two energy evaluations; central-difference error <= ~3e-4 relative, see :data:`AFFINE_STEP`),
    dissipative ones by their ``virial``, plus the grain-centre kinetic part. The same quantity as
    ``grain_stress(...).total[2, 2]``, ten times cheaper on a 16-grain cell: for a stop criterion
    sampled often (the moulding test)."""
    x = np.asarray(positions, dtype=float)
    v = np.asarray(velocities, dtype=float)
    ng = len(x) // n_beads
    groups, w = set(), 0.0
    for eff in effects:
        role = getattr(eff, "stress_role", "pair" if getattr(eff, "pairwise", False) else None)
        if role in ("pair", "general"):
            groups.add(int(eff.group))
        elif role == "dissipative":
            w += float(eff.virial(x, v, box, n_beads)[2, 2])
        elif role not in ("intra", "none"):
            raise ValueError(f"{type(eff).__name__}: stress role {role!r} is not known; it cannot be left out "
                             "of the stress")
    if groups:
        w += float(affine_virial(context, n_beads, groups, axes=(2,))[2, 2])
    vz = v.reshape(ng, n_beads, 3).mean(axis=1)[:, 2]
    kinetic = n_beads * bead_mass * float(vz @ vz)
    return (kinetic + w) / float(np.prod(np.asarray(box, dtype=float)))


def grain_stress(positions, box, n_beads: int, pair_effects, excluded, velocities=None,
                 bead_mass: float = 1.0, context=None, context_copies: int = 1) -> GrainStress:
    """Grain-level stress of one configuration.

    Parameters
    ----------
    positions : ndarray, shape (n, 3)
        Bead positions [sigma], grain by grain, each grain unwrapped.
    box : ndarray, shape (3,) or (3, 3)
        Box edges or vectors [sigma].
    n_beads : int
        Beads per grain.
    pair_effects : iterable
        The model's effects (each counted by its ``stress_role``, see :func:`effects_virial`); plain
        objects with ``pairwise = True``, ``cutoff`` [sigma] and ``pair_energy_force(r) -> (U, -dU/dr)``.
    excluded : ndarray of int, shape (m, 2)
        Pairs without pair interaction.
    velocities : ndarray, shape (n, 3), optional
        Bead velocities [sigma/tau] for the kinetic part.
    bead_mass : float
        [m].
    context, context_copies
        The live Context, for "general" effects (:func:`effects_virial`).
    """
    x = np.asarray(positions, dtype=float)
    ng = len(x) // n_beads
    box = np.asarray(box, dtype=float)
    volume = float(np.prod(box)) if box.shape == (3,) else float(abs(np.linalg.det(box)))
    w = effects_virial(pair_effects, x, box, n_beads, excluded, velocities, context, context_copies)
    k = np.zeros((3, 3))
    if velocities is not None:
        v = np.asarray(velocities, dtype=float).reshape(ng, n_beads, 3).mean(axis=1)
        k = (n_beads * bead_mass) * v.T @ v
    return GrainStress(virial=w, kinetic=k, volume=volume)
