"""Declarative protocols (``protocols/*.toml``) and systems (``systems/*.toml``), and their sweeps.

A protocol file names a system, the parameters of every run (``[run]``), a sweep (``[sweep]``:
a product of lists, or ``mode = "zip"`` for lists taken together) and reduced scales
(``[scale.NAME]``: overrides of the system, the run parameters and optionally the sweep).
Extra effects of the model are an ``[[effects]]`` array of tables (``type = "NAME"`` and the
effect's parameters); ``plugins = ["my_effects.py"]`` (paths relative to the protocol file) loads
a user's effect classes first. The base model's K, epsilon and cutoff are run (or swept) parameters,
and so is any parameter of an effect in ``[[effects]]``, as ``"Type.param"`` (``"SoftSurfaceLayer.A" =
[1.0, 2.0]``, or ``"LoadHistoryAdhesion.strength"``; the first effect of that type).
"""

from __future__ import annotations

import tomllib
from dataclasses import replace
from pathlib import Path

from ..effects import Model, load_plugins
from ..engine import EngineSettings
from ..model.grain import GrainSpec
from ..model.packing import PackingSpec
from .compression import CompressionSpec, RunConfig
from .design import Design, DesignError, point_label

REPO_ROOT = Path(__file__).resolve().parents[2]

#: The base model's parameters (a Model's), in [run] or [sweep].
MODEL_KEYS = {"K", "epsilon", "cutoff"}
#: ``seed`` keys the Langevin noise and, unless ``packing_seed`` is given, the packing too.
RUN_KEYS = MODEL_KEYS | {"seed", "packing_seed", "packing_K", "packing_epsilon"}
#: Top-level keys of a protocol file.
TOP_KEYS = {"name", "title", "figure", "kind", "system", "description", "run", "sweep", "scale", "effects", "plugins"}
COMPRESSION_KEYS = set(CompressionSpec.__dataclass_fields__)
PACKING_KEYS = {"free_volume"}
#: Time step [tau] the step counts of protocol files are written for (the paper's). A run at another
#: dt gets step counts scaled so that the same simulated times come out (frames, rescales, end).
PROTOCOL_DT = 0.001
STEP_KEYS = ("total_steps", "output_interval", "rescale_interval")
UNITS = {"K": "epsilon/rad^2", "epsilon": "epsilon", "cutoff": "sigma", "free_volume": "",
         "compression_rate": "1/tau", "total_steps": "steps", "output_interval": "steps"}


class ProtocolError(DesignError):
    """A protocol or system file is missing or malformed."""


def search_dirs(kind: str) -> list[Path]:
    """Folders searched for ``protocols`` or ``systems`` files: ./kind, then the source tree's."""
    dirs = [Path.cwd() / kind, REPO_ROOT / kind]
    return [d for i, d in enumerate(dirs) if d.is_dir() and d not in dirs[:i]]


def available(kind: str) -> list[str]:
    return sorted({p.stem for d in search_dirs(kind) for p in d.glob("*.toml")})


def find_file(kind: str, name: str) -> Path:
    p = Path(name)
    if p.suffix == ".toml" and p.exists():
        return p
    for d in search_dirs(kind):
        if (d / f"{name}.toml").exists():
            return d / f"{name}.toml"
    raise ProtocolError(f"{kind[:-1]} {name!r} not found; available: {', '.join(available(kind)) or 'none'} "
                        f"(searched {', '.join(map(str, search_dirs(kind))) or 'no folders'})")


def _read(path: Path) -> dict:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ProtocolError(f"{path}: TOML syntax error: {exc}") from None
    except UnicodeDecodeError:
        raise ProtocolError(f"{path}: not a UTF-8 text file (a TOML protocol or system file is text)") from None
    except OSError as exc:
        raise ProtocolError(f"{path}: cannot be read ({exc.strerror or exc})") from None


#: Tables of a system file.
SYSTEM_KEYS = {"description", "grain", "packing"}


def load_system(name: str) -> tuple[GrainSpec, PackingSpec]:
    path = find_file("systems", name)
    d = _read(path)
    unknown = set(d) - SYSTEM_KEYS
    if unknown:
        raise ProtocolError(f"{path}: unknown key(s) or table(s) {sorted(unknown)}; known: {sorted(SYSTEM_KEYS)}")
    for table in ("grain", "packing"):
        if not isinstance(d.get(table, {}), dict):
            raise ProtocolError(f"{path}: [{table}] must be a table")
    try:
        grain = GrainSpec(**d.get("grain", {}))
        packing = PackingSpec.from_dict(d.get("packing", {}))
    except TypeError as exc:
        raise ProtocolError(f"{path}: {str(exc).replace('__init__()', 'table')}") from None
    except ValueError as exc:
        raise ProtocolError(f"{path}: {exc}") from None
    return grain, packing


def _seed(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"{name}={value!r} must be an integer >= 0")
    return value


class Protocol:
    """A sweep of compression runs read from a protocol file."""

    def __init__(self, name: str, scale: str = "full"):
        self.path = find_file("protocols", name)
        d = _read(self.path)
        unknown_top = set(d) - TOP_KEYS
        if unknown_top:
            raise ProtocolError(f"{self.path}: unknown key(s) or table(s) {sorted(unknown_top)}; known: {sorted(TOP_KEYS)}")
        plugins = d.get("plugins", [])
        if not isinstance(plugins, list) or not all(isinstance(x, str) for x in plugins):
            raise ProtocolError(f"{self.path}: plugins={plugins!r} must be a list of file names")
        self.plugins = [str((self.path.parent / x).resolve()) for x in plugins]
        load_plugins(self.plugins)
        effects = d.get("effects", [])
        if not isinstance(effects, list):
            raise ProtocolError(f"{self.path}: effects must be an array of tables ([[effects]])")
        self.effects = effects
        Model(effects=effects, where=f"{self.path} [[effects]]")  # validates the effects before any run
        self.name = d.get("name", self.path.stem)
        self.title = d.get("title", self.name)
        self.figure = d.get("figure", "")
        self.kind = d.get("kind", "compression")  # or a virtual lab test (riceomm.virtual.registry)
        scales = d.get("scale", {})
        if scale != "full" and scale not in scales:
            raise ProtocolError(f"scale={scale!r} is not defined in {self.path}; "
                                f"choose one of: full, {', '.join(scales)}")
        self.scale = scale
        over = dict(scales.get(scale, {})) if scale != "full" else {}
        self.system = over.pop("system", d.get("system"))
        sweep = over.pop("sweep", d.get("sweep", {}))
        self.run_params = {**d.get("run", {}), **over}
        self.design = Design(sweep, str(self.path))
        self.sweep = dict(self.design.params)
        self.mode = self.design.mode
        unknown = {k for k in set(self.run_params) | set(self.sweep) if "." not in k}
        unknown -= RUN_KEYS | COMPRESSION_KEYS | PACKING_KEYS
        if unknown and self.kind == "compression":
            raise ProtocolError(f"{self.path}: unknown parameter(s) {sorted(unknown)}")
        if self.kind == "compression":
            if not isinstance(self.system, str) or not self.system:
                raise ProtocolError(f"{self.path}: missing required key system = \"NAME\" (a systems/*.toml name "
                                    f"or file: the grains and the packing), e.g. system = \"paper27\"")
            absent = [k for k in ("K", "epsilon", "cutoff") if k not in self.run_params and k not in self.sweep]
            if absent:
                raise ProtocolError(f"{self.path}: missing required parameter(s) {absent} of the model in [run] or "
                                    f"[sweep] (the paper's: K = 100.0, epsilon = 1.0, cutoff = 2.5)")
        for point in self.points():  # every point's model is valid before any run
            self.model({**self.run_params, **point})

    def points(self) -> list[dict]:
        """The sweep's points (grid, list or space-filling design; see riceomm.protocols.design)."""
        return self.design.points()

    def configs(self, engine: EngineSettings, seed: int | None = None, overrides: dict | None = None):
        """One RunConfig per sweep point; ``overrides`` (e.g. total_steps, in steps of the engine's dt)
        win over the file. The file's step counts are at :data:`PROTOCOL_DT` and are converted to
        the engine's dt, so that a run at a larger dt covers the same simulated times."""
        grain, packing = load_system(self.system)
        out = []
        ratio = PROTOCOL_DT / engine.dt
        for point, point_seed in self.run_points(seed):
            params = {**self.run_params, **point}
            if point_seed is not None:
                params["seed"] = point_seed
            if abs(ratio - 1.0) > 1e-12:
                params.setdefault("rescale_interval", CompressionSpec.rescale_interval)
                for k in STEP_KEYS:
                    if k in params:
                        params[k] = max(1, int(round(params[k] * ratio)))
            params.update(overrides or {})
            if seed is not None:
                params["seed"] = seed
            label = point_label(point) + (f"_seed{point_seed}" if point_seed is not None and seed is None else "")
            try:
                pk = replace(packing, free_volume=params.pop("free_volume", packing.free_volume),
                             seed=_seed(params.pop("packing_seed", params.get("seed", packing.seed)), "packing_seed"))
                comp = CompressionSpec(**{k: params[k] for k in COMPRESSION_KEYS if k in params})
                model = self.model(params, label)
                run = {k: params[k] for k in RUN_KEYS - MODEL_KEYS if k in params}
                run.setdefault("seed", packing.seed)
                run["seed"] = _seed(run["seed"], "seed")
                out.append(RunConfig(name=label, model=model, grain=grain, packing=pk, compression=comp,
                                     engine=engine, **run))
            except ProtocolError:
                raise
            except (ValueError, TypeError) as exc:
                raise ProtocolError(f"{self.path} (point {label}): {exc}") from None
        return out

    def run_points(self, seed: int | None = None) -> list[tuple[dict, int | None]]:
        """(point, replicate seed or None) of every run, in the order of :meth:`configs`; a ``seed``
        given by the caller replaces the file's replicate seeds (one run per point)."""
        if seed is not None:
            return [(p, None) for p in self.points()]
        return self.design.seeded_points(None)

    def add_effects(self, effects, where: str) -> None:
        """Append effect tables to the protocol's [[effects]] (validated)."""
        if effects:
            Model(effects=effects, where=where)
            self.effects = list(self.effects) + list(effects)

    def model(self, params: dict, label: str = "") -> Model:
        """The Model of one sweep point: the file's [[effects]] with the point's ``Type.param`` values, and
        its K, epsilon, cutoff; those keys are removed from ``params``."""
        where = f"{self.path}" + (f" (point {label})" if label else "")
        base = {k: params.pop(k) for k in list(params) if k in MODEL_KEYS}
        effects = [dict(e) if isinstance(e, dict) else e for e in self.effects]
        for key in [k for k in list(params) if "." in k]:
            typ, _, name = key.partition(".")
            value = params.pop(key)
            target = next((e for e in effects if isinstance(e, dict) and e.get("type") == typ), None)
            if target is None:
                raise ProtocolError(f"{where}: {key!r} sets a parameter of {typ!r}, which is not in [[effects]] "
                                    f"(there: {[e.get('type') for e in effects if isinstance(e, dict)] or 'none'})")
            target[name] = value
        return Model(effects=effects, where=where, **base)

    def point_params(self, seed=None, overrides=None) -> list[tuple[str, dict]]:
        """(label, parameters) of each sweep point, for protocols that are not compressions."""
        out = []
        for point in self.points():
            params = {**self.run_params, **point, **(overrides or {})}
            if seed is not None:
                params["seed"] = seed
            if self.design.seeds is not None:
                params["seeds"] = list(self.design.seeds)
            out.append((point_label(point), params))
        return out

    def swept_label(self) -> str:
        keys = [k for k in self.sweep if k not in ("total_steps", "output_interval")]
        return ", ".join(f"{k} [{UNITS.get(k, '')}]" if UNITS.get(k) else k for k in keys) or "run"
