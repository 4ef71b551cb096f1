"""Physical effects: each a small validated class that adds OpenMM forces to a System.

Every effect has a strength that can be changed in a live Context (``set_strength``), so
"effect off" is exactly zero and a sweep or a fit changes it without rebuilding the System,
and ``to_dict``/``from_dict`` so that a run can be written down and replayed.
"""

from .base import Effect, effect_from_dict, EFFECT_TYPES
from .hardness import GrainHardness
from .adhesion import LJAdhesion, SoftRepulsion
from .core import GrainCore
from .fast_lj import FastLJAdhesion

__all__ = ["Effect", "effect_from_dict", "EFFECT_TYPES", "GrainHardness", "LJAdhesion", "SoftRepulsion", "FastLJAdhesion"]
