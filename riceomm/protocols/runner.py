"""Run a whole protocol: every sweep point, a combined table and the stress-strain figure."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from ..analysis.plots import plot_stress_strain
from ..engine import EngineSettings
from ..virtual.registry import run_virtual_protocol
from .compression import run_compression
from .integrity import check_writable_folder
from .sweep import UNITS, Protocol


def run_protocol(name: str, scale: str = "full", out_root=Path("runs"), engine: EngineSettings | None = None,
                 seed=None, overrides=None, only=None, progress=True, log=print, extra_effects=()):
    """Run (or resume) every run of a protocol; returns the combined frame table (DataFrame).

    ``extra_effects`` (effect tables) are appended to the protocol's ``[[effects]]`` in every run."""
    proto = Protocol(name, scale)
    proto.add_effects(extra_effects, where="--effects")
    engine = engine or EngineSettings()
    if proto.kind != "compression":
        return run_virtual_protocol(proto, out_root=Path(out_root), engine=engine, seed=seed, overrides=overrides,
                                    only=only, log=log)
    configs = proto.configs(engine, seed, overrides)
    label_of = _point_label(proto, configs, seed)
    if engine.dt > 0.001 + 1e-12:
        hard = sorted({c.K for c in configs if c.K > 100})
        log(f"note: dt = {engine.dt} tau; benchmarks/equivalence.py shows stiff bonds within seed noise of the "
            f"constrained reference up to dt 0.004 at K = 100, but only at dt 0.001 at K = 1000"
            + (f" (this sweep has K = {', '.join(f'{k:g}' for k in hard)})" if hard else ""))
    if only:
        points = [p for p, _s in proto.run_points(seed)]
        for k in only:
            if k not in proto.sweep:
                raise ValueError(f"--only {k}: {k!r} is not swept by {proto.name} (swept: {', '.join(proto.sweep)})")
        keep = [c for c, p in zip(configs, points) if all(any(abs(float(p[k]) - v) < 1e-12 for v in vs) for k, vs in only.items())]
        if not keep:
            raise ValueError(f"--only {only}: no sweep point of {proto.name} matches")
        configs = keep
    out = check_writable_folder(Path(out_root) / (proto.name if scale == "full" else f"{proto.name}-{scale}"))
    log(f"{proto.title} ({proto.figure}), scale {scale}: {len(configs)} run(s) -> {out}")
    tables = []
    for cfg in configs:
        tables.append(run_compression(cfg, out / cfg.name, packing_cache=Path(out_root) / "packings",
                                      log=log, progress=progress))
    frames = pd.concat(tables, ignore_index=True)
    frames.to_csv(out / "frames_all.csv", index=False)
    png = plot_stress_strain(frames, out / "stress_strain.png",
                             title=f"{proto.title}\n{proto.name}, scale {scale} (cf. paper {proto.figure})",
                             legend_title=proto.swept_label(), label_of=label_of)
    log(f"wrote {out / 'frames_all.csv'} and {png}")
    return frames


def _point_label(proto, configs, seed=None):
    """Legend text of a run: its swept values with units (``K = 10 epsilon/rad^2``), not its folder name."""
    labels = {}
    for cfg, (point, rep) in zip(configs, proto.run_points(seed)):
        parts = [f"{k} = {v:g}" + (f" {UNITS[k]}" if UNITS.get(k) else "") for k, v in point.items()
                 if k not in ("total_steps", "output_interval") and isinstance(v, (int, float))]
        labels[cfg.name] = ", ".join(parts) + (f" (seed {rep})" if rep is not None else "") or cfg.name
    return lambda run: labels.get(run, run)
