"""Build (once, cached) and load riceomm's C++ plugin; create its forces from Python.

Two forces and an integrator: ``GrainBondedForce`` (``grain_bonded.cpp``: stiff bonds, angles,
GrainCore), ``GrainPairForce`` (``grain_pairs.cpp``: the LJ adhesion over a Verlet list without the
excluded intra-grain pairs; its "history" and "bridge" kinds the inter-grain pair terms of
LoadHistoryAdhesion and CapillaryBridge with a per-bead state set live, :func:`set_pair_state`; its
stateless "soft" kind SoftSurfaceLayer's shell repulsion) and ``GrainLangevinIntegrator`` (``grain_langevin.cpp``: OpenMM's
LangevinMiddle step, threaded, counter-based random numbers). The plugin is compiled against the headers and ``libOpenMM.so`` of the
installed ``openmm`` wheel with the system C++ compiler (``$CXX``, else ``c++``/``g++``) on first use
(about 3 s), and cached under ``$RICEOMM_KERNEL_CACHE`` (default ``~/.cache/riceomm/kernels``) by a
hash of the source, the OpenMM version, the compiler, the flags (``$RICEOMM_KERNEL_FLAGS``, default
:data:`DEFAULT_FLAGS`) and the CPU. Without a compiler :func:`available` is False and
the engine keeps OpenMM's own forces (``bonded="native"``, ``lj="nonbonded"``).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import openmm

#: The plugin's sources, compiled into one library (grain_bonded.cpp registers everything).
SOURCES = tuple(Path(__file__).with_name(f) for f in ("grain_bonded.cpp", "grain_pairs.cpp", "grain_langevin.cpp"))
#: Headers the sources include (part of the cache key).
HEADERS = (Path(__file__).with_name("threads.h"),)
TYPE_NAME = "RiceommGrainBondedForce"
PAIR_TYPE_NAME = "RiceommGrainPairForce"
PLATFORMS = ("Reference", "CPU")

#: -march=native: the cached build is keyed by this machine's CPU (``_cpu_id``). -fno-math-errno
#: lets sqrt inline; no fast-math (results stay IEEE, NaN from a blown-up run propagate).
DEFAULT_FLAGS = "-O3 -march=native -fno-math-errno"

_state: dict = {}


def _cpu_id() -> bytes:
    """Model name and flags of this CPU (the build uses -march=native)."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        import platform
        return platform.processor().encode() + platform.machine().encode()
    keep = [ln for ln in lines if ln.startswith(("model name", "flags"))][:2]
    return "\n".join(keep).encode()


class PluginUnavailable(RuntimeError):
    """The C++ kernel could not be built or loaded (reason in the message)."""


def _openmm_dirs() -> tuple[Path, Path]:
    root = Path(openmm.__file__).resolve().parent.parent / "OpenMM.libs"
    inc, lib = root / "include", root / "lib"
    if not (inc / "openmm" / "Force.h").exists() or not (lib / "libOpenMM.so").exists():
        raise PluginUnavailable(f"OpenMM headers/library not found under {root} (need the PyPI openmm wheel)")
    return inc, lib


def _compiler() -> str:
    for cand in (os.environ.get("CXX"), "c++", "g++", "clang++"):
        if cand and shutil.which(cand):
            return shutil.which(cand)
    raise PluginUnavailable("no C++ compiler found ($CXX, c++, g++, clang++)")


def cache_dir() -> Path:
    return Path(os.environ.get("RICEOMM_KERNEL_CACHE", Path.home() / ".cache" / "riceomm" / "kernels"))


def build(force: bool = False) -> Path:
    """Compile the plugin if its cached build is missing; return the shared library's path."""
    inc, lib = _openmm_dirs()
    cxx = _compiler()
    version = subprocess.run([cxx, "--version"], capture_output=True, text=True).stdout.splitlines()[:1]
    flags = os.environ.get("RICEOMM_KERNEL_FLAGS", DEFAULT_FLAGS).split()
    key = hashlib.sha1(b"".join(src.read_bytes() for src in SOURCES + HEADERS) + openmm.__version__.encode() + str(lib).encode()
                       + "".join(version).encode() + " ".join(flags).encode() + _cpu_id()).hexdigest()[:16]
    out = cache_dir() / f"riceomm_grain_bonded-{key}.so"
    if out.exists() and not force:
        return out
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError:  # read-only home: build in the temporary directory instead
        out = Path(tempfile.gettempdir()) / "riceomm-kernels" / out.name
        if out.exists() and not force:
            return out
        out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
        tmp_so = Path(tmp) / out.name
        cmd = [cxx, *flags, "-std=c++17", "-fPIC", "-shared", f"-I{inc}", *map(str, SOURCES), f"-L{lib}", "-lOpenMM",
               f"-Wl,-rpath,{lib}", "-o", str(tmp_so)]
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            raise PluginUnavailable(f"compiling {', '.join(src.name for src in SOURCES)} failed ({' '.join(cmd)}):\n{r.stderr[-2000:]}")
        os.replace(tmp_so, out)  # atomic: concurrent builders never see half a library
    return out


def load() -> None:
    """Build if needed and register the kernel on the Reference and CPU platforms (idempotent)."""
    if _state.get("loaded"):
        return
    if "error" in _state:
        raise PluginUnavailable(_state["error"])
    try:
        path = build()
        libh = ctypes.CDLL(str(path), mode=ctypes.RTLD_GLOBAL)
        n = libh.riceomm_register()
    except (PluginUnavailable, OSError) as exc:
        _state["error"] = str(exc)
        raise PluginUnavailable(str(exc)) from None
    _state.update(loaded=True, path=str(path), platforms_registered=n, lib=libh)
    libh.riceomm_set_threads(ctypes.c_int(_state.get("threads", 0)))


def set_threads(n: int | None) -> None:
    """Threads of riceomm's kernels in this process (None or 0: the platform's pool, one per core on
    Reference, the Threads property on CPU); applied now if the plugin is loaded, else when it loads.
    The Reference platform has no thread setting of its own, so its Contexts get theirs here."""
    _state["threads"] = int(n or 0)
    if _state.get("loaded"):
        _state["lib"].riceomm_set_threads(ctypes.c_int(_state["threads"]))


def available() -> bool:
    """True when the plugin builds and loads on this machine."""
    try:
        load()
        return True
    except PluginUnavailable:
        return False


def unavailable_reason() -> str | None:
    """Why the plugin cannot be used here (None when it loads)."""
    return None if available() else _state.get("error")


def supports(platform: str) -> bool:
    return platform in PLATFORMS


def usable(platform: str) -> bool:
    """The plugin has a kernel for ``platform`` and builds and loads here."""
    return supports(platform) and available()


def grain_bonded_force(bonds=None, angles=None, cores=None, *, hardness_strength: float = 1.0,
                       core_strength: float = 1.0, group: int = 4, name: str = "GrainBonded",
                       hardness_name: str = "hardness_strength", core_name: str = "core_strength") -> openmm.Force:
    """A ``RiceommGrainBondedForce`` (an ``openmm.Force`` ready for ``System.addForce``).

    bonds : (nb, 4) rows (i, j, b [sigma], k [epsilon/sigma^2]), E = k/2 (r - b)^2
    angles : (na, 5) rows (i, j, k, theta0 [rad], K [epsilon/rad^2]), j the vertex,
        E = hardness_strength K/2 (theta - theta0)^2; or (na, 7) rows with L [epsilon/rad] and C
        [epsilon] too, E = hardness_strength [K/2 d^2 + L d + C], d = theta - theta0, whose L and C
        :func:`set_angle_linear` sets live
    cores : (nc, 4) rows (i, j, sigma_c [sigma], eps_c [epsilon]),
        E = core_strength 4 eps_c [(s/r)^12 - (s/r)^6 + 1/4] for r < 2^(1/6) s
    hardness_name, core_name : the Context parameters of the two strengths (each declared only where
        the force has angles, cores)
    """
    load()
    linear = angles is not None and np.ndim(angles) == 2 and np.shape(angles)[1] == 7  # even with no rows
    flag = ' linear="1"' if linear else ""
    parts = [f'<Force type="{TYPE_NAME}" version="1" forceGroup="{int(group)}" name="{name}" '
             f'hardness_strength="{float(hardness_strength)!r}" core_strength="{float(core_strength)!r}" '
             f'hardness_name="{hardness_name}" core_name="{core_name}"{flag}>']

    def rows(tag, item, arr, ints, keys):
        parts.append(f"<{tag}>")
        if arr is not None and len(arr):
            a = np.asarray(arr, dtype=float).reshape(len(arr), len(keys))
            # %d for indices, %r (repr: shortest exact round trip) for the float parameters
            fmt = f"<{item} " + " ".join(f'{k}="%d"' if c < ints else f'{k}="%r"'
                                         for c, k in enumerate(keys)) + "/>"
            cols = [a[:, c].astype(np.int64).tolist() if c < ints else a[:, c].tolist() for c in range(len(keys))]
            parts.extend(fmt % row for row in zip(*cols))
        parts.append(f"</{tag}>")

    rows("Bonds", "Bond", bonds, 2, ("i", "j", "b", "k"))
    rows("Angles", "Angle", angles, 3, ("i", "j", "k", "t0", "K", "L", "C") if linear else ("i", "j", "k", "t0", "K"))
    rows("Cores", "Core", cores, 2, ("i", "j", "s", "e"))
    parts.append("</Force>")
    return openmm.XmlSerializer._deserializeForce("\n".join(parts))


#: Verlet-list margin of GrainPairForce [sigma]. Measured on the 27-grain paper packing (2 cores,
#: with box rescale): 0.05 / 0.1 / 0.15 / 0.2 -> 672 / 704 / 690 / 690 steps/s, 18.7 / 11.7 / 5.0 / 2.7
#: list builds per 1000 steps. Above ~0.15 the list takes in the grains' own pairs at sqrt(7) sigma
#: (the FCC shell just beyond the 2.5 sigma exclusion radius): 23.6k -> 38.8k pairs.
DEFAULT_SKIN = 0.1


def grain_pair_force(n_particles: int, exclusions, *, epsilon: float, sigma: float, cutoff: float,
                     strength: float = 1.0, skin: float = DEFAULT_SKIN, group: int = 2, name: str = "GrainPairs",
                     strength_name: str = "adhesion_strength", epsilon_name: str = "adhesion_epsilon") -> openmm.Force:
    """A ``RiceommGrainPairForce``: cut-and-shifted LJ between all non-excluded pairs, periodic.

    E = strength 4 epsilon [(sigma/r)^12 - (sigma/r)^6 - (sigma/rc)^12 + (sigma/rc)^6] for r < rc
    [epsilon], with ``strength`` and ``epsilon`` live Context parameters named ``strength_name`` and
    ``epsilon_name`` (those of ``LJAdhesion``'s CustomNonbondedForce). exclusions: (n, 2) bead
    indices. skin [sigma]: Verlet-list margin (cost only; forces do not depend on it).
    """
    load()
    ex = _exclusions_text(exclusions, n_particles)
    if not skin >= 0:
        raise ValueError(f"skin={skin!r} must be >= 0 [sigma]")
    xml = (f'<Force type="{PAIR_TYPE_NAME}" version="1" forceGroup="{int(group)}" name="{name}" '
           f'numParticles="{int(n_particles)}" epsilon="{float(epsilon)!r}" sigma="{float(sigma)!r}" '
           f'cutoff="{float(cutoff)!r}" strength="{float(strength)!r}" skin="{float(skin)!r}" '
           f'strengthName="{strength_name}" epsilonName="{epsilon_name}" '
           f'exclusions="{ex}"/>')
    return openmm.XmlSerializer._deserializeForce(xml)


def _exclusions_text(exclusions, n_particles: int) -> str:
    """``exclusions`` (n, 2) bead indices as the force's XML attribute, checked against ``n_particles``."""
    ex = np.asarray(exclusions, dtype=np.int64).reshape(-1, 2) if len(exclusions) else np.zeros((0, 2), np.int64)
    if len(ex) and (ex.min() < 0 or ex.max() >= n_particles):
        raise ValueError(f"exclusions index beads outside 0..{n_particles - 1}")
    return " ".join(map(str, ex.ravel().tolist()))


#: The state-pair kinds of GrainPairForce (``grain_pairs.cpp``): the pair term of a bead-state effect.
STATE_PAIR_KINDS = {"history": 1, "bridge": 2}


def grain_state_pair_force(kind: str, n_particles: int, exclusions, grain, state, *, k: float, r0: float,
                           cutoff: float, lb: float = 1.0, strength: float = 1.0, strength_name: str,
                           skin: float = DEFAULT_SKIN, group: int = 2, name: str = "GrainStatePairs") -> openmm.Force:
    """A ``RiceommGrainPairForce`` of kind ``history`` or ``bridge``: a bead-state cohesion between beads
    of different grains (``grain``: (n,) grain index; any image of a bead's own grain is left out),
    ``state`` (n,) per bead, set live with :func:`set_pair_state`, ``strength`` the Context parameter
    ``strength_name``; ``exclusions`` (n, 2) as :func:`grain_pair_force`'s.

    history: E = -strength k (h_i + h_j)/2 w(r) [epsilon], w = 1 for r <= r0 [sigma],
        (1 - x^2)^2 with x = (r - r0)/(cutoff - r0) below ``cutoff`` [sigma]; k [epsilon/sigma].
    bridge: E = -strength k wet_i wet_j [lb (G(S_c) - G(S)) + (r0 - r)_+], S = (r - r0)_+/lb,
        S_c = (cutoff - r0)/lb, G Willett's antiderivative (``riceomm.effects.capillary``); k [epsilon/sigma],
        lb [sigma].
    """
    if kind not in STATE_PAIR_KINDS:
        raise ValueError(f"kind={kind!r}; choose one of {', '.join(STATE_PAIR_KINDS)}")
    state = np.asarray(state, dtype=float).ravel()
    if len(np.ravel(grain)) != n_particles or len(state) != n_particles:
        raise ValueError(f"grain ({len(np.ravel(grain))}) and state ({len(state)}) need one value per particle "
                         f"({n_particles})")
    if not 0 < r0 < cutoff or not lb > 0:
        raise ValueError(f"need 0 < r0 ({r0!r}) < cutoff ({cutoff!r}) [sigma] and lb ({lb!r}) > 0 [sigma]")
    return _inter_grain_pair_force(STATE_PAIR_KINDS[kind], n_particles, exclusions, grain, state, k=k, r0=r0, lb=lb,
                                   cutoff=cutoff, strength=strength, strength_name=strength_name, skin=skin,
                                   group=group, name=name)


#: The stateless inter-grain kind of GrainPairForce: SoftSurfaceLayer's shell repulsion.
SOFT_PAIR_KIND = 3


def grain_soft_pair_force(n_particles: int, exclusions, grain, *, k: float, cutoff: float, strength: float = 1.0,
                          strength_name: str, skin: float = DEFAULT_SKIN, group: int = 2,
                          name: str = "GrainSoftPairs") -> openmm.Force:
    """A ``RiceommGrainPairForce`` of kind ``soft``: E = strength k (1 - r/cutoff)^2 [epsilon] for r <
    ``cutoff`` [sigma] between beads of different grains (``grain``: (n,) grain index; any image of a
    bead's own grain is left out), k [epsilon]; ``strength`` the Context parameter ``strength_name``;
    ``exclusions`` (n, 2) as :func:`grain_pair_force`'s. No state."""
    if not cutoff > 0:
        raise ValueError(f"cutoff={cutoff!r} must be > 0 [sigma]")
    return _inter_grain_pair_force(SOFT_PAIR_KIND, n_particles, exclusions, grain, [], k=k, r0=0.0, lb=1.0,
                                   cutoff=cutoff, strength=strength, strength_name=strength_name, skin=skin,
                                   group=group, name=name)


def _inter_grain_pair_force(kind: int, n_particles: int, exclusions, grain, state, *, k, r0, lb, cutoff, strength,
                            strength_name, skin, group, name) -> openmm.Force:
    """The version-2 ``RiceommGrainPairForce`` of kind number ``kind`` (the serialised form)."""
    load()
    grain = np.asarray(grain, dtype=np.int64).ravel()
    if len(grain) != n_particles:
        raise ValueError(f"grain ({len(grain)}) needs one value per particle ({n_particles})")
    ex = _exclusions_text(exclusions, n_particles)
    xml = (f'<Force type="{PAIR_TYPE_NAME}" version="2" kind="{int(kind)}" forceGroup="{int(group)}" '
           f'name="{name}" numParticles="{int(n_particles)}" epsilon="0" sigma="1" cutoff="{float(cutoff)!r}" '
           f'strength="{float(strength)!r}" skin="{float(skin)!r}" strengthName="{strength_name}" epsilonName="" '
           f'k="{float(k)!r}" r0="{float(r0)!r}" lb="{float(lb)!r}" '
           f'grain="{" ".join(map(str, grain.tolist()))}" state="{" ".join(map(repr, np.ravel(state).tolist()))}" '
           f'exclusions="{ex}"/>')
    return openmm.XmlSerializer._deserializeForce(xml)


def _call_on(name: str, force: openmm.Force, *args) -> int:
    """The plugin's C function ``name`` called on the C++ object of ``force`` (its SWIG pointer) and
    ``args``: contiguous arrays (passed as pointers to their data) and ints; its int result."""
    load()
    fn = getattr(_state["lib"], name)
    fn.restype = ctypes.c_int
    fn.argtypes = [ctypes.c_void_p] + [ctypes.c_void_p if isinstance(a, np.ndarray) else ctypes.c_int for a in args]
    return fn(int(force.this), *[a.ctypes.data if isinstance(a, np.ndarray) else int(a) for a in args])


def set_pair_state(force: openmm.Force, values) -> None:
    """Give a history or bridge ``RiceommGrainPairForce`` its per-bead state ``values`` (n,); the
    Contexts of its System read it at their next force evaluation."""
    v = np.ascontiguousarray(values, dtype=np.float64).ravel()
    if _call_on("riceomm_pair_force_set_state", force, v, len(v)) != 0:
        raise ValueError(f"set_pair_state: {force.getName()!r} is no history or bridge GrainPairForce of {len(v)} particles")


def set_external_parameters(force: openmm.CustomExternalForce, rows, values) -> None:
    """Set the per-particle parameters of rows ``rows`` (n,) of a ``CustomExternalForce`` to ``values``
    (n, its number of per-particle parameters), as ``setParticleParameters`` row by row (the particle
    kept) but in one call; push them with ``updateParametersInContext`` as usual."""
    if not isinstance(force, openmm.CustomExternalForce):
        raise ValueError(f"set_external_parameters: {type(force).__name__} is no CustomExternalForce")
    r = np.ascontiguousarray(rows, dtype=np.int32).ravel()
    v = np.ascontiguousarray(values, dtype=np.float64)
    npar = force.getNumPerParticleParameters()
    if v.shape != (len(r), npar):
        raise ValueError(f"set_external_parameters: values of shape {v.shape}, expected ({len(r)}, {npar})")
    if not len(r):
        return
    if _call_on("riceomm_external_force_set_parameters", force, r, v, len(r), npar) != 0:
        raise ValueError(f"set_external_parameters: rows {r.min()}..{r.max()} outside the "
                         f"{force.getNumParticles()} particles of {force.getName()!r}")


def set_angle_linear(force: openmm.Force, rows, L, C) -> None:
    """Set the linear terms ``L`` [epsilon/rad] and ``C`` [epsilon] (n,) of angle rows ``rows`` (n,) of a
    ``RiceommGrainBondedForce`` built with them (7-column angle rows); the Contexts of its System use
    them at their next force evaluation."""
    r = np.ascontiguousarray(rows, dtype=np.int32).ravel()
    a = np.ascontiguousarray(L, dtype=np.float64).ravel()
    c = np.ascontiguousarray(C, dtype=np.float64).ravel()
    if not len(r) == len(a) == len(c):
        raise ValueError(f"set_angle_linear: {len(r)} rows but {len(a)} L and {len(c)} C")
    if not len(r):
        return
    if _call_on("riceomm_bonded_force_set_angle_linear", force, r, a, c, len(r)) != 0:
        raise ValueError(f"set_angle_linear: {force.getName()!r} is no GrainBondedForce with linear angle terms "
                         f"and rows {r.min()}..{r.max()}")


def handles_small_boxes(system: openmm.System) -> bool:
    """True when every periodic force of ``system`` is a ``RiceommGrainPairForce``, whose Verlet list
    holds image shifts: such a System runs in a box down to one cut-off per edge (OpenMM's own
    periodic forces need two)."""
    for f in system.getForces():
        if not f.usesPeriodicBoundaryConditions():
            continue
        if type(f) is not openmm.Force:  # an OpenMM force (plugin forces come back as the base class)
            return False
        if not _call_on("riceomm_is_grain_pair_force", f):  # the C++ object's dynamic type
            return False
    return True


def _counter(name: str) -> int:
    load()
    fn = getattr(_state["lib"], name)
    fn.restype = ctypes.c_longlong
    return int(fn())


def pair_list_builds() -> int:
    """Verlet-list builds of every GrainPairForce in this process so far (for benchmarks)."""
    return _counter("riceomm_pair_list_builds")


def pair_list_size() -> int:
    """Pairs in the Verlet list built last by any GrainPairForce in this process (for benchmarks)."""
    return _counter("riceomm_pair_list_size")


def grain_langevin_integrator(temperature_k: float, friction_per_ps: float, step_size_ps: float, seed: int,
                              constraint_tolerance: float = 1e-5) -> openmm.Integrator:
    """A ``RiceommGrainLangevinIntegrator`` (an ``openmm.Integrator``), OpenMM units like
    ``LangevinMiddleIntegrator``: temperature [K], friction [1/ps], step [ps]; ``seed`` keys the
    counter-based random stream (the same seed gives the same run whatever the thread count).
    Systems without constraints, Reference and CPU platforms."""
    load()
    from openmm import unit
    # Quantities are converted to these units; plain numbers are taken as already in them
    temperature_k, friction_per_ps, step_size_ps = (
        float(v.value_in_unit(u)) if unit.is_quantity(v) else float(v)
        for v, u in ((temperature_k, unit.kelvin), (friction_per_ps, unit.picosecond**-1),
                     (step_size_ps, unit.picosecond)))
    for name, value, low_open in (("temperature_k", temperature_k, False), ("friction_per_ps", friction_per_ps, False),
                                  ("step_size_ps", step_size_ps, True)):
        if not (value > 0 if low_open else value >= 0) or not np.isfinite(value):
            raise ValueError(f"{name}={value!r} must be {'> 0' if low_open else '>= 0'}")
    xml = (f'<Integrator type="RiceommGrainLangevinIntegrator" version="1" stepSize="{float(step_size_ps)!r}" '
           f'constraintTolerance="{float(constraint_tolerance)!r}" integrationForceGroups="-1" '
           f'temperature="{float(temperature_k)!r}" friction="{float(friction_per_ps)!r}" '
           f'seed="{int(seed)}" stepCounter="0"/>')
    return openmm.XmlSerializer._deserializeIntegrator(xml)
