"""The one validator of a virtual test's parameters (``PARAMS``: name -> :class:`riceomm.effects.Parameter`)."""

from __future__ import annotations

from ..effects import Parameter


def resolve(table: dict[str, Parameter], params: dict, kind: str) -> dict:
    """The test's parameters: defaults of ``table`` updated by ``params``, each checked by its
    :class:`Parameter` (type of the default, bounds); unknown names raise ValueError listing the known."""
    unknown = sorted(set(params) - set(table))
    if unknown:
        raise ValueError(f"virtual test {kind!r}: unknown parameter(s) {unknown}; known: {sorted(table)}")
    return {name: p.check(f"{kind}: {name}", params.get(name, p.default)) for name, p in table.items()}
