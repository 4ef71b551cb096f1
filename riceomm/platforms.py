"""OpenMM platform selection with clear errors."""

from __future__ import annotations

import os

import openmm

from .kernels import plugin

PLATFORM_NAMES = ("Reference", "CPU", "CUDA", "OpenCL")
#: The names a user may give: a platform, or "auto" (:func:`choose_platform`).
PLATFORM_CHOICES = ("auto",) + PLATFORM_NAMES
#: The command lines' help for --platform.
PLATFORM_HELP = ("OpenMM platform (default auto: Reference unless a force has a CPU kernel of its own or bonds are "
                 "constraints, else CPU)")
#: Every platform :func:`get_platform` gave in this process, in order (a task's record of where it ran).
CHOSEN: list[str] = []


def available_platforms() -> list[str]:
    return [openmm.Platform.getPlatform(i).getName() for i in range(openmm.Platform.getNumPlatforms())]


def is_riceomm_force(force) -> bool:
    """A force of riceomm's C++ plugin (GrainBondedForce, GrainPairForce): OpenMM gives a plugin's
    deserialized force no Python class of its own, only ``openmm.Force``."""
    return type(force) is openmm.Force


#: OpenMM forces the CPU platform computes with kernels of its own, threaded and vectorised (pair
#: lists); every other OpenMM force (external, bond, angle, torsion, compound, centroid forces) runs on
#: the Reference platform's code on both platforms (the CPU platform inherits those kernels).
CPU_KERNEL_FORCES = ("NonbondedForce", "CustomNonbondedForce", "CustomManyParticleForce", "CustomGBForce",
                     "GBSAOBCForce", "GayBerneForce")


def choose_platform(name: str, system=None) -> str:
    """The platform a Context of ``system`` runs on: ``name``, or for "auto" Reference where nothing is
    constrained and no force is one that the CPU platform computes with its own kernels
    (:data:`CPU_KERNEL_FORCES`), else CPU. Reference skips the CPU platform's per-step bookkeeping, most
    of a small system's step; the forces the CPU platform does not override are the same code on both
    (``benchmarks/platform_step_rate.py``, ``benchmarks/platform_with_forces.py``: a test's apparatus
    and the effects on bond, angle and external forces 1.2-1.8 times faster on Reference at one thread;
    an effect on a CustomNonbondedForce 7-35 times slower there)."""
    if name != "auto":
        return name
    if system is not None and system.getNumConstraints() == 0 and system.getNumForces() > 0 and \
            any(is_riceomm_force(f) for f in system.getForces()) and plugin.usable("Reference") and \
            not any(type(f).__name__ in CPU_KERNEL_FORCES for f in system.getForces()):
        return "Reference"
    return "CPU"


def kernel_platform(name: str) -> str:
    """The platform riceomm's kernel choice is made for: ``name``, "CPU" for "auto" (which runs the
    kernels on Reference or CPU, both served alike)."""
    return "CPU" if name == "auto" else name


def check_platform_name(name: str) -> None:
    """Raise a ValueError naming ``name`` unless it is "auto" or a platform of this machine."""
    if name not in PLATFORM_CHOICES:
        raise ValueError(f"platform={name!r} is unknown; choose one of {', '.join(PLATFORM_CHOICES)}")
    if name != "auto" and name not in available_platforms():
        raise ValueError(f"platform={name!r} is not available on this machine "
                         f"(available: {', '.join(available_platforms())}); for CUDA install openmm-cuda-12")


def get_platform(name: str, threads: int | None = None, system=None):
    """Return ``(platform, properties)`` for a platform name (Reference, CPU, CUDA, OpenCL, or "auto":
    :func:`choose_platform` for ``system``); ``threads`` (None: one per core) sets the CPU platform's
    threads and riceomm's kernels' on both."""
    check_platform_name(name)
    name = choose_platform(name, system)
    CHOSEN.append(name)
    props = {}
    # riceomm's kernels: one count per process, the same on both platforms (Reference has no thread
    # property), so a Reference and a CPU Context of one process do not reset each other's
    kernel_threads = threads
    if name == "CPU":
        n = threads or int(os.environ.get("OPENMM_CPU_THREADS", 0)) or os.cpu_count() or 1
        if system is not None and any(is_riceomm_force(f) for f in system.getForces()):
            # riceomm's kernels carry the model on their own n threads with sums that do not depend
            # on n; OpenMM's own kernels beside them (an effect's custom forces) run on one thread,
            # so their sums, and the run, do not depend on n either
            kernel_threads, n = n, 1
        props["Threads"] = str(n)
        props["DeterministicForces"] = "true"  # NonbondedForce sums in a fixed order (riceomm's kernels always do)
    plugin.set_threads(kernel_threads)
    if name in ("CUDA", "OpenCL"):
        props["Precision"] = "mixed"
    return openmm.Platform.getPlatformByName(name), props


def make_context(system, integrator, platform: str = "auto", threads: int | None = None):
    plat, props = get_platform(platform, threads, system)
    return openmm.Context(system, integrator, plat, props)
