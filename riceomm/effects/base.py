"""Effect base class: parameter declaration, validation, serialisation, live strength."""

from __future__ import annotations

import math
from typing import ClassVar

EFFECT_TYPES: dict[str, type] = {}


def check_number(name: str, value, *, low=None, high=None, low_open=False, high_open=False) -> float:
    """Return ``float(value)`` or raise ValueError naming the parameter, its value and the allowed range."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={value!r} is not a number") from None
    if math.isnan(x) or math.isinf(x):
        raise ValueError(f"{name}={value!r} must be finite")
    bad_low = low is not None and (x <= low if low_open else x < low)
    bad_high = high is not None and (x >= high if high_open else x > high)
    if bad_low or bad_high:
        lo = "-inf" if low is None else f"{low}"
        hi = "inf" if high is None else f"{high}"
        rng = f"{'(' if low_open or low is None else '['}{lo}, {hi}{')' if high_open or high is None else ']'}"
        raise ValueError(f"{name}={value!r} is outside {rng}")
    return x


class Effect:
    """A physical term of the model.

    Subclasses declare ``parameters`` (name -> (default, docstring with unit)) and implement
    ``_validate`` and ``add_to``. ``group`` is the OpenMM force group of the effect's forces, so
    energies can be split per effect.

    Pairwise bead-bead effects also set ``pairwise = True`` and implement
    ``pair_energy_force(r)``; the grain-level virial stress is assembled from them. Effects that
    act only inside a grain set ``intra_grain = True``: they cancel in the grain-level stress.
    """

    parameters: ClassVar[dict[str, tuple]] = {}
    group: ClassVar[int] = 0
    pairwise: ClassVar[bool] = False
    intra_grain: ClassVar[bool] = False

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        EFFECT_TYPES[cls.__name__] = cls

    def __init__(self, strength: float = 1.0, **params):
        unknown = set(params) - set(self.parameters)
        if unknown:
            raise ValueError(f"{type(self).__name__}: unknown parameter(s) {sorted(unknown)}; "
                             f"known: {sorted(self.parameters)}")
        values = {k: params.get(k, default) for k, (default, _doc) in self.parameters.items()}
        self.params = self._validate(values)
        self.strength = check_number(f"{type(self).__name__}.strength", strength, low=0.0)
        self._forces = []

    def _validate(self, values: dict) -> dict:
        return values

    def __getitem__(self, key):
        return self.params[key]

    def add_to(self, system, model) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def set_strength(self, context, value: float) -> None:
        """Scale the effect in a live Context (0 = off exactly)."""
        raise NotImplementedError

    def to_dict(self) -> dict:
        return {"type": type(self).__name__, **self.params, "strength": self.strength}

    def __repr__(self):
        args = ", ".join(f"{k}={v!r}" for k, v in self.params.items())
        return f"{type(self).__name__}({args})"


def effect_from_dict(d: dict) -> Effect:
    """Rebuild an effect written by :meth:`Effect.to_dict`."""
    d = dict(d)
    name = d.pop("type", None)
    if name not in EFFECT_TYPES:
        raise ValueError(f"effect type={name!r} is unknown; known: {sorted(EFFECT_TYPES)}")
    return EFFECT_TYPES[name](**d)
