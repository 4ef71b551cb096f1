"""Free-volume fraction against analytic cases."""

from __future__ import annotations

import numpy as np
import pytest

from riceomm.analysis import free_volume_fraction, void_fraction
from riceomm.model.grain import build_grain, GrainSpec
from riceomm.model.packing import PackingSpec


@pytest.mark.parametrize("centre", [[5.0, 5.0, 5.0], [0.0, 0.0, 0.0], [9.9, 0.1, 5.0]])
def test_one_sphere_in_a_box(centre):
    L, r, rp = 10.0, 2.0, 0.5
    phi = free_volume_fraction(np.array([centre]), np.full(3, L), radius=r, probe_radius=rp, spacing=0.1)
    exact = 1 - 4 / 3 * np.pi * (r + rp) ** 3 / L**3
    # midpoint grid of spacing 0.1 on a sphere of radius 2.5: error ~ (surface x spacing^2 / R) / V ~ 1e-4
    assert phi == pytest.approx(exact, abs=1e-3)


def test_two_overlapping_spheres_lens():
    L, r = 12.0, 1.5
    d = 2.0
    phi = free_volume_fraction(np.array([[6.0, 6, 6], [6.0 + d, 6, 6]]), np.full(3, L), radius=r,
                               probe_radius=0.0, spacing=0.08)
    cap = np.pi * (4 * r + d) * (2 * r - d) ** 2 / 12  # lens volume of two equal spheres
    exact = 1 - (2 * 4 / 3 * np.pi * r**3 - cap) / L**3
    assert phi == pytest.approx(exact, abs=1e-3)


def test_grain_interior_is_not_free():
    """Every point inside a grain's convex hull is within bead + probe radius (sigma) of a bead."""
    from scipy.spatial import Delaunay, cKDTree

    g = build_grain(GrainSpec())
    rng = np.random.default_rng(5)
    lo, hi = g.positions.min(axis=0), g.positions.max(axis=0)
    pts = rng.uniform(lo, hi, size=(20000, 3))
    inside = pts[Delaunay(g.positions).find_simplex(pts) >= 0]
    assert len(inside) > 1000
    d, _ = cKDTree(g.positions).query(inside)
    assert d.max() < 1.0  # 0.5 sigma bead + 0.5 sigma probe
    box = np.full(3, 20.0)
    pos = g.positions + 10.0
    assert void_fraction(pos, box) > free_volume_fraction(pos, box)  # the body measure leaves more space


@pytest.mark.parametrize("box, reach", [((7.3, 8.1, 6.6), 1.0), ((9.0, 5.5, 3.1), 0.7071), ((6.0, 6.4, 2.2), 1.3)])
def test_marked_points_are_those_a_nearest_bead_search_finds(box, reach):
    """Which grid points a bead reaches, against scipy's periodic nearest-bead search (the former
    implementation), point by point, with beads across faces, far outside the box and, in the last
    box, a reach beyond half an edge."""
    from scipy.spatial import cKDTree

    from riceomm.analysis.freevolume import covered_points

    rng = np.random.default_rng(23)
    box = np.array(box)
    m = int(0.6 * np.prod(box) / (4.19 * reach**3))  # about half of the points covered
    x = rng.uniform(-1.5, 1.5, (m, 3)) * box  # raw positions, many images away
    n = np.ceil(box / 0.2).astype(int)
    axes = [(np.arange(k) + 0.5) * (L / k) for k, L in zip(n, box)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    d, _ = cKDTree(np.mod(x, box) % box, boxsize=box).query(pts, k=1)
    want = (d < reach).reshape(n)
    got = covered_points(x, box, n, reach)
    assert got.shape == tuple(n)
    assert 0.05 < want.mean() < 0.95  # neither trivially empty nor full
    assert np.array_equal(got, want)


def test_free_volume_validation():
    for bad in (0.0, 1.0, -0.1, 1.5):
        with pytest.raises(ValueError, match=f"free_volume={bad}"):
            PackingSpec(free_volume=bad)


def test_packing_hits_target(small_packing):
    asm, info = small_packing
    assert abs(info["free_volume_measured"] - 0.30) <= 0.01
    phi = free_volume_fraction(asm.positions, asm.box)  # measured again, independently of the packer
    assert abs(phi - 0.30) <= 0.01
