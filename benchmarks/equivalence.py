"""Is a faster representation the same model? Constrained reference vs stiff-bond variants.

Every run is a real compression (``run_compression``: minimisation, 1 tau relaxation, true-strain
box schedule, grain-level stress, contacts, trajectory) from ONE packing (the system's cached
packing, shared by all runs), differing only in the representation and in the Langevin seed.
The seed-to-seed spread of the reference is the noise; a variant is equivalent when, for each of

* the stress-strain curve  (stress_zz [epsilon/sigma^3] on a common strain grid),
* the coordination number  (on the same grid),
* the free-volume fraction (measured on trajectory frames at a few strains),

the RMS over strain of (variant mean - reference mean) is within two standard errors of a
difference of means, 2 * noise * sqrt(1/n_ref + 1/n_var), noise = RMS over strain of the
reference's seed-to-seed standard deviation. Output: a JSON summary and a plot.

Usage (8 grains, about 15 minutes on 2 cores)::

    python benchmarks/equivalence.py --system quick8 --seeds 4 --out benchmarks/results/equivalence-quick8

``--epsilon`` and ``--free-volume`` move the runs to the other corners of the paper's sweeps
(Simulations 2 and 3 run at dt 0.004).

The protocol keeps the box-rescale period fixed in time (0.01 tau) and frames every 0.5 tau, so
a larger dt changes only the integration.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from riceomm.analysis.freevolume import free_volume_fraction
from riceomm.bench.core import DEFAULT_CACHE
from riceomm.effects import Model
from riceomm.engine import EngineSettings, SimulationBlewUpError
from riceomm.protocols.compression import CompressionSpec, RunConfig, get_packing
from riceomm.protocols.sweep import load_system

#: name -> (EngineSettings overrides); the first is the reference.
VARIANTS = {
    "reference": dict(bonds="constraints", lj="custom", bonded="native", dt=0.001),
    "harmonic-nb-dt0.001": dict(bonds="harmonic", lj="nonbonded", dt=0.001),
    "harmonic-nb-dt0.002": dict(bonds="harmonic", lj="nonbonded", dt=0.002),
    "harmonic-nb-dt0.0025": dict(bonds="harmonic", lj="nonbonded", dt=0.0025),
    "harmonic-nb-dt0.003": dict(bonds="harmonic", lj="nonbonded", dt=0.003),
    "harmonic-nb-dt0.004": dict(bonds="harmonic", lj="nonbonded", dt=0.004),
}
RESCALE_TAU = 0.01
FRAME_TAU = 0.5
STRAIN_GRID = np.round(np.arange(0.02, 0.5001, 0.02), 4)
FV_STRAINS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)


def make_config(variant: str, seed: int, grain, packing, K, rate, max_strain, threads, epsilon=1.0) -> RunConfig:
    ov = VARIANTS[variant]
    dt = ov["dt"]
    comp = CompressionSpec(compression_rate=rate, total_steps=10**8, output_interval=int(round(FRAME_TAU / dt)),
                           rescale_interval=int(round(RESCALE_TAU / dt)), max_strain=max_strain, replicate_z=1)
    return RunConfig(name=f"{variant}-s{seed}", model=Model(K=K, epsilon=epsilon), seed=seed, grain=grain,
                     packing=packing, compression=comp, engine=EngineSettings(platform="CPU", threads=threads, **ov))


def shared_packing(system: str, cache_dir: Path, log, free_volume=None):
    """The system's packing (seed 1, reference engine; at ``free_volume`` if given), built once."""
    grain, packing = load_system(system)
    if free_volume is not None:
        packing = replace(packing, free_volume=free_volume)
    cfg = RunConfig(grain=grain, packing=packing, engine=EngineSettings(platform="CPU"))
    asm, info = get_packing(cfg, cache_dir, log=log)
    return cfg, cache_dir / f"packing-{cfg.packing_key()}.npz", grain, packing


def run_one(cfg: RunConfig, out: Path, packing_file: Path, log):
    """run_compression from the shared packing: the packing is placed under this run's cache key."""
    from riceomm.protocols.compression import run_compression

    cache = out / "packings"
    cache.mkdir(parents=True, exist_ok=True)
    target = cache / f"packing-{cfg.packing_key()}.npz"
    # Always overwrite: a packing left under this key by an earlier invocation (built with the
    # variant's own engine) would silently give the variant a different starting structure.
    shutil.copyfile(packing_file, target)
    t0 = time.perf_counter()
    df = run_compression(cfg, out / cfg.name, packing_cache=cache, log=log, progress=False)
    return df, time.perf_counter() - t0


def _packing_sha1(run_dir: Path) -> str:
    """Hash of the packing file a run loaded (``runs/packings``), to show that all runs share one."""
    import hashlib
    cfg = json.loads((run_dir / "run.json").read_text())["config"]
    key = RunConfig.from_dict(cfg).packing_key()
    return hashlib.sha1((run_dir.parent / "packings" / f"packing-{key}.npz").read_bytes()).hexdigest()[:12]


def free_volume_at(run_dir: Path, strains) -> list:
    import mdtraj as md
    import pandas as pd

    df = pd.read_csv(run_dir / "frames.csv")
    traj = md.load(str(run_dir / "trajectory.h5"))
    out = []
    for s in strains:
        k = int(np.argmin(np.abs(df["strain"].to_numpy() - s)))
        out.append(free_volume_fraction(traj.xyz[k].astype(float), traj.unitcell_lengths[k].astype(float)))
    return out


def on_grid(df, column):
    x = df["strain"].to_numpy()
    y = df[column].to_numpy()
    return np.interp(STRAIN_GRID, x, y, right=np.nan)


def compare(ref: np.ndarray, var: np.ndarray) -> dict:
    """ref, var: (n_seeds, n_points). RMS difference of means vs the two-standard-error bound."""
    mr, mv = np.nanmean(ref, 0), np.nanmean(var, 0)
    noise = float(np.sqrt(np.nanmean(np.nanvar(ref, 0, ddof=1))))
    d = float(np.sqrt(np.nanmean((mv - mr) ** 2)))
    bound = 2 * noise * np.sqrt(1 / len(ref) + 1 / len(var))
    return {"rms_difference_of_means": d, "seed_noise_rms_std": noise, "bound_2se": float(bound),
            "ratio": d / bound if bound > 0 else float("inf"), "equivalent": bool(d <= bound),
            "max_abs_difference": float(np.nanmax(np.abs(mv - mr))),
            "reference_mean": mr.tolist(), "variant_mean": mv.tolist()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--system", default="quick8")
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--K", type=float, default=100.0)
    ap.add_argument("--epsilon", type=float, default=1.0, help="LJ well depth of the runs [epsilon] (packing at 1)")
    ap.add_argument("--free-volume", type=float, default=None, help="free-volume fraction of the packing "
                                                                      "(default: the system file's)")
    ap.add_argument("--rate", type=float, default=0.05, help="true strain rate [1/tau]")
    ap.add_argument("--max-strain", type=float, default=0.5)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--reference", default="reference", help="the variant the others are compared with (default: "
                    "the constrained model; harmonic-nb-dt0.001 isolates the time step where constraints fail)")
    ap.add_argument("--cache", default=str(DEFAULT_CACHE))
    ap.add_argument("--out", default="benchmarks/results/equivalence-quick8")
    a = ap.parse_args(argv)
    variants = [v.strip() for v in a.variants.split(",")]
    ref_name = a.reference
    unknown = [v for v in [ref_name, *variants] if v not in VARIANTS]
    if unknown:
        ap.error(f"unknown variant(s) {unknown}; known: {', '.join(VARIANTS)}")
    variants = [ref_name] + [v for v in variants if v != ref_name]
    try:  # the model and the packing's free volume checked before any run
        Model(K=a.K, epsilon=a.epsilon)
        if a.free_volume is not None:
            replace(load_system(a.system)[1], free_volume=a.free_volume)
    except ValueError as exc:
        ap.error(str(exc))
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)

    def log(msg):
        print(msg, file=sys.stderr, flush=True)

    _, packing_file, grain, packing = shared_packing(a.system, Path(a.cache), log, a.free_volume)
    data = {v: {"stress": [], "cn": [], "fv": [], "wall_s": []} for v in variants}
    for seed in range(1, a.seeds + 1):  # interleave variants, seed by seed
        for v in variants:
            cfg = make_config(v, seed, grain, packing, a.K, a.rate, a.max_strain, a.threads, a.epsilon)
            try:
                df, wall = run_one(cfg, out / "runs", packing_file, log)
            except SimulationBlewUpError as exc:  # recorded, not fatal: a blow-up is a result too
                data[v].setdefault("blew_up", []).append(f"seed {seed}: {exc}")
                log(f"{cfg.name}: BLEW UP: {exc}")
                continue
            data[v]["stress"].append(on_grid(df, "stress_zz [epsilon/sigma^3]"))
            data[v]["cn"].append(on_grid(df, "coordination_number"))
            data[v]["fv"].append(free_volume_at(out / "runs" / cfg.name, FV_STRAINS))
            data[v]["wall_s"].append(wall)
            data[v].setdefault("packing_sha1", []).append(_packing_sha1(out / "runs" / cfg.name))
            log(f"{cfg.name}: {wall:.0f} s, stress at 0.5: {data[v]['stress'][-1][-1]:.3f}, "
                f"CN at 0.5: {data[v]['cn'][-1][-1]:.2f}, free volume {np.round(data[v]['fv'][-1], 3).tolist()}")
    summary = {"system": a.system, "seeds": a.seeds, "K": a.K, "epsilon": a.epsilon,
               "free_volume": packing.free_volume, "compression_rate": a.rate,
               "max_strain": a.max_strain, "rescale_tau": RESCALE_TAU, "frame_tau": FRAME_TAU,
               "strain_grid": STRAIN_GRID.tolist(), "free_volume_strains": list(FV_STRAINS),
               "criterion": "RMS over strain of (variant mean - reference mean) <= 2 * noise * "
                            "sqrt(1/n_ref + 1/n_var), noise = RMS over strain of the reference's "
                            "seed-to-seed std (ddof=1)",
               "variants": {}}
    summary["reference"] = ref_name
    ref = {k: np.array(data[ref_name][k]) for k in ("stress", "cn", "fv")}
    for v in variants:
        entry = {"engine": VARIANTS[v], "wall_s_mean": float(np.mean(data[v]["wall_s"])),
                 "packing_sha1": sorted(set(data[v].get("packing_sha1", []))),
                 "runs": len(data[v]["wall_s"]), "blew_up": data[v].get("blew_up", [])}
        if v != ref_name:
            entry.update({q: compare(ref[q], np.array(data[v][q])) for q in ("stress", "cn", "fv")})
            entry["equivalent"] = all(entry[q]["equivalent"] for q in ("stress", "cn", "fv"))
        summary["variants"][v] = entry
    summary["raw"] = {v: {k: np.asarray(d[k]).tolist() for k in ("stress", "cn", "fv")} for v, d in data.items()}
    (out / "equivalence.json").write_text(json.dumps(summary, indent=2) + "\n")
    _plot(summary, out / "equivalence.png")
    for v, e in summary["variants"].items():
        if v == ref_name:
            continue
        log(f"{v:22s} equivalent={e['equivalent']}  " + "  ".join(
            f"{q}: d={e[q]['rms_difference_of_means']:.4f} bound={e[q]['bound_2se']:.4f}" for q in ("stress", "cn", "fv"))
            + f"  wall {e['wall_s_mean']:.0f} s (reference {summary['variants'][ref_name]['wall_s_mean']:.0f} s)")
    print(json.dumps({v: e.get("equivalent", "reference") for v, e in summary["variants"].items()}))
    return 0


def _plot(summary, path):
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except Exception:
        return
    fig, ax = plt.subplots(1, 3, figsize=(14, 4))
    x = np.array(summary["strain_grid"])
    for k, (v, raw) in enumerate(summary["raw"].items()):
        c = f"C{k}"
        for q, a_, xx in (("stress", ax[0], x), ("cn", ax[1], x), ("fv", ax[2], np.array(summary["free_volume_strains"]))):
            arr = np.array(raw[q])
            for row in arr:
                a_.plot(xx, row, color=c, alpha=0.25, lw=0.8)
            a_.plot(xx, np.nanmean(arr, 0), color=c, lw=2, label=v)
    ax[0].set_ylabel("stress_zz [epsilon/sigma^3]")
    ax[1].set_ylabel("coordination number")
    ax[2].set_ylabel("free-volume fraction")
    for a_ in ax:
        a_.set_xlabel("engineering strain")
    ax[0].legend(fontsize=8)
    fig.suptitle(f"{summary['system']}: K={summary['K']}, rate {summary['compression_rate']}/tau, "
                 f"{summary['seeds']} Langevin seeds, one packing")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    sys.exit(main())
