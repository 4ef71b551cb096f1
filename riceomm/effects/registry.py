"""Where effects come from: riceomm's own, a user's file (``--plugin F.py``) or an installed package
(entry-point group ``riceomm.effects``). A name is one class: a second class of the same name is an
error naming both sources."""

from __future__ import annotations

import hashlib
import importlib.util
import sys
from importlib import metadata
from pathlib import Path

ENTRY_POINT_GROUP = "riceomm.effects"

_TYPES: dict[str, type] = {}
_SOURCES: dict[type, str] = {}
_LOADING: list[str] = []  # the source being loaded (file or package), for classes it defines
_FILES: dict[Path, object] = {}
_ENTRY_POINTS_LOADED = False


class PluginError(ValueError):
    """A plugin file or package could not be loaded, or defines a name that is taken."""


def _source(cls) -> str:
    if _LOADING:
        return _LOADING[-1]
    mod = cls.__module__
    if mod == "riceomm" or mod.startswith("riceomm."):
        return "built-in"
    f = getattr(sys.modules.get(mod), "__file__", None)
    return f"module {mod}" + (f" ({f})" if f else "")


def register(cls) -> None:
    """Register an Effect subclass under its class name (called by ``Effect.__init_subclass__``)."""
    name, src = cls.__name__, _source(cls)
    old = _TYPES.get(name)
    if old is not None and old is not cls:
        raise PluginError(f"effect name {name!r} is defined twice: by {_SOURCES[old]} and by {src}; "
                          "rename one of the classes")
    _TYPES[name] = cls
    _SOURCES[cls] = src


def source_of(cls) -> str:
    return _SOURCES.get(cls, "unregistered")


def load_plugin(path) -> object:
    """Import a user's effects file once (its Effect subclasses register); returns the module."""
    p = Path(path).expanduser().resolve()
    if p in _FILES:
        return _FILES[p]
    if not p.is_file() or p.suffix != ".py":
        raise PluginError(f"--plugin {path}: no such Python file")
    name = "riceomm_plugin_" + hashlib.sha1(str(p).encode()).hexdigest()[:10]
    spec = importlib.util.spec_from_file_location(name, p)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    _LOADING.append(f"file {p}")
    try:
        spec.loader.exec_module(module)
    except PluginError:
        sys.modules.pop(name, None)
        raise
    except Exception as exc:  # a user's file: report, do not crash
        sys.modules.pop(name, None)
        raise PluginError(f"--plugin {path}: {type(exc).__name__}: {exc}") from None
    finally:
        _LOADING.pop()
    _FILES[p] = module
    return module


def loaded_plugin_files() -> list[str]:
    """The plugin files loaded in this process (a worker of a sweep loads the same)."""
    return [str(p) for p in _FILES]


def load_plugins(paths) -> None:
    for p in paths or ():
        load_plugin(p)


def load_entry_points() -> None:
    """Import every installed package's ``riceomm.effects`` entry points (once)."""
    global _ENTRY_POINTS_LOADED
    if _ENTRY_POINTS_LOADED:
        return
    _ENTRY_POINTS_LOADED = True
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        dist = getattr(ep, "dist", None)
        _LOADING.append(f"package {dist.name if dist else ep.value} (entry point {ep.name})")
        try:
            ep.load()
        except PluginError:
            raise
        except Exception as exc:
            raise PluginError(f"entry point {ep.name} = {ep.value} of group {ENTRY_POINT_GROUP}: "
                              f"{type(exc).__name__}: {exc}") from None
        finally:
            _LOADING.pop()


def available() -> dict[str, type]:
    """Every registered effect type by name (built-ins, loaded files, installed packages)."""
    load_entry_points()
    return dict(sorted(_TYPES.items()))


def get(name, where: str = "effect") -> type:
    types = available()
    if name not in types:
        raise ValueError(f"{where}: effect type={name!r} is unknown; known: {', '.join(types)} "
                         "(a user's effect: --plugin FILE.py, or plugins = [...] in a protocol file)")
    return types[name]
