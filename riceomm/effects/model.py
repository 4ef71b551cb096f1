"""The model under simulation: the paper's three base effects and an ordered list of extra effects.

One object carries the physics everywhere (compression runs, every virtual test, the physical-scale
calibration, sweeps, protocol files, ``run.json``) and names it by a stable hash for every cache key.
"""

from __future__ import annotations

import hashlib
import json

from .adhesion import LJAdhesion
from .base import Effect, effect_from_dict
from .core import GrainCore
from .hardness import GrainHardness

#: Force groups handed to extra effects, in model order (0-9 and 30-31 are the base's and apparatus').
EXTRA_GROUPS = tuple(range(10, 30))
#: The base parameters: name -> (effect type, its parameter).
BASE_PARAMETERS = {"K": (GrainHardness, "K"), "epsilon": (LJAdhesion, "epsilon"), "cutoff": (LJAdhesion, "cutoff")}
KEYS = set(BASE_PARAMETERS) | {"effects"}


class Model:
    """Base parameters (K [epsilon/rad^2], epsilon [epsilon], cutoff [sigma]) and extra effects.

    Parameters
    ----------
    K, epsilon, cutoff : float
        The paper's hardness, adhesion and LJ cut-off (defaults and bounds: ``GrainHardness``,
        ``LJAdhesion``).
    effects : sequence of Effect or dict
        Extra effects, in order; dicts as written by ``Effect.to_dict`` (``{"type": NAME, ...}``).
    where : str
        Names the source (file, option) in error messages.
    """

    def __init__(self, K=None, epsilon=None, cutoff=None, effects=(), where: str = "model"):
        values = {"K": K, "epsilon": epsilon, "cutoff": cutoff}
        for name, (cls, pname) in BASE_PARAMETERS.items():
            p = cls.parameters[pname]
            values[name] = p.default if values[name] is None else p.check(f"{where}: {name}", values[name])
        self.K, self.epsilon, self.cutoff = values["K"], values["epsilon"], values["cutoff"]
        if isinstance(effects, (dict, str)) or not hasattr(effects, "__iter__"):
            raise ValueError(f"{where}: effects={effects!r} must be a list of effect tables")
        self.extra = [e.to_dict() if isinstance(e, Effect) else
                      effect_from_dict(e, f"{where}: effects[{n}]").to_dict() for n, e in enumerate(effects)]
        if len(self.extra) > len(EXTRA_GROUPS):
            raise ValueError(f"{where}: {len(self.extra)} extra effects; at most {len(EXTRA_GROUPS)} fit the force groups")
        self.effects()  # names and groups resolve

    # ---- the effects ------------------------------------------------------------------------------
    def base_effects(self) -> list[Effect]:
        return [GrainHardness(K=self.K), GrainCore(), LJAdhesion(epsilon=self.epsilon, cutoff=self.cutoff)]

    def effects(self) -> list[Effect]:
        """Fresh effect objects: the base three, then the extras, each with its own force group and
        Context-parameter prefix (a second effect of one type gets ``<prefix>2``)."""
        out = self.base_effects()
        taken = {e.prefix for e in out}
        for n, d in enumerate(self.extra):
            e = effect_from_dict(d, f"effects[{n}]")
            prefix, k = e.prefix, 2
            while prefix in taken:
                prefix, k = f"{e.prefix}{k}", k + 1
            e.prefix, e.group = prefix, EXTRA_GROUPS[n]
            taken.add(prefix)
            out.append(e)
        return out

    @property
    def max_cutoff(self) -> float:
        """Largest range [sigma] of any inter-grain effect: the box must stay above twice it."""
        return max(e.cutoff for e in self.effects() if e.cutoff is not None)

    def names(self) -> list[str]:
        return [type(e).__name__ for e in self.effects()]

    def _vanishing(self, water_ratio: float) -> list[bool]:
        """Per extra effect: whether it adds nothing for grains of ``water_ratio`` (:meth:`Effect.vanishes_for`)."""
        return [e.vanishes_for(float(water_ratio)) for e in self.effects()[len(self.base_effects()):]]

    def vanishing_for(self, water_ratio: float) -> list[str]:
        """Names of the extra effects that add nothing for grains of ``water_ratio`` [1], in model order."""
        return [d["type"] for d, gone in zip(self.extra, self._vanishing(water_ratio)) if gone]

    def acting_for(self, water_ratio: float) -> "Model":
        """This model without the extra effects that add nothing for grains of ``water_ratio`` [1]: the
        model a run at that water ratio simulates (the same run bit for bit), so that models differing
        only there share their runs. The model itself where none vanishes."""
        keep = [d for d, gone in zip(self.extra, self._vanishing(water_ratio)) if not gone]
        return self if len(keep) == len(self.extra) else self.replace(effects=keep)

    # ---- records -----------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {"K": self.K, "epsilon": self.epsilon, "cutoff": self.cutoff, "effects": [dict(d) for d in self.extra]}

    @classmethod
    def from_dict(cls, d, where: str = "model") -> "Model":
        if not isinstance(d, dict):
            raise ValueError(f"{where}: {d!r} is not a model table")
        unknown = set(d) - KEYS
        if unknown:
            raise ValueError(f"{where}: unknown key(s) {sorted(unknown)}; known: {sorted(KEYS)}")
        return cls(d.get("K"), d.get("epsilon"), d.get("cutoff"), d.get("effects", ()), where=where)

    def key(self) -> str:
        """Stable hash of the model (12 hex digits): equal models, equal keys."""
        return hashlib.sha1(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:12]

    def replace(self, where: str = "model", **kw) -> "Model":
        d = self.to_dict()
        unknown = set(kw) - KEYS
        if unknown:
            raise ValueError(f"{where}: unknown key(s) {sorted(unknown)}; known: {sorted(KEYS)}")
        d.update(kw)
        return Model.from_dict(d, where=where)

    def with_effects(self, *effects) -> "Model":
        """This model with more extra effects appended."""
        return self.replace(effects=self.extra + [e.to_dict() if isinstance(e, Effect) else e for e in effects])

    def __eq__(self, other):
        return isinstance(other, Model) and self.to_dict() == other.to_dict()

    def __hash__(self):
        return hash(self.key())

    def __repr__(self):
        extra = ", ".join(d["type"] for d in self.extra)
        return f"Model(K={self.K:g}, epsilon={self.epsilon:g}, cutoff={self.cutoff:g}" + \
            (f", effects=[{extra}])" if extra else ")")
