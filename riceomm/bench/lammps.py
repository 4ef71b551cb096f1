"""The same configuration in LAMMPS, for a side-by-side speed comparison (optional).

LAMMPS is never a dependency: ``pip install 'lammps[mpi]'`` (or ``pip install -e '.[bench]'``)
adds it; without it :func:`lammps_bench` reports ``{"available": False, "reason": ...}``.

The model written for LAMMPS (``write_lammps``) is riceomm's harmonic-bond representation:

* the beads, grains (molecule ids), box and unwrapped positions (image flags) of the assembly;
* ``bond_style harmonic``: the grain's primitive bonds, E = k/2 (r - b)^2 (LAMMPS' K = k/2);
* ``angle_style harmonic``: every bonded triplet, E = K/2 (theta - theta0)^2 (LAMMPS' K = K/2), one
  angle type per reference angle (60, 120, 180 degrees);
* ``pair_style lj/cut 2.5`` with ``pair_modify shift yes``: the cut-and-shifted LJ adhesion;
* exclusions: exactly riceomm's excluded pairs (intra-grain pairs closer than 2.5 sigma in the
  reference grain). The bonded ones are 1-2 neighbours; the others are written as bonds of a
  second type with ``bond_style zero`` (no force, no cost), and ``special_bonds lj 0 1 1``
  excludes every 1-2 neighbour and nothing else;
* riceomm's ``GrainCore`` (WCA between the 1-3 beads of every angle, sigma_c = 0.85, eps_c = 1):
  those pairs are bonds of a third type, ``fene`` with K = 0 (E = 4 eps [(s/r)^12 - (s/r)^6] + eps
  for r < 2^(1/6) s: exactly GrainCore), so both programs run the same model
  (``write_data(core=False)`` leaves it out, as the benchmarks before 2026-12-13 afternoon did);
* Langevin NVT: ``fix nve`` + ``fix langevin`` (damp = 1/friction), kT = 0.02568;
* compression: ``fix deform`` every ``rescale_interval`` steps at the true strain rate
  (``trate``), lateral edges with the Poisson ratio. ``remap x`` maps every bead affinely, where
  riceomm moves grain centres affinely (grains rigidly): for timing the two are the same work.
"""

from __future__ import annotations

import ctypes
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .. import units
from .paper_run import paper_run_steps

LAMMPS_PIP = "pip install 'lammps[mpi]'"


def _preload_mpi() -> None:
    """The PyPI lammps[mpi] wheel links libmpi.so.12 from the mpich wheel, installed in
    ``sys.prefix/lib`` (not on the loader path): load it globally first."""
    for name in ("libmpi.so.12", "libmpi.so"):
        p = Path(sys.prefix) / "lib" / name
        if p.exists():
            try:
                ctypes.CDLL(str(p), mode=ctypes.RTLD_GLOBAL)
            except OSError:
                pass
            return


def lammps_status() -> dict:
    """Whether the ``lammps`` Python module is usable: {"available", "version" | "reason", ...}."""
    try:
        _preload_mpi()
        import lammps  # noqa: F401
        from lammps import lammps as _L
        lmp = _L(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
        info = {"available": True, "version": lmp.version(), "mpi": bool(lmp.has_mpi_support),
                "omp": "OPENMP" in lmp.installed_packages, "module": lammps.__file__}
        lmp.close()
    except Exception as exc:  # ImportError, OSError (libmpi), ...
        return {"available": False, "reason": f"lammps Python module not usable ({type(exc).__name__}: {exc}); "
                                              f"install it with {LAMMPS_PIP}"}
    exe = _executable()
    info["executable"] = str(exe) if exe else None
    mpiexec = Path(sys.prefix) / "bin" / "mpiexec"
    info["mpiexec"] = str(mpiexec) if mpiexec.exists() else shutil.which("mpiexec")
    return info


def _executable():
    try:
        import lammps
    except Exception:
        return None
    p = Path(lammps.__file__).parent / "lmp"
    return p if p.exists() else None


# --------------------------------------------------------------------------- files

def angle_types(theta0) -> np.ndarray:
    """Distinct reference angles [deg] (rounded to 1e-6 deg)."""
    return np.unique(np.round(np.degrees(np.asarray(theta0)), 6))


def write_data(asm, path, core: bool = True) -> dict:
    """LAMMPS data file (atom_style angle) of an assembly; returns the counts written.

    Bond types: 1 the grain's bonds (harmonic), 2 the other excluded pairs (zero), 3 (``core``) the
    1-3 pairs of the angles that are not bonds (fene with K = 0: the GrainCore WCA)."""
    g = asm.grain
    n, nb = asm.n_particles, asm.n_beads
    box = np.asarray(asm.box, float)
    x = np.asarray(asm.positions, float)
    img = np.floor(x / box).astype(int)
    xw = x - img * box
    bonds = asm.bonds()
    bset = {(int(min(i, j)), int(max(i, j))) for i, j in g.bonds}
    core_set = {(int(min(i, k)), int(max(i, k))) for i, _j, k in g.angles} - bset if core else set()
    core_pairs = np.array(sorted(core_set), dtype=int).reshape(-1, 2)
    typed = bset | core_set  # pairs written as bonds of type 1 or 3
    extra = np.array([p for p in map(tuple, g.excluded_pairs.tolist()) if (min(p), max(p)) not in typed],
                     dtype=int).reshape(-1, 2)
    zero = asm._tile(extra) if len(extra) else np.zeros((0, 2), int)
    cores = asm._tile(core_pairs) if len(core_pairs) else np.zeros((0, 2), int)
    tdeg = angle_types(g.theta0)
    t_of = {t: k + 1 for k, t in enumerate(tdeg)}
    atype_grain = np.array([t_of[t] for t in np.round(np.degrees(g.theta0), 6)])
    tri = asm._tile(g.angles)
    atype = np.tile(atype_grain, asm.n_grains)
    mol = asm.grain_index + 1
    lines = [f"riceomm: {asm.n_grains} grains x {nb} beads (reduced LJ units)", "",
             f"{n} atoms", f"{len(bonds) + len(zero) + len(cores)} bonds", f"{len(tri)} angles", "",
             "1 atom types", f"{3 if core else 2} bond types", f"{len(tdeg)} angle types", "",
             f"0.0 {float(box[0])!r} xlo xhi", f"0.0 {float(box[1])!r} ylo yhi", f"0.0 {float(box[2])!r} zlo zhi", "",
             "Masses", "", "1 1.0", "", "Atoms # angle", ""]
    lines += [f"{i + 1} {mol[i]} 1 {float(xw[i, 0])!r} {float(xw[i, 1])!r} {float(xw[i, 2])!r} {img[i, 0]} {img[i, 1]} {img[i, 2]}"
              for i in range(n)]
    lines += ["", "Bonds", ""]
    k = 0
    for btype, arr in ((1, bonds), (2, zero), (3, cores)):
        for i, j in arr:
            k += 1
            lines.append(f"{k} {btype} {i + 1} {j + 1}")
    lines += ["", "Angles", ""]
    lines += [f"{m + 1} {atype[m]} {a + 1} {b + 1} {c + 1}" for m, (a, b, c) in enumerate(tri)]
    Path(path).write_text("\n".join(lines) + "\n")
    per_atom = np.bincount(np.concatenate([bonds.ravel(), zero.ravel(), cores.ravel()]), minlength=n).max() if n else 0
    return {"atoms": n, "bonds": len(bonds), "exclusion_bonds": len(zero), "core_bonds": len(cores),
            "angles": len(tri),
            "angle_types_deg": tdeg.tolist(), "box": box.tolist(), "max_special_per_atom": int(per_atom)}


def write_input(path, data_file, counts, *, K=100.0, epsilon=1.0, cutoff=2.5, bond_k=5000.0,
                temperature=units.PAPER_REDUCED_TEMPERATURE, friction=0.5, dt=0.001, seed=1,
                n_steps=1000, compression_rate=0.005, poisson_ratio=0.2, rescale_interval=10,
                skin=0.3, thermo=0, core_sigma=0.85, core_epsilon=1.0) -> None:
    """LAMMPS input of the riceomm model (see module docstring); prints 'Loop time' per run."""
    ang = "\n".join(f"angle_coeff {k + 1} {K / 2!r} {t!r}" for k, t in enumerate(counts["angle_types_deg"]))
    extra_special = counts["max_special_per_atom"] + 8
    # GrainCore as fene with K = 0 (R0 = 50 sigma: the log term is multiplied by K = 0 and never long)
    core_line = f"\nbond_coeff 3 fene 0.0 50.0 {core_epsilon!r} {core_sigma!r}" if counts.get("core_bonds") else ""
    lat = poisson_ratio * compression_rate
    text = f"""# riceomm model in LAMMPS (written by riceomm.bench.lammps)
units lj
atom_style angle
boundary p p p
special_bonds lj 0.0 1.0 1.0
read_data {data_file} extra/special/per/atom {extra_special}
pair_style lj/cut {cutoff!r}
pair_modify shift yes
pair_coeff 1 1 {epsilon!r} 1.0 {cutoff!r}
bond_style hybrid harmonic zero{" fene" if counts.get("core_bonds") else ""}
bond_coeff 1 harmonic {bond_k / 2!r} 1.0
bond_coeff 2 zero{core_line}
angle_style harmonic
{ang}
neighbor {skin!r} bin
neigh_modify delay 0 every 1 check yes
velocity all create {temperature!r} {seed} dist gaussian mom yes rot no
fix 1 all nve
fix 2 all langevin {temperature!r} {temperature!r} {1.0 / friction!r} {seed + 1}
fix 3 all deform {rescale_interval} x trate {lat!r} y trate {lat!r} z trate {-compression_rate!r} remap x
timestep {dt!r}
thermo {thermo if thermo else n_steps}
run {n_steps}
"""
    Path(path).write_text(text)


def write_lammps(asm, directory, **kw) -> dict:
    """Write ``data.riceomm`` and ``in.riceomm`` into ``directory``; returns the counts."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    counts = write_data(asm, d / "data.riceomm", core=kw.pop("core", True))
    write_input(d / "in.riceomm", "data.riceomm", counts, **kw)
    return counts


def lammps_paper_run(asm, config: str, n_steps: int, dt: float = 0.001, K: float = 100.0,
                     compression_rate: float = 0.005, rescale_interval: int = 10, workdir=None,
                     log=print) -> dict:
    """The paper run for real in LAMMPS: ``asm`` (27 grains) compressed for ``n_steps`` by ``fix
    deform`` at the true rate, to the end (LAMMPS' ghost atoms allow a box below twice the
    cut-off). No frames are written (riceomm's time includes its stress analysis and output)."""
    tmp = tempfile.TemporaryDirectory() if workdir is None else None
    root = Path(workdir or tmp.name) / "paper-run-lammps"
    try:
        write_lammps(asm, root, K=K, dt=dt, n_steps=n_steps, compression_rate=compression_rate,
                     rescale_interval=rescale_interval)
        log(f"  LAMMPS {config}: {n_steps} steps of the paper run")
        r = run_lammps(root, config, timeout=4 * 3600)
        return {**r, "n_grains": asm.n_grains, "dt_tau": dt, "wall_min": r["wall_s"] / 60,
                "final_box_z [sigma]": float(asm.box[2] * math.exp(-compression_rate * n_steps * dt))}
    finally:
        if tmp is not None:
            tmp.cleanup()


# --------------------------------------------------------------------------- running

_LOOP = re.compile(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps")


def run_lammps(directory, config: str = "serial", timeout: float = 900.0) -> dict:
    """Run ``in.riceomm`` in ``directory`` with the PyPI ``lmp`` executable.

    ``config``: "serial" (1 rank, 1 thread), "omp2" (1 rank, OPENMP package, 2 threads) or
    "mpi2" (2 MPI ranks with the mpich wheel's mpiexec). Returns wall and loop times.
    """
    exe = _executable()
    if exe is None:
        raise RuntimeError(f"no lmp executable in the lammps package; {LAMMPS_PIP}")
    env = dict(os.environ)
    env["LD_LIBRARY_PATH"] = os.pathsep.join([str(Path(sys.prefix) / "lib"), env.get("LD_LIBRARY_PATH", "")])
    env["OMP_NUM_THREADS"] = "1"
    cmd = [str(exe), "-in", "in.riceomm", "-log", "log.lammps", "-nocite"]
    if config == "omp2":
        cmd += ["-sf", "omp", "-pk", "omp", "2"]
        env["OMP_NUM_THREADS"] = "2"
    elif config == "mpi2":
        mpiexec = Path(sys.prefix) / "bin" / "mpiexec"
        cmd = [str(mpiexec if mpiexec.exists() else "mpiexec"), "-n", "2"] + cmd
    elif config != "serial":
        raise ValueError(f"config={config!r}: serial, omp2 or mpi2")
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=directory, env=env, capture_output=True, text=True, timeout=timeout)
    wall = time.perf_counter() - t0
    out = p.stdout + p.stderr
    m = _LOOP.search(out)
    if p.returncode != 0 or not m:
        tail = "\n".join(out.strip().splitlines()[-8:])
        raise RuntimeError(f"LAMMPS ({config}) failed with exit code {p.returncode}:\n{tail}")
    loop, procs, steps = float(m.group(1)), int(m.group(2)), int(m.group(3))
    return {"config": config, "procs": procs, "steps": steps, "loop_s": loop, "wall_s": wall,
            "setup_s": wall - loop, "steps_per_s": steps / loop}


def lammps_bench(asm, n_steps=500, repeats=2, configs=("serial", "omp2", "mpi2"), dt=0.001, K=100.0,
                 paper_asm=None, log=print, workdir=None, small_asm=None) -> dict:
    """Best-of-``repeats`` LAMMPS steps/s of the assembly for each parallel configuration
    (interleaved), the best configuration's time to solution of the paper's run (``paper_asm``: 54
    grains) and every configuration's steps/s of ``small_asm`` (the loop's 8 grains), when given."""
    st = lammps_status()
    if not st["available"]:
        log(f"  LAMMPS: not installed ({st['reason']})")
        return st
    if st.get("executable") is None:
        return {**st, "available": False, "reason": "lammps module found but no lmp executable"}
    tmp = tempfile.TemporaryDirectory() if workdir is None else None
    root = Path(workdir or tmp.name)
    try:
        counts = write_lammps(asm, root / "n27", K=K, dt=dt, n_steps=n_steps)
        res = {c: [] for c in configs}
        errors = {}
        for _ in range(repeats):
            for c in configs:
                if c in errors:
                    continue
                try:
                    res[c].append(run_lammps(root / "n27", c))
                except Exception as exc:  # a configuration that does not run is reported, not fatal
                    errors[c] = str(exc)
        per = {}
        for c, runs in res.items():
            if runs:
                b = max(runs, key=lambda r: r["steps_per_s"])
                per[c] = {**b, "rounds_steps_per_s": [round(r["steps_per_s"], 1) for r in runs]}
                log(f"  LAMMPS {c:6s} {b['steps_per_s']:7.1f} steps/s (setup {b['setup_s']:.2f} s)")
        if not per:
            return {**st, "available": False, "reason": f"LAMMPS did not run: {errors}"}
        best = max(per.values(), key=lambda r: r["steps_per_s"])
        out = {**st, "counts": counts, "dt_tau": dt, "per_config": per, "errors": errors,
               "best": {"config": best["config"], "steps_per_s": best["steps_per_s"]}}
        if small_asm is not None:
            write_lammps(small_asm, root / "n8", K=K, dt=dt, n_steps=2 * n_steps)
            small = {c: [] for c in per}
            for _ in range(repeats):
                for c in small:
                    try:
                        small[c].append(run_lammps(root / "n8", c))
                    except Exception as exc:  # reported, not fatal
                        errors[f"{c} (8 grains)"] = str(exc)
            out["per_config_8"] = {c: {**max(r, key=lambda x: x["steps_per_s"]),
                                       "rounds_steps_per_s": [round(x["steps_per_s"], 1) for x in r]}
                                   for c, r in small.items() if r}
            if out["per_config_8"]:
                b8 = max(out["per_config_8"].values(), key=lambda r: r["steps_per_s"])
                out["best_8"] = {"config": b8["config"], "steps_per_s": b8["steps_per_s"]}
                log("  LAMMPS 8 grains: " + ", ".join(f"{c} {v['steps_per_s']:.1f}" for c, v in out["per_config_8"].items())
                    + " steps/s")
        if paper_asm is not None:
            write_lammps(paper_asm, root / "n54", K=K, dt=dt, n_steps=max(200, n_steps // 2))
            runs = [run_lammps(root / "n54", best["config"]) for _ in range(repeats)]
            b = max(runs, key=lambda r: r["steps_per_s"])
            n = paper_run_steps(dt)
            # LAMMPS (ghost atoms of several images) can run the 27 grains to the end, below twice
            # the cut-off; that is its fastest way and the one the ratio is taken against.
            wall27 = best["setup_s"] + n / best["steps_per_s"]
            out["paper_run"] = {"config": best["config"], "steps_per_s_54": b["steps_per_s"],
                                "setup_s": b["setup_s"], "steps": n,
                                "wall_s_54": b["setup_s"] + n / b["steps_per_s"],
                                "wall_s_27_to_the_end": wall27,
                                "wall_s": min(wall27, b["setup_s"] + n / b["steps_per_s"])}
            out["paper_run"]["wall_min"] = out["paper_run"]["wall_s"] / 60
            log(f"  LAMMPS 54 grains {b['steps_per_s']:.1f} steps/s; paper run {out['paper_run']['wall_min']:.1f} min "
                f"(27 grains to the end {wall27 / 60:.1f} min)")
        return out
    finally:
        if tmp is not None:
            tmp.cleanup()
