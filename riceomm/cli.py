"""Command line: ``python -m riceomm protocol|measurements|...``.

User errors (bad parameter values, unknown names, a box below twice the cutoff, a run that
blows up) end with a one-line message and exit code 2, without a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from . import __version__
from .analysis.contacts import run_contact_areas
from .analysis.sections import run_sections
from .bench.cli import register as register_bench
from .compare.cli import register as register_compare
from .diagnose.cli import register as register_diagnose, register_blind, register_calibrate, register_synth
from .effects import Model, load_plugins
from .effects.cli import register as register_effects
from .engine import EngineSettings, RunFailedError, SimulationBlewUpError
from .measurements import MeasurementFileError
from .measurements.cli import register as register_measurements
from .model.assembly import BOND_KINDS
from .model.grain import GrainSpec
from .physical import sigma_mm_for
from .platforms import PLATFORM_CHOICES, PLATFORM_HELP
from .protocols.parking import NO_CHECKPOINT, park, unpark
from .protocols.runner import run_protocol
from .protocols.sweep import available
from .sweeps.cli import register as register_sweep


def _add_protocol(sub):
    p = sub.add_parser("protocol", help="run a protocol (sim1 ... sim4 or a protocols/*.toml file)",
                       description="Run one of the paper's Simulations 1-4 (or your own protocol file) "
                                   "as a sweep of compression runs. All quantities in reduced LJ units.")
    p.add_argument("name", nargs="?", help="protocol name (sim1, sim2, sim3, sim4) or path to a .toml file")
    p.add_argument("--list", action="store_true", help="list the available protocols and systems")
    p.add_argument("--scale", default="full",
                   help="'full' = the paper's size (27 grains x 125 beads, paper step counts); 'quick' = a "
                        "reduced system (8 grains) and faster compression, about a minute per run on 2 cores")
    p.add_argument("--out", default="runs", help="output folder (default: ./runs); each protocol writes "
                                                 "OUT/NAME[-SCALE]/")
    p.add_argument("--platform", default="auto", choices=PLATFORM_CHOICES, help=PLATFORM_HELP)
    p.add_argument("--threads", type=int, default=None, help="threads (default: all cores): the CPU platform's, and riceomm's kernels' on Reference")
    p.add_argument("--seed", type=int, default=None, help="seed of orientations, packing and Langevin noise "
                                                          "(default: the system file's)")
    p.add_argument("--packing-seed", type=int, default=None,
                   help="seed of the packing alone (default: --seed): runs that share a packing differ only in "
                        "their Langevin noise, so their spread is the thermal one, not the packing-to-packing one")
    p.add_argument("--steps", type=int, default=None, help="override total_steps of every run [steps of dt]")
    p.add_argument("--output-interval", type=int, default=None, help="override steps between frames")
    p.add_argument("--dt", type=float, default=0.001,
                   help="time step [tau] (paper: 0.001; up to 0.004 benchmarked equivalent at K = 100, see benchmarks/README.md); "
                        "the protocol's step counts are converted so that the simulated times stay the same")
    p.add_argument("--temperature", type=float, default=None,
                   help="kT/epsilon (default 0.02568: 298 K with epsilon = 1 eV)")
    p.add_argument("--friction", type=float, default=0.5, help="Langevin friction [1/tau] (default 0.5)")
    p.add_argument("--bonds", default="harmonic", choices=BOND_KINDS,
                   help="grain bonds: stiff harmonic (default, k = 5000 epsilon/sigma^2) or rigid OpenMM "
                        "constraints (the design card's reference; its solver rebuilt as soft grains bend, see README)")
    p.add_argument("--lj", default="auto", choices=["auto", "plugin", "nonbonded", "custom"],
                   help="LJ kernel: riceomm's C++ GrainPairForce ('plugin': a Verlet list without the "
                        "excluded pairs; Reference/CPU), OpenMM's NonbondedForce ('nonbonded') or "
                        "CustomNonbondedForce ('custom', the design card's); 'auto' (default) takes the "
                        "plugin where it builds, else nonbonded. Identical forces and energies")
    p.add_argument("--bonded", default="auto", choices=["auto", "plugin", "native"],
                   help="kernel of bonds, angles (K) and GrainCore: riceomm's C++ GrainBondedForce "
                        "('plugin', built once with the system C++ compiler; Reference/CPU platforms) or "
                        "OpenMM's own forces ('native'); 'auto' (default) takes the plugin where it builds. "
                        "Identical forces and energies")
    p.add_argument("--integrator", default="auto", choices=["auto", "plugin", "native"],
                   help="Langevin integrator: riceomm's C++ GrainLangevinIntegrator ('plugin': OpenMM's "
                        "LangevinMiddle step with threaded, counter-based random numbers; no constraints) or "
                        "OpenMM's LangevinMiddleIntegrator ('native'); 'auto' (default) takes the plugin "
                        "where it builds and the bonds are not constraints")
    p.add_argument("--only", action="append", default=[], metavar="KEY=VALUE",
                   help="run only the sweep points with this value (e.g. --only K=100 --only K=1000)")
    p.add_argument("--effects", default=None, metavar="FILE.json",
                   help="extra effects added to every run's model after the protocol's [[effects]]: a JSON list "
                        "of effect tables ({'type': NAME, param: value, ...})")
    p.add_argument("--plugin", action="append", default=[], metavar="FILE.py",
                   help="load a file of user effect classes first (repeatable)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_run_protocol)


def _run_protocol(args) -> int:
    if args.list or not args.name:
        print("protocols:", ", ".join(available("protocols")))
        print("systems:  ", ", ".join(available("systems")))
        return 0 if args.list else 2
    kw = {"dt": args.dt, "friction": args.friction, "platform": args.platform, "threads": args.threads,
          "bonds": args.bonds, "lj": args.lj, "bonded": args.bonded, "integrator": args.integrator}
    if args.temperature is not None:
        kw["temperature"] = args.temperature
    engine = EngineSettings(**kw)
    overrides = {}
    if args.steps is not None:
        overrides["total_steps"] = args.steps
    if args.packing_seed is not None:
        overrides["packing_seed"] = args.packing_seed
    if args.output_interval is not None:
        overrides["output_interval"] = args.output_interval
    only = {}
    for item in args.only:
        if "=" not in item:
            raise ValueError(f"--only {item!r} must be KEY=VALUE")
        k, v = item.split("=", 1)
        only.setdefault(k, []).append(float(v))
    load_plugins(args.plugin)
    extra = []
    if args.effects:
        try:
            extra = json.loads(Path(args.effects).read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"--effects {args.effects}: {exc}") from None
        if not isinstance(extra, list):
            raise ValueError(f"--effects {args.effects}: must hold a JSON list of effect tables")
        Model(effects=extra, where=f"--effects {args.effects}")  # named errors before any run
    run_protocol(args.name, scale=args.scale, out_root=Path(args.out), engine=engine, seed=args.seed,
                 overrides=overrides, only=only, progress=not args.no_progress, extra_effects=extra)
    return 0


def _add_sections(sub):
    p = sub.add_parser("sections", help="cross-sections of a run's packing (the paper's Fig. 12)",
                       description="Slices through the periodic cell of a finished run at chosen heights and "
                                   "strains: beads cut by the plane drawn as discs, coloured grain by grain; white "
                                   "is pore, and each slice's pore fraction is printed.")
    p.add_argument("run", help="a run folder (trajectory.h5 and frames.csv), e.g. runs/sim1-quick/K100")
    p.add_argument("--strains", default="0,0.3,0.6", help="engineering strains [1] (nearest frames)")
    p.add_argument("--heights", default="0.15,0.3,0.45",
                   help="slice heights as fractions of the box height (a run that stacked copies along z "
                        "holds them all: in a 2-copy box 0.25 and 0.75 show the same layer)")
    p.add_argument("--out", default=None, help="PNG (default: RUN/sections.png)")
    p.set_defaults(func=_run_sections)


def _run_sections(args) -> int:
    def floats(text, what, lo, hi):
        try:
            vals = [float(x) for x in text.split(",") if x.strip()]
        except ValueError:
            raise ValueError(f"--{what} {text!r}: comma-separated numbers expected") from None
        if not vals or any(not lo <= v <= hi for v in vals):
            raise ValueError(f"--{what} {text!r}: values in [{lo}, {hi}] expected")
        return vals

    strains, heights = floats(args.strains, "strains", 0.0, 1.0), floats(args.heights, "heights", 0.0, 1.0)
    out = Path(args.out) if args.out else Path(args.run) / "sections.png"
    for r in run_sections(args.run, strains, heights, out):
        print(f"strain {r['strain']:.3f}, z {r['z [sigma]']:.2f} sigma: pore fraction {r['porosity']:.3f}")
    print(f"wrote {out}")
    return 0


def _add_contacts(sub):
    p = sub.add_parser("contacts", help="contact areas between grains per frame of a run (the paper's Fig. 5)",
                       description="Per frame of a finished run: the touching grain pairs and their contact areas "
                                   "(the patch of each grain's beads within the contact distance of the other, "
                                   "times the area one bead stands for; riceomm.analysis.contacts), per pair and "
                                   "per grain, in sigma^2 and in mm^2 through the grain's Table 1 length (the "
                                   "run's grain, from its run.json).")
    p.add_argument("run", help="a run folder (run.json, trajectory.h5, frames.csv), e.g. runs/sim1-quick/K100")
    p.add_argument("--out", default=None, help="CSV (default: RUN/contact_areas.csv)")
    p.set_defaults(func=_run_contacts)


def _run_contacts(args) -> int:
    info = Path(args.run) / "run.json"
    try:
        grain = GrainSpec.from_dict(json.loads(info.read_text())["config"]["grain"])
    except FileNotFoundError:
        raise ValueError(f"{args.run}: no run.json (a run folder of `python -m riceomm protocol`)") from None
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ValueError(f"{info}: no readable config.grain ({exc})") from None
    sigma_mm = sigma_mm_for(grain)
    df = run_contact_areas(args.run, sigma_mm=sigma_mm, bond_length=grain.bond_length)
    out = Path(args.out) if args.out else Path(args.run) / "contact_areas.csv"
    df.to_csv(out, index=False)
    last = df.iloc[-1]
    print(f"{len(df)} frames; last (strain {last['strain']:.3f}): {int(last['n_contacts'])} contacts, "
          f"{last['contact_area_per_pair [mm^2]']:.3g} mm^2 per pair, {last['contact_area_per_grain [mm^2]']:.3g} "
          f"mm^2 per grain (sigma = {sigma_mm:.4g} mm); wrote {out}")
    return 0


def _park(args) -> int:
    manifest = park(args.src, args.to)  # exit 1 where a run's files are damaged (not a run just begun)
    return 1 if any(why != NO_CHECKPOINT for why in manifest["not_parked"].values()) else 0


def _unpark(args) -> int:
    unpark(args.src, args.to)
    return 0


def _add_parking(sub):
    p = sub.add_parser("park", help="copy the resumable state of runs (no trajectories) into a small folder",
                       description="Copy run.json, frames.csv, the checkpoint and the effects' state of every run "
                                   "under SRC (a run or sweep folder), and its packings, to DEST (replaced; with "
                                   "parked.json, their checksums): small enough for a git repository, so that long "
                                   "runs outlive a machine. Trajectories are left behind. `unpark` brings them back.")
    p.add_argument("src", help="a run folder or a sweep folder")
    p.add_argument("--to", required=True, help="the folder to write (outside SRC)")
    p.set_defaults(func=_park)
    p = sub.add_parser("unpark", help="restore parked runs into a run or sweep folder, to resume them",
                       description="Check every checksum of a folder written by `park`, then restore its runs and "
                                   "packings under DEST (a run dest already holds at least as far along is kept). "
                                   "Run the same sweep or protocol into DEST to resume: the unfinished runs go on "
                                   "from their checkpoints, their trajectories from the resumed frame on.")
    p.add_argument("src", help="a folder written by `python -m riceomm park`")
    p.add_argument("--to", required=True, help="the run or sweep folder to restore into")
    p.set_defaults(func=_unpark)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m riceomm",
                                     description="riceomm: coarse-grained dynamics of rice-ball grain packing.")
    parser.add_argument("--version", action="version", version=f"riceomm {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    _add_protocol(sub)
    _add_sections(sub)
    _add_contacts(sub)
    _add_parking(sub)
    register_measurements(sub)
    register_compare(sub)
    register_effects(sub)
    register_diagnose(sub)
    register_calibrate(sub)
    register_synth(sub)
    register_blind(sub)
    register_sweep(sub)
    register_bench(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (ValueError, SimulationBlewUpError, RunFailedError, MeasurementFileError) as exc:
        print(f"riceomm {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a missing file, a full disk, a folder that cannot be written
        where = f" ({exc.filename})" if exc.filename and str(exc.filename) not in str(exc) else ""
        print(f"riceomm {args.command}: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"riceomm {args.command}: interrupted; rerun the same command to resume from the checkpoint",
              file=sys.stderr)
        return 130
