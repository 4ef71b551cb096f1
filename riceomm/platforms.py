"""OpenMM platform selection with clear errors."""

from __future__ import annotations

import os

import openmm

from .kernels import plugin

PLATFORM_NAMES = ("Reference", "CPU", "CUDA", "OpenCL")


def available_platforms() -> list[str]:
    return [openmm.Platform.getPlatform(i).getName() for i in range(openmm.Platform.getNumPlatforms())]


def get_platform(name: str, threads: int | None = None):
    """Return ``(platform, properties)`` for a platform name (Reference, CPU, CUDA, OpenCL); ``threads``
    (None: one per core) sets the CPU platform's threads and riceomm's kernels' on Reference."""
    if name not in PLATFORM_NAMES:
        raise ValueError(f"platform={name!r} is unknown; choose one of {', '.join(PLATFORM_NAMES)}")
    if name not in available_platforms():
        raise ValueError(f"platform={name!r} is not available on this machine "
                         f"(available: {', '.join(available_platforms())}); for CUDA install openmm-cuda-12")
    props = {}
    # riceomm's own kernels: ``threads`` on Reference (which has no thread property), the platform's
    # own setting on CPU
    plugin.set_threads(threads if name == "Reference" else 0)
    if name == "CPU":
        n = threads or int(os.environ.get("OPENMM_CPU_THREADS", 0)) or os.cpu_count() or 1
        props["Threads"] = str(n)
        props["DeterministicForces"] = "true"  # NonbondedForce sums in a fixed order (riceomm's kernels always do)
    if name in ("CUDA", "OpenCL"):
        props["Precision"] = "mixed"
    return openmm.Platform.getPlatformByName(name), props


def make_context(system, integrator, platform: str = "CPU", threads: int | None = None):
    plat, props = get_platform(platform, threads)
    return openmm.Context(system, integrator, plat, props)
