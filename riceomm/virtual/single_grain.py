r"""Single-grain compression between two flat plates (the paper's Fig. 2 test), quasi-static.

The grain lies with its major axis parallel to the plates (as on the rheometer's table) and is
squeezed along its smallest axis. Each plate is a one-sided harmonic wall acting on bead
centres at a bead radius from its surface:

.. math::

    U = k_w \sum_i \big[\max(0, z_i - z_{top} + r_b)^2 + \max(0, z_{bot} + r_b - z_i)^2\big]

At each strain the energy is minimised (constraints held), and the plate force is the sum of
the wall forces. Stress = force / projected area of the grain on the plate, the paper's
apparent modulus convention (area of the plunger ~ area of the grain).
"""

from __future__ import annotations

import numpy as np
import openmm
import pandas as pd

from ..effects import GrainHardness
from ..model.assembly import GrainAssembly
from ..model.grain import Grain
from ..platforms import make_context

BEAD_RADIUS = 0.5  # sigma


def single_grain_compression(grain: Grain, K: float, strains=np.linspace(0, 0.2, 11), wall_k: float = 2000.0,
                             platform: str = "Reference") -> pd.DataFrame:
    """Plate force and stress vs engineering strain of one grain.

    Returns a DataFrame with ``strain``, ``gap [sigma]``, ``force [epsilon/sigma]``, ``stress [epsilon/sigma^3]``.
    """
    strains = np.asarray(strains, dtype=float)
    if np.any(strains < 0) or np.any(strains >= 1):
        raise ValueError(f"strains={strains.tolist()} must lie in [0, 1)")
    x0 = grain.positions.copy()
    axis = int(np.argmin(grain.extent))
    perm = [a for a in range(3) if a != axis] + [axis]
    x0 = x0[:, perm]                           # smallest extent along z
    h0 = float(np.ptp(x0[:, 2])) + 2 * BEAD_RADIUS
    zc = 0.5 * (x0[:, 2].max() + x0[:, 2].min())
    area = np.pi / 4 * (np.ptp(x0[:, 0]) + 2 * BEAD_RADIUS) * (np.ptp(x0[:, 1]) + 2 * BEAD_RADIUS)

    asm = GrainAssembly(grain, x0, np.full(3, 100.0))
    system = openmm.System()
    for _ in range(grain.n_beads):
        system.addParticle(1.0)
    for i, j in grain.bonds:
        system.addConstraint(int(i), int(j), grain.spec.bond_length)
    GrainHardness(K=K).add_to(system, asm)
    wall = openmm.CustomExternalForce(
        "wall_k*(max(0, z - z_top + rb)^2 + max(0, z_bot + rb - z)^2)")
    for name, v in (("wall_k", wall_k), ("z_top", zc + h0 / 2), ("z_bot", zc - h0 / 2), ("rb", BEAD_RADIUS)):
        wall.addGlobalParameter(name, v)
    for i in range(grain.n_beads):
        wall.addParticle(i, [])
    wall.setForceGroup(5)
    system.addForce(wall)
    ctx = make_context(system, openmm.VerletIntegrator(0.001), platform)
    ctx.setPositions(x0)
    rows = []
    for s in strains:
        gap = h0 * (1 - s)
        ctx.setParameter("z_top", zc + gap / 2)
        ctx.setParameter("z_bot", zc - gap / 2)
        openmm.LocalEnergyMinimizer.minimize(ctx, 1e-6, 5000)
        st = ctx.getState(getPositions=True)
        z = st.getPositions(asNumpy=True)._value[:, 2]
        f_top = 2 * wall_k * np.clip(z - (zc + gap / 2) + BEAD_RADIUS, 0, None).sum()
        f_bot = 2 * wall_k * np.clip((zc - gap / 2) + BEAD_RADIUS - z, 0, None).sum()
        force = 0.5 * (f_top + f_bot)
        rows.append({"strain": s, "gap [sigma]": gap, "force [epsilon/sigma]": force,
                     "stress [epsilon/sigma^3]": force / area})
    return pd.DataFrame(rows)


def apparent_modulus(curve: pd.DataFrame, max_strain: float = 0.1) -> float:
    """Slope [epsilon/sigma^3] of stress vs strain through the origin region, up to ``max_strain``."""
    d = curve[curve["strain"] <= max_strain + 1e-12]
    if len(d) < 3:
        raise ValueError(f"need >= 3 points up to strain {max_strain}, have {len(d)}")
    return float(np.polyfit(d["strain"], d["stress [epsilon/sigma^3]"], 1)[0])
