"""The grain: carving, bond network, floppiness without angles, rigidity and hardness with K."""

from __future__ import annotations

import numpy as np
import pytest

from riceomm.model.grain import PRIMITIVE_DIRECTIONS, TABLE1_AXES_MM, GrainSpec, build_grain
from riceomm.effects import Model
from riceomm.engine import EngineSettings
from riceomm.virtual import apparent_modulus, single_grain_compression


def test_paper_grain_shape_and_network():
    g = build_grain(GrainSpec())
    assert g.n_beads == 125
    d = g.positions[g.bonds[:, 1]] - g.positions[g.bonds[:, 0]]
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)  # bond length = 1 sigma
    dirs = PRIMITIVE_DIRECTIONS / np.linalg.norm(PRIMITIVE_DIRECTIONS, axis=1)[:, None]
    cos = np.abs(d / np.linalg.norm(d, axis=1)[:, None] @ dirs.T)
    assert np.allclose(cos.max(axis=1), 1.0)  # every bond along one of the three primitive directions
    # connected: a union-find over bonds yields one component
    parent = list(range(g.n_beads))
    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i
    for i, j in g.bonds:
        parent[find(i)] = find(j)
    assert len({find(i) for i in range(g.n_beads)}) == 1
    # shape follows Table 1: long axis > transverse major > transverse minor
    ext = g.extent + 1.0
    assert ext[0] > ext[1] > ext[2]
    ax = TABLE1_AXES_MM[1.4]
    assert ext[0] / ext[2] == pytest.approx(ax[0] / ax[2], rel=0.2)  # lattice granularity: 3-4 planes thick
    angles = np.degrees(g.theta0)
    assert set(np.round(angles).astype(int)) == {60, 120, 180}


def test_water_ratio_changes_shape():
    a = build_grain(GrainSpec(water_ratio=1.2)).extent
    c = build_grain(GrainSpec(water_ratio=1.6)).extent
    assert c[0] / c[2] > a[0] / a[2] * 0.99  # 1.6 is the most elongated in Table 1 (8.76/2.27 vs 7.41/1.95)


def _constraint_jacobian(g):
    x = g.positions
    J = np.zeros((len(g.bonds), 3 * g.n_beads))
    for k, (i, j) in enumerate(g.bonds):
        d = x[i] - x[j]
        J[k, 3 * i:3 * i + 3] = d
        J[k, 3 * j:3 * j + 3] = -d
    return J


def _angle_hessian(g, K=1.0, h=1e-5):
    """Hessian of the angle energy by central differences of its analytic gradient."""
    x0 = g.positions.ravel()
    tri, th0 = g.angles, g.theta0

    def grad(xf):
        x = xf.reshape(-1, 3)
        a, b = x[tri[:, 0]] - x[tri[:, 1]], x[tri[:, 2]] - x[tri[:, 1]]
        na, nb = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1)
        c = np.clip((a * b).sum(1) / (na * nb), -1, 1)
        th = np.arccos(c)
        s = np.sqrt(np.maximum(1 - c * c, 1e-300))
        # dtheta/dc = -1/sin; straight triplets (sin=0) use the limit via the cross-product form below
        g_out = np.zeros_like(x)
        for n in range(len(tri)):
            if s[n] < 1e-8:  # straight: U = K/2 (theta-pi)^2 has zero gradient at theta = pi
                continue
            dc_da = b[n] / (na[n] * nb[n]) - c[n] * a[n] / na[n] ** 2
            dc_db = a[n] / (na[n] * nb[n]) - c[n] * b[n] / nb[n] ** 2
            pref = K * (th[n] - th0[n]) * (-1.0 / s[n])
            g_out[tri[n, 0]] += pref * dc_da
            g_out[tri[n, 2]] += pref * dc_db
            g_out[tri[n, 1]] -= pref * (dc_da + dc_db)
        return g_out.ravel()

    n = len(x0)
    H = np.zeros((n, n))
    for k in range(n):
        e = np.zeros(n)
        e[k] = h
        H[:, k] = (grad(x0 + e) - grad(x0 - e)) / (2 * h)
    return 0.5 * (H + H.T)


def test_network_is_floppy_without_angles_and_rigid_with_them():
    g = build_grain(GrainSpec(n_beads=30))
    J = _constraint_jacobian(g)
    rank = np.linalg.matrix_rank(J)
    assert rank == len(g.bonds)  # no redundant constraints (the full FCC network would have some)
    null = np.linalg.svd(J)[2][rank:].T          # motions that keep all bond lengths
    floppy = null.shape[1] - 6                   # minus three translations and three rotations
    assert floppy > 0                            # bonds alone do not hold the shape: K sets the hardness
    assert floppy >= 30                          # 40 for this 30-bead grain (114 for the paper's)
    # With angles the Hessian projected on the bond-preserving motions keeps the 6 rigid-body zero
    # modes and at most one delocalised mechanism that angles resist only beyond second order.
    H = null.T @ _angle_hessian(g) @ null
    ev = np.linalg.eigvalsh(H)
    n_zero = int(np.sum(np.abs(ev) < 1e-6 * np.abs(ev).max()))
    assert 6 <= n_zero <= 7


@pytest.mark.parametrize("platform", ["Reference"])
def test_single_grain_modulus_rises_with_K(small_grain, platform):
    mods = [apparent_modulus(single_grain_compression(small_grain, Model(K=K), np.linspace(0, 0.1, 6),
                                                      engine=EngineSettings(platform=platform)))
            for K in (10.0, 100.0, 1000.0)]
    assert mods[0] > 0
    assert mods[0] < mods[1] < mods[2]


def test_a_water_ratio_between_table_1_rows_gets_interpolated_axes():
    """1.3 lies halfway between Table 1's 1.2 and 1.4 rows: its axes are their mean, its grain and its
    length unit lie between theirs; outside 1.2-1.6 the shape is refused, not extrapolated."""
    from riceomm.model.grain import grain_axes_mm
    from riceomm.physical import sigma_mm_for

    mid = np.mean([TABLE1_AXES_MM[1.2], TABLE1_AXES_MM[1.4]], axis=0)
    np.testing.assert_allclose(grain_axes_mm(1.3), mid, rtol=1e-12)
    assert grain_axes_mm(1.4) == TABLE1_AXES_MM[1.4]
    g = build_grain(GrainSpec(water_ratio=1.3))
    assert g.n_beads == 125
    lo, hi = sorted((sigma_mm_for(GrainSpec(water_ratio=1.2)), sigma_mm_for(GrainSpec(water_ratio=1.4))))
    assert lo * 0.95 <= sigma_mm_for(GrainSpec(water_ratio=1.3)) <= hi * 1.05
    for bad in (1.1, 1.7):
        with pytest.raises(ValueError, match="outside Table 1's range 1.2-1.6"):
            GrainSpec(water_ratio=bad)
