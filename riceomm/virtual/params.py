"""The one validator of a virtual test's parameters (``PARAMS`` tables: name -> (default, unit, meaning))."""

from __future__ import annotations

import numpy as np

from ..effects.base import check_number


def resolve(table: dict, params: dict, kind: str, positive=()) -> dict:
    """The test's parameters: defaults of ``table`` updated by ``params``, checked.

    Unknown names raise ValueError listing the known ones; numbers must be finite, integers
    integral (from an int default), names in ``positive`` > 0.
    """
    unknown = sorted(set(params) - set(table))
    if unknown:
        raise ValueError(f"virtual test {kind!r}: unknown parameter(s) {unknown}; known: {sorted(table)}")
    out = {}
    for name, (default, unit, _doc) in table.items():
        v = params.get(name, default)
        u = f" {unit}" if unit else ""
        if isinstance(default, bool):
            if not isinstance(v, bool):
                raise ValueError(f"{kind}: {name}={v!r} must be true or false")
        elif isinstance(default, int):
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or int(v) != v:
                raise ValueError(f"{kind}: {name}={v!r}{u} must be an integer")
            v = int(v)
        elif isinstance(default, float) or (default is None and v is not None):
            v = check_number(f"{kind}: {name}", v)
        if name in positive and v is not None and not v > 0:
            raise ValueError(f"{kind}: {name}={v!r}{u} must be > 0")
        out[name] = v
    return out
