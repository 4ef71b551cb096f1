"""``python -m riceomm effects``: every registered effect with its parameters; and the model options
(--K, --epsilon, --cutoff, --effects, --plugin) of every command that builds a Model."""

from __future__ import annotations

import json
from pathlib import Path

from .model import Model
from .registry import available, load_plugins


def add_model_arguments(p) -> None:
    """--K, --epsilon, --cutoff, --effects, --plugin: the options of every command that builds a Model."""
    p.add_argument("--K", type=float, default=None, help="bond-angle stiffness [epsilon/rad^2] (default 100)")
    p.add_argument("--epsilon", type=float, default=None, help="LJ well depth [epsilon] (default 1)")
    p.add_argument("--cutoff", type=float, default=None, help="LJ cutoff [sigma] (default 2.5)")
    p.add_argument("--effects", default=None, metavar="FILE.json",
                   help="extra effects: a JSON list of effect tables ({'type': NAME, param: value, ...}), "
                        "or a model table {'K': .., 'epsilon': .., 'cutoff': .., 'effects': [...]}")
    p.add_argument("--plugin", action="append", default=[], metavar="FILE.py",
                   help="load a file of user effect classes first (repeatable)")


def model_from_args(args) -> Model:
    """The Model of the command line: --effects file, then --K/--epsilon/--cutoff over it."""
    load_plugins(args.plugin)
    d = {}
    if args.effects:
        path = Path(args.effects)
        try:
            d = json.loads(path.read_text())
        except FileNotFoundError:
            raise ValueError(f"--effects {path}: no such file") from None
        except json.JSONDecodeError as exc:
            raise ValueError(f"--effects {path}: not JSON ({exc})") from None
        d = {"effects": d} if isinstance(d, list) else d
        model = Model.from_dict(d, where=f"--effects {path}")
    else:
        model = Model()
    over = {k: getattr(args, k) for k in ("K", "epsilon", "cutoff") if getattr(args, k) is not None}
    return model.replace(where="command line (--K/--epsilon/--cutoff)", **over) if over else model


def register(sub):
    p = sub.add_parser("effects", help="list every effect (built-in, plugin file, installed package)",
                       description="List every registered effect: its parameters (name, unit, bounds, default), "
                                   "one line of physics, the observables it is expected to move and in which "
                                   "direction, how it enters the stress, and where it comes from.")
    p.add_argument("--plugin", action="append", default=[], metavar="FILE.py", help="load a user's effects file")
    p.add_argument("--format", default="text", choices=["text", "json"])
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    load_plugins(args.plugin)
    rows = [cls.describe() for cls in available().values()]
    if args.format == "json":
        print(json.dumps(rows, indent=1))
        return 0
    for d in rows:
        print(f"{d['name']}  [{d['source']}]\n  {d['physics']}")
        for name, p in d["parameters"].items():
            print(f"    {name} = {p['default']:g} [{p['unit']}] in {p['bounds']}: {p['doc']}")
        if d["moves"]:
            print("  moves: " + ", ".join(f"{k} {v}" for k, v in d["moves"].items()))
        rng = d["plausible_strength"]
        print(f"  plausible strength: {'not stated' if rng is None else f'{rng[0]:g} ... {rng[1]:g} x defaults'}")
        print(f"  stress: {d['stress']}\n  integration: {d['integration']}\n")
    return 0
