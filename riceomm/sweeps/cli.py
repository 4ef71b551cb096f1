"""``python -m riceomm sweep PROTOCOL`` (run), ``sweep status DIR`` and ``sweep results DIR``."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..engine import EngineSettings
from ..model.assembly import BOND_KINDS
from ..platforms import PLATFORM_CHOICES, PLATFORM_HELP
from .catalog import Catalog
from .runner import run_sweep

STATUS_COLUMNS = ["label", "seed", "status", "attempts", "wall_time [s]", "platform", "threads", "host", "out_dir",
                  "error"]


def register(sub) -> None:
    p = sub.add_parser("sweep", help="run a protocol's sweep in parallel on Dask, with a results catalog",
                       description="Run every run of a protocol (compression or virtual test) on a Dask cluster "
                                   "(a LocalCluster of one single-threaded worker per core by default), recorded "
                                   "in OUT/catalog.sqlite; rerunning completes only what is missing. "
                                   "`sweep status DIR` and `sweep results DIR` read a sweep folder.")
    p.add_argument("target", nargs="+", metavar="PROTOCOL | status DIR | results DIR")
    p.add_argument("--scale", default="full", help="the protocol's scale (full or one of its [scale.NAME])")
    p.add_argument("--out", default=None, help="sweep folder (default: sweeps/NAME[-SCALE])")
    p.add_argument("--workers", type=int, default=None, help="LocalCluster worker processes (default: one per core)")
    p.add_argument("--threads-per-run", type=int, default=1, help="OpenMM CPU threads of each run (default 1)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT", help="use this Dask scheduler instead")
    p.add_argument("--retries", type=int, default=2, help="retries of a run whose worker died (default 2)")
    p.add_argument("--no-worker-timeout", type=float, default=600.0, metavar="SECONDS",
                   help="with no Dask worker for this long, restart the LocalCluster (twice at most) or give the "
                        "waiting runs up as failed, resumable (default 600 s)")
    p.add_argument("--platform", default="auto", choices=PLATFORM_CHOICES, help=PLATFORM_HELP)
    p.add_argument("--dt", type=float, default=0.001, help="time step [tau]")
    p.add_argument("--bonds", default="harmonic", choices=BOND_KINDS,
                   help="grain bonds: stiff harmonic (default) or rigid OpenMM constraints (the design card's "
                        "reference); part of every run's identity")
    p.add_argument("--seed", type=int, default=None, help="one seed for every point instead of the file's seeds")
    p.add_argument("--replicates", type=int, default=None,
                   help="run every point with seeds 1..N (instead of the file's seeds)")
    p.add_argument("--steps", type=int, default=None, help="override total_steps of every run [steps of dt]")
    p.add_argument("--output-interval", type=int, default=None, help="override steps between frames")
    p.add_argument("--plugin", action="append", default=[], metavar="FILE.py", help="user effect classes (repeatable)")
    p.add_argument("--format", default="table", choices=["table", "csv", "json"], help="output of status/results")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_main)


def _main(args) -> int:
    verb = args.target[0]
    if verb in ("status", "results"):
        if len(args.target) != 2:
            raise ValueError(f"usage: python -m riceomm sweep {verb} DIR")
        return _show(verb, Path(args.target[1]), args.format)
    if len(args.target) != 1:
        raise ValueError(f"sweep takes one protocol, got {args.target}")

    overrides = {}
    if args.steps is not None:
        overrides["total_steps"] = args.steps
    if args.output_interval is not None:
        overrides["output_interval"] = args.output_interval
    name = verb
    out = Path(args.out) if args.out else Path("sweeps") / (Path(name).stem + ("" if args.scale == "full"
                                                                                else f"-{args.scale}"))
    engine = EngineSettings(dt=args.dt, platform=args.platform, threads=args.threads_per_run, bonds=args.bonds)
    run_sweep(name, out, scale=args.scale, engine=engine, workers=args.workers, threads_per_run=args.threads_per_run,
              scheduler=args.scheduler, retries=args.retries, seed=args.seed, overrides=overrides,
              plugins=args.plugin, progress=not args.no_progress, replicates=args.replicates,
              no_worker_timeout_s=args.no_worker_timeout)
    cat = Catalog(out, create=False)
    failed = cat.counts()["failed"]
    cat.close()
    return 1 if failed else 0


def _show(verb: str, folder: Path, fmt: str) -> int:
    if not folder.is_dir():
        raise ValueError(f"sweep {verb} {folder}: no such folder")
    cat = Catalog(folder, create=False)
    df = cat.table() if verb == "status" else cat.results()
    counts = cat.counts()
    cat.close()
    if verb == "status":
        df = df[STATUS_COLUMNS]
    if fmt == "csv":
        df.to_csv(sys.stdout, index=False)
    elif fmt == "json":
        print(json.dumps({"counts": counts, "runs": json.loads(df.to_json(orient="records"))}, indent=2))
    else:
        print(", ".join(f"{k} {v}" for k, v in counts.items()))
        if len(df):
            print(df.to_string(index=False, na_rep="-", max_colwidth=60))
    return 0
