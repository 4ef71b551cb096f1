"""Effect base class: parameters declared once (unit, bounds, default), a live strength, a force group,
a stress role, optional state updated during a run; registration of every concrete effect."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from . import registry


def check_number(name: str, value, *, low=None, high=None, low_open=False, high_open=False) -> float:
    """Return ``float(value)`` or raise ValueError naming the parameter, its value and the allowed range."""
    if isinstance(value, bool):
        raise ValueError(f"{name}={value!r} is not a number")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={value!r} is not a number") from None
    if math.isnan(x) or math.isinf(x):
        raise ValueError(f"{name}={value!r} must be finite")
    bad_low = low is not None and (x <= low if low_open else x < low)
    bad_high = high is not None and (x >= high if high_open else x > high)
    if bad_low or bad_high:
        raise ValueError(f"{name}={value!r} is outside {interval(low, high, low_open, high_open)}")
    return x


def interval(low=None, high=None, low_open=False, high_open=False) -> str:
    """The interval as text, e.g. ``[0, inf)``."""
    lo = "-inf" if low is None else f"{low:g}"
    hi = "inf" if high is None else f"{high:g}"
    return f"{'(' if low_open or low is None else '['}{lo}, {hi}{')' if high_open or high is None else ']'}"


@dataclass(frozen=True)
class Parameter:
    """One declared parameter: default, unit, meaning and physical bounds (the one declaration style)."""

    default: float
    unit: str
    doc: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False

    def check(self, name: str, value):
        """``value`` checked against the type of the default (bool, int, float; None: optional) and the bounds."""
        u = f" [{self.unit}]" if self.unit and self.unit != "1" else ""
        if isinstance(self.default, bool):
            if not isinstance(value, bool):
                raise ValueError(f"{name}={value!r} must be true or false")
            return value
        if value is None and self.default is None:
            return None
        x = check_number(name, value, low=self.low, high=self.high, low_open=self.low_open,
                         high_open=self.high_open)
        if isinstance(self.default, int):
            if int(x) != x:
                raise ValueError(f"{name}={value!r}{u} must be an integer")
            return int(x)
        return x

    def describe(self) -> dict:
        return {"default": self.default, "unit": self.unit or "1", "bounds": interval(self.low, self.high,
                                                                                      self.low_open, self.high_open),
                "doc": self.doc}


#: Stress roles: how an effect enters the grain-level stress (``riceomm.analysis.stress``).
STRESS_ROLES = {
    "intra": "acts inside a grain only: cancels in the grain-level stress",
    "pair": "pairwise in r: the pair formula sum R f with pair_energy_force(r)",
    "general": "any other conservative inter-grain form: -dU/d(strain) under an affine strain of the grain "
               "centres, evaluated on the live Context (central difference)",
    "dissipative": "velocity-dependent pair force: the effect's own sum R f (Effect.virial)",
    "none": "no stress contribution (packing or apparatus helper)",
}


#: The library effects' plausible strengths [x defaults]: each default is set at the magnitude its
#: source suggests (shared/references/loop-and-effects.md); ten times it is the team's prior bound
#: (a stated judgement, not a measurement).
LIBRARY_PLAUSIBLE_STRENGTH = (0.0, 10.0)
#: How an effect may ride on riceomm's C++ GrainBondedForce (riceomm.model.assembly.build_system):
#: "angles" / "cores" (the model's own hardness and core), "own_angles" (a force of its own angles).
PLUGIN_KINDS = (None, "angles", "cores", "own_angles")


class Effect:
    """A physical term of the model.

    A subclass declares ``parameters`` (name -> :class:`Parameter`), ``prefix`` (its Context
    parameters are ``<prefix>_strength``, ...), ``stress_role`` (a key of :data:`STRESS_ROLES`),
    ``physics`` (one line) and ``moves`` (observable -> "+" or "-", expected direction when the
    effect is switched on), and implements ``add_to(system, assembly)`` with :meth:`_own` on each
    force. The base validates parameters, names, groups and the live strength, serialises, and
    registers the class (``register=False`` in the class statement for abstract helpers).

    A model gives each extra effect its own ``group`` (OpenMM force group) and ``prefix``, so two
    effects of one type compose. Effects with state that changes during a run (per contact, bead,
    angle or grain) keep it in ``self.state`` (arrays, first axis grain-major so that a z-stacked
    copy of the system tiles it) and return updaters (OpenMM reporter shape) from :meth:`updaters`.
    """

    parameters: ClassVar[dict[str, Parameter]] = {}
    prefix: ClassVar[str] = "effect"
    group: int = 0
    stress_role: ClassVar[str] = "none"
    physics: ClassVar[str] = ""
    moves: ClassVar[dict[str, str]] = {}
    #: How the effect is integrated: "conservative" (OpenMM forces) or a sentence for others.
    integration: ClassVar[str] = "conservative: OpenMM custom forces, any integrator"
    #: Platforms its forces run on.
    platforms: ClassVar[str] = "Reference, CPU, CUDA, OpenCL (OpenMM custom forces)"
    #: Range of an inter-grain effect [sigma] (None: none); the box must stay above twice it.
    cutoff = None
    #: Strengths [x the defaults] its author holds physical (None: not stated). The diagnosis reports a
    #: candidate whose implied strength lies beyond it, 2 sd included; it never drops one for it.
    plausible_strength: ClassVar[tuple[float, float] | None] = None

    def __init_subclass__(cls, register: bool = True, **kw):
        super().__init_subclass__(**kw)
        if register:
            if cls.stress_role not in STRESS_ROLES:
                raise TypeError(f"{cls.__name__}.stress_role={cls.stress_role!r}; choose one of {sorted(STRESS_ROLES)}")
            rng = cls.plausible_strength
            if rng is not None and not (isinstance(rng, (tuple, list)) and len(rng) == 2
                                        and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in rng)
                                        and 0 <= rng[0] <= rng[1]):
                raise TypeError(f"{cls.__name__}.plausible_strength={rng!r}; give (low, high) with 0 <= low <= high, "
                                "or None")
            kind = getattr(cls, "plugin_kind", None)
            if kind not in PLUGIN_KINDS:
                raise TypeError(f"{cls.__name__}.plugin_kind={kind!r}; choose one of {sorted(k for k in PLUGIN_KINDS if k)}"
                                " or leave it unset")
            registry.register(cls)

    def __init__(self, strength: float = 1.0, **params):
        name = type(self).__name__
        unknown = set(params) - set(self.parameters)
        if unknown:
            raise ValueError(f"{name}: unknown parameter(s) {sorted(unknown)}; known: {sorted(self.parameters)}")
        values = {k: p.check(f"{name}.{k}", params.get(k, p.default)) for k, p in self.parameters.items()}
        self.params = self._validate(values)
        self.strength = check_number(f"{name}.strength", strength, low=0.0)
        self.prefix = type(self).prefix
        self.state: dict[str, np.ndarray] = {}
        self._forces = []

    def _validate(self, values: dict) -> dict:
        """Checks across parameters (each alone is checked by its :class:`Parameter`)."""
        return values

    def __getitem__(self, key):
        return self.params[key]

    @property
    def strength_name(self) -> str:
        """Context parameter of the live strength."""
        return f"{self.prefix}_strength"

    @property
    def pairwise(self) -> bool:
        return self.stress_role == "pair"

    @property
    def context_parameters(self) -> list[str]:
        """Global Context parameters the effect owns (unique in a System)."""
        return [self.strength_name]

    def _own(self, force, **globals_):
        """Name ``force``, put it in the effect's group, give it the live strength (and ``globals_``)."""
        force.setName(type(self).__name__)
        force.setForceGroup(self.group)
        force.addGlobalParameter(self.strength_name, self.strength)
        for key, value in globals_.items():
            force.addGlobalParameter(key, value)
        return force

    def add_to(self, system, assembly) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def set_strength(self, context, value: float) -> None:
        """Scale the effect in a live Context (0 = off exactly), without rebuilding."""
        self.strength = check_number(f"{type(self).__name__}.strength", value, low=0.0)
        context.setParameter(self.strength_name, self.strength)

    def vanishes_for(self, water_ratio: float) -> bool:
        """True where the effect adds exactly nothing for grains of ``water_ratio`` [1] (their Table 1
        shape): no force, no energy, no state, the same integrator, so a run of the model without it
        is the same run bit for bit and the comparison shares it (:meth:`riceomm.effects.Model.acting_for`).
        Default False (not known). ``tests/test_effects_contract.py`` holds every effect to a True."""
        return False

    # ---- state (history) ------------------------------------------------------------------------
    def updaters(self, simulation, assembly) -> list:
        """Reporter-shaped objects that update the effect's state during ``simulation.step``."""
        return []

    def state_dict(self) -> dict[str, np.ndarray]:
        return {k: np.array(v) for k, v in self.state.items()}

    def load_state(self, state: dict, context=None) -> None:
        """Restore state written by :meth:`state_dict` (and push it into ``context`` when given)."""
        missing = set(self.state) - set(state) if self.state else set()
        if missing:
            raise ValueError(f"{type(self).__name__}: saved state lacks {sorted(missing)}")
        self.state = {k: np.array(v) for k, v in state.items()}
        if context is not None:
            self.push_state(context)

    def push_state(self, context) -> None:
        """Write ``self.state`` into the effect's forces in ``context`` (stateful effects override)."""

    def stack_state(self, copies: int, box_z: float = 0.0) -> None:
        """State of ``copies`` periodic images stacked along z (box height ``box_z`` [sigma]): grain-major
        arrays tile; an effect whose state holds positions overrides this."""
        self.state = {k: np.concatenate([v] * copies) for k, v in self.state.items()}

    def virial(self, positions, velocities, box, n_beads) -> np.ndarray:  # pragma: no cover
        """Grain-level virial [epsilon] (3, 3) of a dissipative effect."""
        raise NotImplementedError

    # ---- description -----------------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {"type": type(self).__name__, **self.params, "strength": self.strength}

    @classmethod
    def describe(cls) -> dict:
        return {"name": cls.__name__, "source": registry.source_of(cls), "physics": cls.physics,
                "parameters": {k: p.describe() for k, p in cls.parameters.items()},
                "moves": dict(cls.moves), "stress": f"{cls.stress_role}: {STRESS_ROLES[cls.stress_role]}",
                "integration": cls.integration, "platforms": cls.platforms,
                "plausible_strength": None if cls.plausible_strength is None else list(cls.plausible_strength)}

    def __repr__(self):
        args = ", ".join(f"{k}={v!r}" for k, v in self.params.items())
        return f"{type(self).__name__}({args}, strength={self.strength!r})"


def effect_from_dict(d: dict, where: str = "effect") -> Effect:
    """Rebuild an effect written by :meth:`Effect.to_dict`; ``where`` names the source in errors."""
    if not isinstance(d, dict):
        raise ValueError(f"{where}: {d!r} is not a table of an effect ({{'type': NAME, ...}})")
    d = dict(d)
    name = d.pop("type", None)
    cls = registry.get(name, where)
    try:
        return cls(**d)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
