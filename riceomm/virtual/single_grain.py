r"""Single-grain compression between two flat plates (the paper's Fig. 2 test), quasi-static.

The grain lies with its major axis parallel to the plates (as on the rheometer's table) and is
squeezed along its smallest axis. Each plate is a one-sided harmonic wall acting on bead
centres at a bead radius from its surface:

.. math::

    U = k_w \sum_i \big[\max(0, z_i - z_{top} + r_b)^2 + \max(0, z_{bot} + r_b - z_i)^2\big]

At each strain the energy is minimised (constraints held), and the plate force is the sum of
the wall forces. Stress = force / projected area of the grain on the plate, the paper's
apparent modulus convention (area of the plunger ~ area of the grain).

Quasi-static: the paper compresses at 1 mm/s; here each strain is an energy minimum, i.e. the
limit of a slow compression (no rate, no temperature). The grain's System is the whole model
(every effect: hardness, core, the LJ between its far bead pairs, extra effects) built by the
one System builder with the engine's bonds and kernels; the plates are the test's apparatus on
top. Stateful effects keep their initial state (a quasi-static test runs no dynamics).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import openmm
import pandas as pd

from ..effects import Model, Parameter
from ..engine import EngineSettings
from ..model.assembly import GrainAssembly, build_system
from ..model.grain import Grain, GrainSpec, build_grain
from ..platforms import make_context
from .inflection import inflection_point
from .params import resolve

BEAD_RADIUS = 0.5  # sigma
#: Edge of the (large) periodic box of a single grain when pair effects are added [sigma].
ISOLATED_BOX = 100.0


def single_grain_compression(grain: Grain, model: Model, strains=np.linspace(0, 0.2, 11), wall_k: float = 2000.0,
                             engine: EngineSettings | None = None, *, tolerance: float = 1e-6,
                             max_iterations: int = 5000, on_failure: str = "raise") -> pd.DataFrame:
    """Plate force and stress vs engineering strain of one grain.

    Parameters
    ----------
    grain : Grain
    model : Model
        The physics: every effect acts (pair effects see a periodic box of edge ``ISOLATED_BOX``
        sigma, an isolated grain).
    strains : array
        Engineering strains in [0, 1), in the order they are applied (increasing: a loading path).
    wall_k : float
        Plate stiffness [epsilon/sigma^2].
    engine : EngineSettings
        Bonds, kernels, platform and threads (default: ``EngineSettings()``).
    tolerance : float
        Minimiser tolerance [epsilon/sigma] (OpenMM's force criterion).
    max_iterations : int
        Minimiser iterations per strain.
    on_failure : {"raise", "stop"}
        When the minimiser fails (OpenMM error or non-finite positions): raise, or return the
        curve up to the last strain that worked.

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
    area = projected_area(x0)

    engine = engine or EngineSettings()
    asm = GrainAssembly(grain, x0, np.full(3, ISOLATED_BOX))
    system = build_system(asm, model.effects(), bonds=engine.bonds, bond_k=engine.bond_k, lj=engine.lj_kernel(),
                          bonded=engine.bonded_kernel())
    wall = openmm.CustomExternalForce(
        "wall_k*(max(0, z - z_top + rb)^2 + max(0, z_bot + rb - z)^2)")
    for name, v in (("wall_k", wall_k), ("z_top", zc + h0 / 2), ("z_bot", zc - h0 / 2), ("rb", BEAD_RADIUS)):
        wall.addGlobalParameter(name, v)
    for i in range(grain.n_beads):
        wall.addParticle(i, [])
    wall.setForceGroup(5)
    system.addForce(wall)
    ctx = make_context(system, openmm.VerletIntegrator(0.001), engine.platform, engine.threads)
    ctx.setPositions(x0)
    rows = []
    for s in strains:
        gap = h0 * (1 - s)
        ctx.setParameter("z_top", zc + gap / 2)
        ctx.setParameter("z_bot", zc - gap / 2)
        try:
            openmm.LocalEnergyMinimizer.minimize(ctx, tolerance, max_iterations)
            z = ctx.getState(getPositions=True).getPositions(asNumpy=True)._value[:, 2]
            if not np.all(np.isfinite(z)) or np.any(np.abs(z - zc) > gap / 2 + 2 * BEAD_RADIUS):
                # NaN, or beads pushed through a plate: the minimiser blew up
                raise openmm.OpenMMException(f"minimisation blew up at strain {s}")
        except openmm.OpenMMException:
            if on_failure == "stop" and rows:
                break
            raise
        f_top = 2 * wall_k * np.clip(z - (zc + gap / 2) + BEAD_RADIUS, 0, None).sum()
        f_bot = 2 * wall_k * np.clip((zc - gap / 2) + BEAD_RADIUS - z, 0, None).sum()
        force = 0.5 * (f_top + f_bot)
        rows.append({"strain": s, "gap [sigma]": gap, "force [epsilon/sigma]": force,
                     "stress [epsilon/sigma^3]": force / area})
    return pd.DataFrame(rows)


def projected_area(x) -> float:
    """Apparent contact area [sigma^2] of a grain lying with its smallest extent along z: the ellipse
    inscribed in its x-y bounding box (bead surfaces included)."""
    x = np.asarray(x, dtype=float)
    return float(np.pi / 4 * (np.ptp(x[:, 0]) + 2 * BEAD_RADIUS) * (np.ptp(x[:, 1]) + 2 * BEAD_RADIUS))


def apparent_modulus(curve: pd.DataFrame, max_strain: float = 0.1) -> float:
    """Slope [epsilon/sigma^3] of stress vs strain through the origin region, up to ``max_strain``."""
    d = curve[curve["strain"] <= max_strain + 1e-12]
    if len(d) < 3:
        raise ValueError(f"need >= 3 points up to strain {max_strain}, have {len(d)}")
    return float(np.polyfit(d["strain"], d["stress [epsilon/sigma^3]"], 1)[0])


#: Version of this test's method; raise it when a change of the code changes its results, so that
#: runs made before get other run ids and are not reused (``riceomm.sweeps.tasks.virtual_task``).
METHOD_VERSION = 1

#: Parameters of the ``single_grain`` virtual test: name -> Parameter (default, unit, meaning, bounds).
PARAMS = {
    "water_ratio": Parameter(1.4, "", "Table 1 grain shape: 1.2, 1.4 or 1.6"),
    "n_beads": Parameter(125, "", "beads per grain (paper: 125)", low=2),
    "max_strain": Parameter(0.8, "", "final engineering strain (paper: 0.8)", low=0.0, high=1.0, low_open=True,
                            high_open=True),
    "strain_step": Parameter(0.02, "", "engineering strain between two minimised states", low=0.0, low_open=True),
    "modulus_max_strain": Parameter(0.1, "", "apparent modulus: linear fit through the curve up to this strain", low=0.0, low_open=True),
    "inflection_window": Parameter(0.2, "", "smoothing window of the inflection search (strain)", low=0.0,
                                   low_open=True),
    "wall_k": Parameter(2000.0, "epsilon/sigma^2", "plate stiffness", low=0.0, low_open=True),
    "tolerance": Parameter(1.0, "epsilon/sigma", "minimiser tolerance", low=0.0, low_open=True),
    "max_iterations": Parameter(1000, "", "minimiser iterations per strain", low=0.0, low_open=True),
    "seed": Parameter(1, "", "unused (deterministic); kept so replicate seeds are uniform across tests"),
}


def single_grain_test(params: dict, out_dir, engine, log=print, model: Model | None = None, **_) -> list[dict]:
    r"""The ``single_grain`` virtual test (Fig. 2): plate compression of one grain to ``max_strain``.

    Quasi-static (an energy minimum at every strain, no rate or temperature: the limit of the
    paper's slow 1 mm/s test). The grain carries the whole ``model``. Where the minimiser fails
    (the squeezed grain's 1-3 core near strain 0.4-0.5) the curve stops and
    ``max_strain_reached`` says where.

    Beyond the strain ``1 - 2 r_b / h0`` (``monolayer_strain``: the gap is one bead diameter) the
    plates press into the beads themselves and the stress rises with ``wall_k``: the model's
    analogue of the grain being squashed flat.

    Observables: ``grain_apparent_modulus`` [epsilon/sigma^3] (slope up to ``modulus_max_strain``,
    stress = plate force / projected grain area), ``grain_inflection_strain`` [1] and
    ``grain_inflection_stress`` [epsilon/sigma^3] (:func:`riceomm.virtual.inflection.inflection_point`;
    NaN and ``grain_inflection_found`` = 0 when the curve never turns from concave to convex),
    ``grain_peak_stress`` [epsilon/sigma^3] and ``grain_peak_strain`` [1] (the largest stress below the
    monolayer strain: the grain's yield peak), ``grain_monolayer_strain`` [1],
    ``max_strain_reached`` [1]. Writes ``curve.csv``.
    """
    model = model or Model()
    p = resolve(PARAMS, params, "single_grain")
    grain = build_grain(GrainSpec(water_ratio=p["water_ratio"], n_beads=p["n_beads"]))
    n = int(round(p["max_strain"] / p["strain_step"]))
    strains = np.linspace(0.0, p["max_strain"], n + 1)
    curve = single_grain_compression(grain, model, strains, p["wall_k"], engine, tolerance=p["tolerance"],
                                     max_iterations=p["max_iterations"], on_failure="stop")
    done = curve["strain"].values
    if len(curve) < len(strains):
        log(f"single_grain: {model}: minimisation failed beyond strain {done[-1]:.3f}; the curve stops there")
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    curve.to_csv(Path(out_dir) / "curve.csv", index=False)
    x = curve["strain"].values
    y = curve["stress [epsilon/sigma^3]"].values
    ax = int(np.argmin(grain.extent))
    h0 = float(grain.extent[ax]) + 2 * BEAD_RADIUS
    infl = inflection_point(x, y, window=p["inflection_window"])
    mono = 1 - 2 * BEAD_RADIUS / h0
    below = np.nonzero(x < mono)[0]
    ipk = int(below[np.argmax(y[below])]) if len(below) else int(np.argmax(y))  # the grain's own yield peak
    modulus = apparent_modulus(curve, p["modulus_max_strain"])
    rows = [
        {"observable": "grain_apparent_modulus", "value": modulus, "unit": "epsilon/sigma^3"},
        {"observable": "grain_inflection_strain", "value": infl.strain, "unit": "1"},
        {"observable": "grain_inflection_stress", "value": infl.stress, "unit": "epsilon/sigma^3"},
        {"observable": "grain_inflection_found", "value": float(infl.found), "unit": "1"},
        {"observable": "grain_peak_stress", "value": float(y[ipk]), "unit": "epsilon/sigma^3"},
        {"observable": "grain_peak_strain", "value": float(x[ipk]), "unit": "1"},
        {"observable": "grain_monolayer_strain", "value": mono, "unit": "1"},
        {"observable": "max_strain_reached", "value": float(done[-1]), "unit": "1"},
    ]
    log(f"single_grain: {model}, water ratio {p['water_ratio']}: modulus {modulus:.4g} epsilon/sigma^3, "
        f"inflection strain {infl.strain:.3f}")
    return rows
