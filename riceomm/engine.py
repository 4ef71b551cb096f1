"""Simulation set-up: Langevin NVT integrator, platform, Simulation object."""

from __future__ import annotations

from dataclasses import dataclass, asdict

import numpy as np
import openmm
from openmm import app

from . import units
from .effects.base import check_number
from .effects.fast_lj import ENERGY_ONLY_GROUP, INTEGRATION_GROUPS
from .kernels import plugin
from .model.assembly import GrainAssembly, build_system, build_topology
from .platforms import check_platform_name, get_platform, kernel_platform


class SimulationBlewUpError(RuntimeError):
    """Energies or positions became NaN/inf during a run."""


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
        "auto" (default): Reference where every force of the run's System is riceomm's C++ kernel
        and nothing is constrained (the default model: faster per step, the same run bit for bit),
        else CPU (effects on OpenMM custom forces, apparatus, constraints); or Reference, CPU, CUDA,
        OpenCL. A run records the platform it used.
    threads : int or None
        CPU threads (None: all cores).
    bonds : str
        "harmonic" (default): stiff harmonic bonds of stiffness ``bond_k``, bond-length
        fluctuation sqrt(kT/k) = 0.002 sigma; or "constraints": rigid bonds held by OpenMM's
        constraint solver (the design card's representation, kept as the reference). The
        constrained model blows up (NaN) when soft grains (K = 10) are compressed - at every
        rate, time step, friction and platform tried - and is 5x slower; see README.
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
        if self.bonds not in ("harmonic", "constraints"):
            raise ValueError(f"bonds={self.bonds!r} must be 'harmonic' or 'constraints'")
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
    sim.reporters.extend(sim.updaters)
    return sim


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
