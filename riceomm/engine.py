"""Simulation set-up: Langevin NVT integrator, platform, Simulation object."""

from __future__ import annotations

from dataclasses import dataclass, asdict

import numpy as np
import openmm
from openmm import app
from scipy import sparse

from . import units
from .effects.base import check_number
from .effects.fast_lj import ENERGY_ONLY_GROUP, INTEGRATION_GROUPS
from .kernels import plugin
from .model.assembly import BOND_KINDS, CONSTRAINT_COUPLING, GrainAssembly, bond_angles, build_system, build_topology
from .platforms import check_platform_name, get_platform, kernel_platform


class SimulationBlewUpError(RuntimeError):
    """Energies or positions became NaN/inf during a run."""


class RunFailedError(RuntimeError):
    """A run of the sweep engine ended failed: it blew up, or the machinery gave it up (no Dask
    worker, a lost scheduler); the message carries the run's own reason."""


@dataclass(frozen=True)
class EngineSettings:
    """Integrator and platform settings (reduced units).

    Parameters
    ----------
    temperature : float
        kT / epsilon. Default: the paper's 298 K with epsilon = 1 eV, 0.02568.
    friction : float
        Langevin friction [1/tau]. Default 0.5, the Kremer-Grest value (the paper's NVT_Kremer_Grest).
    dt : float
        Time step [tau]. Paper: 0.001.
    platform : str
        "auto" (default): Reference where nothing is constrained and no force has a CPU kernel of
        its own (pair-list forces: ``riceomm.platforms.CPU_KERNEL_FORCES``): the default model, a
        test's apparatus, effects on bond, angle and external forces (faster per step, the same run
        bit for bit); else CPU (effects on CustomNonbondedForce, constraints); or Reference, CPU,
        CUDA, OpenCL. A run records the platform it used.
    threads : int or None
        CPU threads (None: all cores).
    bonds : str
        "harmonic" (default): stiff harmonic bonds of stiffness ``bond_k``, bond-length
        fluctuation sqrt(kT/k) = 0.002 sigma; or "constraints": rigid bonds held by OpenMM's
        constraint solver (the design card's representation, kept as the reference), whose
        coupling matrix follows the grains' angles (:class:`ConstraintCouplingRefresh`: with the
        matrix of the reference angles, compressed soft grains, K = 10, ended in NaN; see
        benchmarks/constraints_soft.py); 3-5x slower; see README.
    bond_k : float
        Harmonic bond stiffness [epsilon/sigma^2] when bonds = "harmonic".
    constraint_tolerance : float
        Relative tolerance of the constraint solver when bonds = "constraints".
    lj : str
        "auto" (default): "plugin" where it is available (as for ``bonded``), else "nonbonded".
        "plugin": riceomm's C++ ``GrainPairForce`` (a Verlet list that leaves out the excluded
        intra-grain pairs, three quarters of the neighbours; ``riceomm.kernels``); "nonbonded": the LJ
        on OpenMM's NonbondedForce kernel (``riceomm.effects.fast_lj``); "custom": the design card's
        CustomNonbondedForce (reference). Identical forces and energies (tested).
    bonded : str
        "auto" (default): "plugin" where it is available (Reference and CPU platforms, a C++
        compiler to build it once), else "native". "plugin": the stiff bonds, angles (K) and
        GrainCore in riceomm's C++ ``GrainBondedForce`` (``riceomm.kernels``; identical energies
        and forces, tested); "native": OpenMM's HarmonicBondForce, HarmonicAngleForce and
        CustomBondForce (the design card's forces, reference).
    integrator : str
        "auto" (default): "plugin" where it is available and the bonds are not constraints, else
        "native". "plugin": riceomm's C++ ``GrainLangevinIntegrator`` (OpenMM's LangevinMiddle step,
        the same operations - identical trajectory at T = 0 - with counter-based random numbers
        drawn on all threads; ``riceomm.kernels``); "native": OpenMM's LangevinMiddleIntegrator.
    """

    temperature: float = units.PAPER_REDUCED_TEMPERATURE
    friction: float = 0.5
    dt: float = 0.001
    platform: str = "auto"
    threads: int | None = None
    bonds: str = "harmonic"
    bond_k: float = 5000.0
    lj: str = "auto"
    bonded: str = "auto"
    integrator: str = "auto"
    constraint_tolerance: float = 1e-6

    def __post_init__(self):
        check_number("temperature", self.temperature, low=0.0)
        check_number("friction", self.friction, low=0.0)
        check_number("dt", self.dt, low=0.0, low_open=True)
        if self.threads is not None and (isinstance(self.threads, bool) or int(self.threads) != self.threads
                                         or self.threads < 1):
            raise ValueError(f"threads={self.threads!r} must be a positive integer (or unset: all cores)")
        check_platform_name(self.platform)
        if self.bonds not in BOND_KINDS:
            raise ValueError(f"bonds={self.bonds!r} must be one of {', '.join(repr(k) for k in BOND_KINDS)}")
        check_number("bond_k", self.bond_k, low=0.0, low_open=True)
        check_number("constraint_tolerance", self.constraint_tolerance, low=0.0, low_open=True)
        if self.lj not in ("auto", "custom", "nonbonded", "plugin"):
            raise ValueError(f"lj={self.lj!r} must be 'auto', 'custom', 'nonbonded' or 'plugin'")
        if self.bonded not in ("auto", "plugin", "native"):
            raise ValueError(f"bonded={self.bonded!r} must be 'auto', 'plugin' or 'native'")
        if self.integrator not in ("auto", "plugin", "native"):
            raise ValueError(f"integrator={self.integrator!r} must be 'auto', 'plugin' or 'native'")
        if self.integrator == "plugin" and self.bonds == "constraints":
            raise ValueError("integrator='plugin' cannot hold constraints (bonds='constraints'); "
                             "use integrator='native' or 'auto'")
        for name, value, native in (("bonded", self.bonded, "native"), ("lj", self.lj, "nonbonded"),
                                    ("integrator", self.integrator, "native")):
            if value == "plugin":
                if not plugin.supports(kernel_platform(self.platform)):
                    raise ValueError(f"{name}='plugin' runs on {' and '.join(plugin.PLATFORMS)} only, not "
                                     f"platform={self.platform!r}; use {name}='{native}' or 'auto'")
                plugin.load()  # raises PluginUnavailable with the compiler's message

    def _resolve(self, value: str, fallback: str) -> str:
        """``value``, or for "auto": "plugin" where riceomm's plugin serves this platform, else ``fallback``."""
        if value != "auto":
            return value
        return "plugin" if plugin.usable(kernel_platform(self.platform)) else fallback

    def bonded_kernel(self) -> str:
        """The bonded kernel this run uses: "plugin" or "native" ("auto" resolved)."""
        return self._resolve(self.bonded, "native")

    def integrator_kernel(self) -> str:
        """The integrator this run uses: "plugin" or "native" ("auto" resolved; constraints: native)."""
        if self.integrator == "auto" and self.bonds == "constraints":
            return "native"
        return self._resolve(self.integrator, "native")

    def lj_kernel(self) -> str:
        """The LJ kernel this run uses: "plugin", "nonbonded" or "custom" ("auto" resolved)."""
        return self._resolve(self.lj, "nonbonded")

    def to_dict(self):
        d = asdict(self)
        if d["lj"] in ("auto", "nonbonded"):  # the defaults are left out: run.json and packing keys as before
            del d["lj"]                      # (these kernels give identical forces and energies)
        for key in ("bonded", "integrator"):  # likewise: "auto" picks kernels of identical physics
            if d[key] == "auto":
                del d[key]
        return d

    def physics_dict(self) -> dict:
        """The settings that change a result (not where it runs: platform, threads)."""
        return {k: v for k, v in self.to_dict().items() if k not in ("platform", "threads")}


def make_integrator(settings: EngineSettings, friction: float, seed: int) -> openmm.Integrator:
    """The Langevin integrator of ``settings`` (friction [1/tau]): OpenMM's LangevinMiddleIntegrator
    or riceomm's GrainLangevinIntegrator (the same step, threaded random numbers)."""
    T, gamma, dt = units.temperature(settings.temperature), units.friction(friction), units.time(settings.dt)
    if settings.integrator_kernel() == "plugin":
        return plugin.grain_langevin_integrator(T, gamma, dt, int(seed) % 2**31, settings.constraint_tolerance)
    integrator = openmm.LangevinMiddleIntegrator(T, gamma, dt)
    integrator.setRandomNumberSeed(int(seed) % 2**31)
    integrator.setConstraintTolerance(settings.constraint_tolerance)
    return integrator


def make_simulation(assembly: GrainAssembly, effects, settings: EngineSettings, seed: int,
                    friction: float | None = None, apparatus=(), velocities=None) -> app.Simulation:
    """A Simulation of the assembly with Langevin NVT dynamics, positions and a seeded RNG set.

    ``effects``: the model's effects (``Model.effects()``); the updaters of stateful effects are
    attached as the Simulation's first reporters (keep them when setting others). ``apparatus``:
    OpenMM forces of a test (plates, tethers, walls) added on top of the model. ``velocities``
    [sigma/tau] (n, 3) continue a state; else they are drawn at the set temperature. Stateful
    effects build their forces from their current state."""
    system = build_system(assembly, effects, bonds=settings.bonds, bond_k=settings.bond_k, lj=settings.lj_kernel(),
                          bonded=settings.bonded_kernel())
    for force in apparatus:
        system.addForce(force)
    gamma = settings.friction if friction is None else friction
    integrator = make_integrator(settings, gamma, seed)
    if any(f.getForceGroup() == ENERGY_ONLY_GROUP for f in system.getForces()):
        integrator.setIntegrationForceGroups(set(INTEGRATION_GROUPS))  # energy-only terms (fast_lj) are not integrated
    platform, props = get_platform(settings.platform, settings.threads, system)
    sim = app.Simulation(build_topology(assembly), system, integrator, platform, props)
    sim.context.setPositions(assembly.positions)
    if velocities is not None:
        sim.context.setVelocities(velocities)
    elif settings.temperature > 0:
        sim.context.setVelocitiesToTemperature(units.temperature(settings.temperature), int(seed) % 2**31)
    sim.updaters = [u for e in effects for u in e.updaters(sim, assembly)]
    coupling = [f for f in system.getForces() if f.getName() == CONSTRAINT_COUPLING]
    if system.getNumConstraints() and coupling:
        # OpenMM cuts the inverse of CCMA's matrix at 0.02 on Reference/CPU, at 0.1 on CUDA/OpenCL
        cut = 0.02 if platform.getName() in ("Reference", "CPU") else 0.1
        sim.updaters.append(ConstraintCouplingRefresh(coupling[0], assembly, settings.constraint_tolerance,
                                                      element_cutoff=cut))
    sim.reporters.extend(sim.updaters)
    return sim


#: Steps between checks of :class:`ConstraintCouplingRefresh`.
COUPLING_CHECK_INTERVAL = 10
#: CCMA contraction rate above which :class:`ConstraintCouplingRefresh` rebuilds the coupling matrix
#: (1: the solver diverges; about 0.2 right after a rebuild, from OpenMM's 0.02 cut of the inverse).
COUPLING_MAX_RATE = 0.5


class ConstraintCouplingRefresh:
    """Keeps OpenMM's constraint solver converging while rigid-bonded grains deform.

    OpenMM's CCMA (ReferenceCCMAAlgorithm, on every platform) takes its coupling matrix M, once per Context, from
    the angles of the zero-stiffness ``ConstraintCoupling`` HarmonicAngleForce
    (``riceomm.model.assembly.constraint_coupling_force``): M = 1 on the diagonal, 0.5 cos(theta) for
    two bonds meeting at a bead at angle theta; it keeps M^-1 (elements below ``element_cutoff`` dropped:
    0.02 on Reference and CPU, 0.1 on CUDA and OpenCL) and
    iterates the residual r <- (1 - N M^-1) r, N the same matrix at the current angles, at most 150
    times, without an error when it does not converge. Before each stretch of at most ``interval``
    steps (in ``describeNextReport``, so also right after a checkpoint is loaded) this updater
    estimates the spectral radius of 1 - N M^-1 of every grain (power iteration, :meth:`rate`); above
    ``max_rate``, or when a bond length is off by more than ``100 x tolerance`` (relative), it sets the
    force's angles to the current ones and rebuilds the solver
    (``Context.reinitialize(preserveState=True)``: positions, velocities, box, parameters, step, time
    and the random-number state carry over). The force has no energy and the hardness keeps its
    reference angles: the physics is that of the rigid bonds, only the solver's convergence changes.
    ``refreshes`` counts the rebuilds, ``last_rate`` is the latest estimate. A rebuild costs a new
    Context (OpenMM inverts M column by column): 0.1 s for one grain, 2-4 s for 8, about 30 s for 24
    on 2 cores; a check (every ``interval`` steps) about 5 ms for 8 grains. Quick Simulation 1, 8
    grains: 28 rebuilds at K = 10, 10 at K = 100 (benchmarks/constraints_soft.py).
    """

    def __init__(self, force: openmm.HarmonicAngleForce, assembly: GrainAssembly, tolerance: float = 1e-6,
                 interval: int = COUPLING_CHECK_INTERVAL, max_rate: float = COUPLING_MAX_RATE,
                 element_cutoff: float = 0.02):
        self.force, self.interval, self.max_rate = force, int(interval), float(max_rate)
        self.element_cutoff = float(element_cutoff)
        self.max_violation = 100.0 * float(tolerance)
        grain = assembly.grain
        self.n_grains, self.n_c = assembly.n_grains, len(grain.bonds)
        index = {tuple(sorted(map(int, b))): n for n, b in enumerate(grain.bonds)}
        ang = grain.angles
        # the two constraints of each angle of the template grain (CCMA's matrix element)
        self.c1 = np.array([index[tuple(sorted((int(i), int(j))))] for i, j, _ in ang], dtype=int)
        self.c2 = np.array([index[tuple(sorted((int(j), int(k))))] for _, j, k in ang], dtype=int)
        self.triplets, _ = assembly.angle_table()
        self.bonds, self.length = assembly.bonds(), grain.spec.bond_length
        if force.getNumAngles() != len(self.triplets):
            raise ValueError(f"{CONSTRAINT_COUPLING} holds {force.getNumAngles()} angles, the assembly "
                             f"{len(self.triplets)}")
        self.theta = np.array([force.getAngleParameters(n)[3].value_in_unit(openmm.unit.radian)
                               for n in range(force.getNumAngles())], dtype=float)
        self._vector = np.random.default_rng(12345).normal(size=(self.n_grains, self.n_c))
        self._set_inverse()
        self.refreshes, self.last_rate = 0, float("nan")

    def _matrix(self, theta) -> np.ndarray:
        """CCMA's coupling matrix of every grain at the angles ``theta`` [rad], shape (grains, n_c, n_c)."""
        m = np.zeros((self.n_grains, self.n_c, self.n_c))
        g = np.arange(self.n_grains)[:, None]
        half_cos = 0.5 * np.cos(np.asarray(theta).reshape(self.n_grains, -1))
        m[g, self.c1, self.c2] = half_cos
        m[g, self.c2, self.c1] = half_cos
        m[:, np.arange(self.n_c), np.arange(self.n_c)] = 1.0
        return m

    def _set_inverse(self) -> None:
        inv = np.linalg.inv(self._matrix(self.theta))
        inv[np.abs(inv) <= self.element_cutoff] = 0.0  # OpenMM's ReferenceCCMAAlgorithm elementCutoff
        g, i, j = np.nonzero(inv)
        n = self.n_grains * self.n_c
        self._inverse = sparse.csr_matrix((inv[g, i, j], (g * self.n_c + i, g * self.n_c + j)), shape=(n, n))

    def _sparse_matrix(self, theta):
        """:meth:`_matrix` of all grains as one sparse block-diagonal matrix."""
        g = (np.arange(self.n_grains) * self.n_c)[:, None]
        rows, cols = (self.c1[None] + g).ravel(), (self.c2[None] + g).ravel()
        half_cos = 0.5 * np.cos(np.asarray(theta, dtype=float))
        n = self.n_grains * self.n_c
        diag = np.arange(n)
        return sparse.csr_matrix((np.concatenate([half_cos, half_cos, np.ones(n)]),
                                  (np.concatenate([rows, cols, diag]), np.concatenate([cols, rows, diag]))),
                                 shape=(n, n))

    def rate(self, theta, iterations: int = 16) -> float:
        """Estimated CCMA contraction rate (largest spectral radius over the grains of 1 - N M^-1) at the
        angles ``theta`` [rad], by power iteration continued from the previous estimate's vector."""
        a_now = self._sparse_matrix(theta)
        v = self._vector.ravel()
        growth = np.ones(self.n_grains)
        for _ in range(iterations):
            v = (v - a_now @ (self._inverse @ v)).reshape(self.n_grains, self.n_c)
            norm = np.linalg.norm(v, axis=1)
            growth *= norm ** (1.0 / iterations)
            v = (v / np.where(norm > 0, norm, 1.0)[:, None]).ravel()
        self._vector = v.reshape(self.n_grains, self.n_c)
        return float(growth.max())

    def describeNextReport(self, simulation):
        self.check(simulation.context)
        return {"steps": self.interval - simulation.currentStep % self.interval, "periodic": False,
                "include": []}

    def report(self, simulation, state):
        pass  # the check runs before the next stretch of steps (describeNextReport)

    def check(self, context) -> bool:
        """Rebuild the solver's coupling matrix if it converges too slowly (or no longer); True if it did."""
        st = context.getState(getPositions=True)
        pos = st.getPositions(asNumpy=True).value_in_unit(units.LENGTH)
        box = np.diag(st.getPeriodicBoxVectors(asNumpy=True).value_in_unit(units.LENGTH))
        if not np.all(np.isfinite(pos)):
            return False
        theta = bond_angles(pos, self.triplets, box)
        d = pos[self.bonds[:, 0]] - pos[self.bonds[:, 1]]
        d -= box * np.round(d / box)
        violation = np.abs(np.sqrt((d * d).sum(1)) / self.length - 1.0).max()
        self.last_rate = self.rate(theta)
        if self.last_rate <= self.max_rate and violation <= self.max_violation:
            return False
        for n, ((i, j, k), t) in enumerate(zip(self.triplets, theta)):
            self.force.setAngleParameters(n, int(i), int(j), int(k), float(t), 0.0)
        context.reinitialize(preserveState=True)
        self.theta = theta
        self._set_inverse()
        self.refreshes += 1
        return True


def read_state(context, velocities=False, energy=False):
    """Positions [sigma] (n,3), box edges [sigma] (3,), and optionally velocities [sigma/tau] and energy [epsilon]."""
    st = context.getState(getPositions=True, getVelocities=velocities, getEnergy=energy)
    out = {"positions": st.getPositions(asNumpy=True).value_in_unit(units.LENGTH),
           "box": np.diag(st.getPeriodicBoxVectors(asNumpy=True).value_in_unit(units.LENGTH)).copy()}
    if velocities:
        out["velocities"] = st.getVelocities(asNumpy=True).value_in_unit(units.LENGTH / units.TIME)
    if energy:
        out["potential"] = st.getPotentialEnergy().value_in_unit(units.ENERGY)
        out["kinetic"] = st.getKineticEnergy().value_in_unit(units.ENERGY)
    return out
