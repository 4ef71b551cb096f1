"""``python -m riceomm bench``: the speed benchmark, printed as one JSON document."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..platforms import PLATFORM_CHOICES, PLATFORM_HELP
from .core import DEFAULT_CACHE, REPRESENTATIONS, run_bench


def register(subparsers) -> None:
    """Add the ``bench`` subcommand to an argparse subparsers object; the handler is ``args.func``."""
    p = subparsers.add_parser(
        "bench", help="speed benchmark (JSON): steps/s, set-up time vs size, profile, LAMMPS ratio",
        description="Time the riceomm engine on the paper's system (27 grains x 125 beads, 30 %% free "
                    "volume): steps/s and simulated tau per wall hour per representation, System+Context "
                    "creation time vs grain count, a per-part profile of a step, the time to solution of "
                    "Simulation 1 at K = 100, and the same model in LAMMPS when the optional lammps package "
                    "is installed. Best of interleaved repeats. Prints one JSON document to stdout "
                    "(progress to stderr).")
    p.add_argument("--quick", action="store_true", help="short runs and sizes 8, 27 only (about a minute "
                                                         "once the packings are cached)")
    p.add_argument("--sizes", default=None,
                   help="comma-separated grain counts for the set-up timing (default 8,27,64,216; "
                        "--quick: 8,27); 8 and 27 are packings, 64 and 216 tile them")
    p.add_argument("--platform", default="auto", choices=PLATFORM_CHOICES, help=PLATFORM_HELP)
    p.add_argument("--threads", type=int, default=None, help="CPU threads (default: all cores)")
    p.add_argument("--lammps", dest="lammps", action="store_true", default=True,
                   help="also run the same model in LAMMPS if the lammps package is installed (default)")
    p.add_argument("--no-lammps", dest="lammps", action="store_false", help="skip LAMMPS")
    p.add_argument("--representations", default=None,
                   help="comma-separated subset of: reference, reference-nb, harmonic, harmonic-nb, bonded-plugin, pairs-plugin, "
                        "default, fast")
    p.add_argument("--paper-run", default=None, metavar="REP[,REP]",
                   help="also run Simulation 1 at K = 100 for real with these representations and time it "
                        "(minutes each; e.g. fast,lammps - lammps: the same run in LAMMPS, needs --lammps)")
    p.add_argument("--paper-run-out", default=None, metavar="DIR", help="where the real paper runs write "
                                                                         "(default: a temporary folder)")
    p.add_argument("--effects-cost", action="store_true",
                   help="also time each library effect added to the base model (ms/step, side by side)")
    p.add_argument("--cache", default=None, help="packing cache folder (default $TMPDIR/bench-packings)")
    p.add_argument("--out", default=None, metavar="FILE.json", help="also write the JSON to this file")
    p.set_defaults(func=_run)


def _run(args) -> int:
    sizes = None
    if args.sizes:
        try:
            sizes = [int(s) for s in args.sizes.split(",") if s.strip()]
        except ValueError:
            raise ValueError(f"--sizes {args.sizes!r} must be comma-separated integers (grain counts)") from None
        if any(n < 1 for n in sizes):
            raise ValueError(f"--sizes {args.sizes!r}: grain counts must be positive")
    reps = None
    if args.representations:
        reps = [r.strip() for r in args.representations.split(",") if r.strip()]
        bad = [r for r in reps if r not in REPRESENTATIONS]
        if bad:
            raise ValueError(f"--representations: unknown {bad}; known: {', '.join(REPRESENTATIONS)}")
    paper = [r.strip() for r in (args.paper_run or "").split(",") if r.strip()]
    bad = [r for r in paper if r not in REPRESENTATIONS and r != "lammps"]
    if bad:
        raise ValueError(f"--paper-run: unknown {bad}; known: {', '.join(REPRESENTATIONS)}, lammps")
    if args.threads is not None and args.threads < 1:
        raise ValueError(f"--threads {args.threads} must be >= 1")

    def log(msg):
        print(msg, file=sys.stderr, flush=True)

    result = run_bench(quick=args.quick, sizes=sizes, platform=args.platform, threads=args.threads,
                       lammps=args.lammps, cache_dir=Path(args.cache) if args.cache else DEFAULT_CACHE,
                       reps=reps, log=log, paper_run_reps=paper, paper_run_out=args.paper_run_out,
                       effects_cost=args.effects_cost)
    text = json.dumps(result, indent=2, default=_jsonable)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0


def _jsonable(x):
    import numpy as np

    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, tuple):
        return list(x)
    raise TypeError(f"not JSON serialisable: {type(x)}")


def main(argv=None) -> int:
    """Stand-alone entry: ``python -m riceomm.bench.cli [options]`` (same as ``riceomm bench``)."""
    import argparse

    parser = argparse.ArgumentParser(prog="riceomm-bench")
    sub = parser.add_subparsers(dest="command")
    register(sub)
    args = parser.parse_args(["bench", *(sys.argv[1:] if argv is None else argv)])
    try:
        return int(args.func(args) or 0)
    except ValueError as exc:
        print(f"riceomm bench: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
