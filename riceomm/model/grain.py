"""A rice grain as a 125-bead aggregate carved from an FCC lattice.

Shape
    The paper cuts a 10 x 10 x 10-cell FCC block (4 000 sites) into a grain shape. Here the
    grain is a triaxial ellipsoid whose axis ratios are the Table 1 grain axes (major axis of the
    longitudinal section : major : minor axis of the transverse section) for the chosen
    water-to-rice mass ratio. The sites are taken in order of their ellipsoidal radius, each new
    site bonded to one already taken, until ``n_beads`` are in: the grain is one connected
    network of exactly ``n_beads`` beads.

Bond network (constraints)
    Bonds join nearest neighbours along the three FCC primitive directions a1 = (1,1,0) a/2,
    a2 = (1,0,1) a/2, a3 = (0,1,1) a/2 only (three of the six nearest-neighbour directions).
    This network is topologically a sheared simple-cubic lattice: its bonds fix lengths but not
    angles, so without angle terms it has many floppy modes and the bond-angle stiffness K
    alone sets the grain's hardness. The full nearest-neighbour network (12 bonds per bulk
    site) would be rigid - K would not matter - and has more constraints than degrees of
    freedom, which OpenMM's constraint solver cannot satisfy.

Angles (HarmonicAngleForce, stiffness K)
    Every pair of bonds that share a bead forms an angle term with its reference angle
    (60, 120 or 180 degrees). The straight 180-degree triplets are kept: OpenMM's coupled
    constraint solver reads the coupling between two constraints on one bead from the angle
    terms, and without them it diverges.

Intra-grain non-bonded pairs
    Pairs of one grain closer than ``exclusion_radius`` (sigma) in the reference grain are
    excluded from the Lennard-Jones adhesion: their interaction is the grain's elasticity,
    described by constraints and angles alone, so that K is the only hardness parameter and
    epsilon the only adhesion parameter. Farther pairs of one grain interact like beads of
    different grains, so a soft grain cannot fold through itself and a grain feels its own
    periodic image.

All lengths in sigma (reduced LJ units); the bond length defaults to 1 sigma.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field

import numpy as np

#: Table 1 of the paper: grain axes (mm) by water-to-rice mass ratio:
#: (major axis of longitudinal section, major axis of transverse section, minor axis of transverse section).
TABLE1_AXES_MM = {
    1.2: (7.41, 3.20, 1.95),
    1.4: (7.44, 3.15, 2.23),
    1.6: (8.76, 3.23, 2.27),
}



def grain_axes_mm(water_ratio: float) -> tuple[float, float, float]:
    """Grain axes [mm] at ``water_ratio``: Table 1's row, or the straight line between its two nearest
    rows for a water ratio between them (1.2-1.6). Raises ValueError outside Table 1's range."""
    known = sorted(TABLE1_AXES_MM)
    w = float(water_ratio)
    if not known[0] <= w <= known[-1]:
        raise ValueError(f"water_ratio={water_ratio!r}: outside Table 1's range {known[0]}-{known[-1]} "
                         "(the grain's shape is interpolated between its rows, not extrapolated)")
    if w in TABLE1_AXES_MM:
        return TABLE1_AXES_MM[w]
    hi = next(k for k in known if k > w)
    lo = known[known.index(hi) - 1]
    t = (w - lo) / (hi - lo)
    return tuple(float(a + t * (b - a)) for a, b in zip(TABLE1_AXES_MM[lo], TABLE1_AXES_MM[hi]))


PRIMITIVE_DIRECTIONS = np.array([[1, 1, 0], [1, 0, 1], [0, 1, 1]], dtype=float) / 2.0


@dataclass(frozen=True)
class GrainSpec:
    """Declarative description of one grain.

    Parameters
    ----------
    water_ratio : float
        Water-to-rice mass ratio, 1.2-1.6 (Table 1's rows 1.2, 1.4, 1.6; between them the axes are
        interpolated, :func:`grain_axes_mm`); sets the axis ratios.
    n_beads : int
        Beads per grain (paper: 125).
    bond_length : float
        FCC nearest-neighbour distance = bond length [sigma].
    exclusion_radius : float
        Intra-grain pairs closer than this in the reference grain are excluded from adhesion [sigma].
    lattice_cells : int
        Edge of the FCC block the grain is carved from, in unit cells (paper: 10).
    """

    water_ratio: float = 1.4
    n_beads: int = 125
    bond_length: float = 1.0
    exclusion_radius: float = 2.5
    lattice_cells: int = 10

    def __post_init__(self):
        grain_axes_mm(self.water_ratio)  # in Table 1's range
        if not (isinstance(self.n_beads, (int, np.integer)) and 4 <= self.n_beads <= 4 * self.lattice_cells**3):
            raise ValueError(f"n_beads={self.n_beads!r} must be an integer in [4, {4 * self.lattice_cells**3}]")
        if not self.bond_length > 0:
            raise ValueError(f"bond_length={self.bond_length!r} sigma must be > 0")
        if not self.exclusion_radius >= self.bond_length:
            raise ValueError(
                f"exclusion_radius={self.exclusion_radius!r} sigma must be >= bond_length={self.bond_length}"
            )

    def to_dict(self) -> dict:
        return dict(water_ratio=self.water_ratio, n_beads=self.n_beads, bond_length=self.bond_length,
                    exclusion_radius=self.exclusion_radius, lattice_cells=self.lattice_cells)

    @classmethod
    def from_dict(cls, d: dict) -> "GrainSpec":
        return cls(**d)


@dataclass
class Grain:
    """A built grain template.

    Attributes
    ----------
    positions : ndarray, shape (n_beads, 3)
        Bead positions [sigma], centre of mass at the origin, major axis along x.
    bonds : ndarray of int, shape (n_bonds, 2)
    angles : ndarray of int, shape (n_angles, 3)
        Bead triplets (i, j, k) with j the vertex.
    theta0 : ndarray, shape (n_angles,)
        Reference angles [rad].
    excluded_pairs : ndarray of int, shape (n_excl, 2)
        Intra-grain pairs without adhesion (i < j).
    """

    spec: GrainSpec
    positions: np.ndarray
    bonds: np.ndarray
    angles: np.ndarray
    theta0: np.ndarray
    excluded_pairs: np.ndarray = field(repr=False)

    @property
    def n_beads(self) -> int:
        return len(self.positions)

    @property
    def extent(self) -> np.ndarray:
        """Bounding-box size of the reference grain [sigma], shape (3,)."""
        return self.positions.max(axis=0) - self.positions.min(axis=0)


def fcc_sites(cells: int, bond_length: float) -> np.ndarray:
    """FCC lattice sites of a cells^3 block [sigma], shape (4 cells^3, 3); a = bond_length * sqrt(2)."""
    a = bond_length * np.sqrt(2.0)
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    idx = np.stack(np.meshgrid(*[np.arange(cells)] * 3, indexing="ij"), axis=-1).reshape(-1, 1, 3)
    return ((idx + basis[None]) * a).reshape(-1, 3)


def build_grain(spec: GrainSpec = GrainSpec()) -> Grain:
    """Carve the grain described by ``spec`` from an FCC block (deterministic, no randomness)."""
    b = spec.bond_length
    a = b * np.sqrt(2.0)
    sites = fcc_sites(spec.lattice_cells, b)
    centre = np.full(3, 0.5 * a * (spec.lattice_cells - 1) + 0.25 * a)
    site_of = {tuple(np.rint(s / (a / 2)).astype(int)): i for i, s in enumerate(sites)}
    axes = np.asarray(grain_axes_mm(spec.water_ratio))
    axes = axes / axes[2]
    rel = sites - centre
    r_ell = np.sqrt(((rel / axes) ** 2).sum(axis=1))
    steps = np.vstack([PRIMITIVE_DIRECTIONS, -PRIMITIVE_DIRECTIONS]) * 2  # in units of a/2
    steps = steps.astype(int)

    start = int(np.argmin(r_ell))
    chosen, seen = [], {start}
    heap = [(r_ell[start], start)]
    while heap and len(chosen) < spec.n_beads:
        _, i = heapq.heappop(heap)
        chosen.append(i)
        key = np.rint(sites[i] / (a / 2)).astype(int)
        for s in steps:
            j = site_of.get(tuple(key + s))
            if j is not None and j not in seen:
                seen.add(j)
                heapq.heappush(heap, (r_ell[j], j))
    if len(chosen) < spec.n_beads:
        raise ValueError(f"n_beads={spec.n_beads} does not fit a {spec.lattice_cells}^3-cell FCC block")

    pos = sites[np.array(chosen)]
    pos = pos - pos.mean(axis=0)
    bonds = _primitive_bonds(pos, b)
    angles, theta0 = _bond_angles(pos, bonds)
    excl = _close_pairs(pos, spec.exclusion_radius)
    return Grain(spec, pos, bonds, angles, theta0, excl)


def _primitive_bonds(pos: np.ndarray, b: float) -> np.ndarray:
    a = b * np.sqrt(2.0)
    key = {tuple(np.rint(p / (a / 2)).astype(int)): i for i, p in enumerate(pos)}
    bonds = []
    for i, p in enumerate(pos):
        k = np.rint(p / (a / 2)).astype(int)
        for d in (PRIMITIVE_DIRECTIONS * 2).astype(int):
            j = key.get(tuple(k + d))
            if j is not None:
                bonds.append((i, j))
    return np.array(sorted(bonds), dtype=int)


def _bond_angles(pos: np.ndarray, bonds: np.ndarray):
    nbrs = [[] for _ in range(len(pos))]
    for i, j in bonds:
        nbrs[i].append(j)
        nbrs[j].append(i)
    triplets = []
    for j, nb in enumerate(nbrs):
        nb = sorted(nb)
        for x in range(len(nb)):
            for y in range(x + 1, len(nb)):
                triplets.append((nb[x], j, nb[y]))
    tri = np.array(triplets, dtype=int)
    u = pos[tri[:, 0]] - pos[tri[:, 1]]
    v = pos[tri[:, 2]] - pos[tri[:, 1]]
    cos = (u * v).sum(1) / np.linalg.norm(u, axis=1) / np.linalg.norm(v, axis=1)
    return tri, np.arccos(np.clip(cos, -1.0, 1.0))


def _close_pairs(pos: np.ndarray, radius: float) -> np.ndarray:
    d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    i, j = np.nonzero(np.triu(d < radius, k=1))
    return np.stack([i, j], axis=1)
