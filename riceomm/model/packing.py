"""Grain-filling model: grains on a voxel grid, random orientations, compressed to a free volume.

One grain per voxel of an nx x ny x nz grid (paper: 3 x 3 x 3 = 27), each turned by a uniformly
random rotation (seeded), in a loose periodic box. The box is then shrunk isotropically with a
soft force-capped repulsion under Langevin dynamics (grain centres follow the box affinely),
the real LJ is switched on, the energy minimised and the packing relaxed. The free-volume
fraction is measured (:func:`riceomm.analysis.free_volume_fraction`) and the box corrected
until it is within ``tolerance`` of the target.
"""

from __future__ import annotations

from dataclasses import dataclass, asdict

import numpy as np
import openmm
from scipy.spatial.transform import Rotation

from ..analysis.freevolume import BEAD_RADIUS, PROBE_RADIUS, free_volume_fraction
from ..effects import SoftRepulsion
from ..effects.base import check_number
from .assembly import GrainAssembly
from .grain import Grain


@dataclass(frozen=True)
class PackingSpec:
    """How to build a grain-filling model.

    Parameters
    ----------
    grid : tuple of 3 int
        Voxels (= grains) per axis.
    free_volume : float
        Target free-volume fraction, in (0, 1) (paper: 0.20 ... 0.45, default 0.30).
    seed : int
        Seed of the orientations and of the packing dynamics.
    tolerance : float
        Accepted |measured - target| free-volume fraction (<= 0.01).
    compress_time : float
        Duration of the soft isotropic compression [tau].
    relax_time : float
        Langevin relaxation with the real potentials after each minimisation [tau].
    probe_radius : float
        Probe radius of the free-volume measure [sigma].
    max_iterations : int
        Box corrections before giving up.
    """

    grid: tuple = (3, 3, 3)
    free_volume: float = 0.30
    seed: int = 1
    tolerance: float = 0.005
    compress_time: float = 4.0
    relax_time: float = 1.0
    probe_radius: float = PROBE_RADIUS
    max_iterations: int = 12

    def __post_init__(self):
        check_number("free_volume", self.free_volume, low=0.0, high=1.0, low_open=True, high_open=True)
        check_number("tolerance", self.tolerance, low=0.0, high=0.01, low_open=True)
        if len(self.grid) != 3 or any(int(g) != g or g < 1 for g in self.grid):
            raise ValueError(f"grid={self.grid!r} must be three positive integers")

    def to_dict(self):
        d = asdict(self)
        d["grid"] = list(self.grid)
        return d

    @classmethod
    def from_dict(cls, d):
        d = dict(d)
        d["grid"] = tuple(d.get("grid", (3, 3, 3)))
        return cls(**d)


def loose_assembly(grain: Grain, grid, seed: int) -> GrainAssembly:
    """Grains at voxel centres with seeded random orientations, voxels large enough for no overlap."""
    rng = np.random.default_rng(seed)
    n = int(np.prod(grid))
    rots = Rotation.random(n, random_state=rng).as_matrix()
    reach = np.linalg.norm(grain.positions, axis=1).max()
    voxel = 2 * reach + 1.5
    idx = np.stack(np.meshgrid(*[np.arange(g) for g in grid], indexing="ij"), -1).reshape(-1, 3)
    pos = np.concatenate([grain.positions @ r.T + (c + 0.5) * voxel for r, c in zip(rots, idx)])
    return GrainAssembly(grain, pos, voxel * np.asarray(grid, dtype=float))


def measure_free_volume(assembly: GrainAssembly, probe_radius: float = PROBE_RADIUS, spacing: float = 0.2) -> float:
    """The paper's free-volume fraction of an assembly (bead radius sigma/2, probe radius given)."""
    return free_volume_fraction(assembly.positions, assembly.box, BEAD_RADIUS, probe_radius, spacing)


def pack(grain: Grain, spec: PackingSpec, effects, settings, log=print):
    """Build and relax a packing at the target free volume.

    ``effects`` are the run's effects (hardness, adhesion, ...); a SoftRepulsion is added for the
    compression stage and switched off afterwards. Returns ``(assembly, info)`` with ``info``
    holding the measured free-volume fraction and the iterations.
    """
    from ..engine import make_simulation, read_state  # late import: engine imports model
    from ..protocols.schedule import IsotropicRamp, Periodic
    from ..protocols.updaters import BoxResize, rescale_grains

    asm = loose_assembly(grain, spec.grid, spec.seed)
    phi0 = measure_free_volume(asm, spec.probe_radius)
    v_occ = (1 - phi0) * np.prod(asm.box)
    target_box = asm.box * (v_occ / (1 - spec.free_volume) / np.prod(asm.box)) ** (1 / 3)

    pair_effects = [e for e in effects if e.pairwise]
    soft = SoftRepulsion(A=10.0)
    all_effects = list(effects) + [soft]
    sim = make_simulation(asm, all_effects, settings, spec.seed, friction=5.0)
    ctx = sim.context
    for e in pair_effects:
        e.set_strength(ctx, 0.0)
    cutoff = max(e.cutoff for e in all_effects if e.pairwise)
    steps = int(round(spec.compress_time / settings.dt))
    resize = BoxResize(Periodic(10), IsotropicRamp(tuple(asm.box), tuple(target_box), spec.compress_time),
                       settings.dt, grain.n_beads, cutoff)
    sim.reporters.append(resize)
    sim.step(steps)
    sim.reporters.remove(resize)
    st = read_state(ctx)
    rescale_grains(ctx, st["positions"], st["box"], target_box, grain.n_beads)

    # Push overlaps apart with ever stiffer soft repulsion before the r^-12 wall comes on.
    for a in (10.0, 100.0, 1000.0):
        soft.set_strength(ctx, a / soft["A"])
        openmm.LocalEnergyMinimizer.minimize(ctx, 1e-2, 1000)
    soft.set_strength(ctx, 0.0)
    for e in pair_effects:
        e.set_strength(ctx, 1.0)
    relax_steps = int(round(spec.relax_time / settings.dt))
    history = []
    for it in range(spec.max_iterations):
        openmm.LocalEnergyMinimizer.minimize(ctx, 1e-3, 2000)
        sim.step(relax_steps)
        st = read_state(ctx, energy=True)
        if not np.isfinite(st["potential"]):
            raise RuntimeError(f"packing blew up (potential energy {st['potential']}) at iteration {it}")
        cur = GrainAssembly(grain, st["positions"], st["box"])
        phi = measure_free_volume(cur, spec.probe_radius)
        history.append({"iteration": it, "box_sigma": st["box"].tolist(), "free_volume": phi})
        log(f"packing: iteration {it}: box {np.round(st['box'], 3).tolist()} sigma, free volume {phi:.4f} "
            f"(target {spec.free_volume})")
        if abs(phi - spec.free_volume) <= spec.tolerance:
            info = {"free_volume_measured": phi, "free_volume_target": spec.free_volume,
                    "iterations": history, "potential_energy_epsilon": st["potential"]}
            return cur, info
        new_box = st["box"] * _volume_factor(history, spec.free_volume) ** (1 / 3)
        rescale_grains(ctx, st["positions"], st["box"], new_box, grain.n_beads)
    raise RuntimeError(f"packing did not reach free_volume={spec.free_volume} within {spec.max_iterations} "
                       f"corrections; history: {history}")


def _volume_factor(history, target: float) -> float:
    """Box-volume factor towards the target free volume: a secant step in (ln V, phi) once two
    iterations exist (free volume rises with volume), else the constant-occupied-volume guess."""
    phi = history[-1]["free_volume"]
    factor = (1 - phi) / (1 - target)
    if len(history) >= 2:
        (v1, p1), (v2, p2) = [(np.log(np.prod(h["box_sigma"])), h["free_volume"]) for h in history[-2:]]
        if v2 != v1 and (p2 - p1) / (v2 - v1) > 0:
            factor = float(np.exp((target - p2) / ((p2 - p1) / (v2 - v1))))
    return float(np.clip(factor, 0.9, 1.1))
