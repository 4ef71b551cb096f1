"""Physical effects: each a small validated class that adds OpenMM forces to a System.

Every effect has a strength that can be changed in a live Context (``set_strength``), so
"effect off" is exactly zero and a sweep or a fit changes it without rebuilding the System,
and ``to_dict``/``from_dict`` so that a run can be written down and replayed. :class:`Model`
carries the base three and the extra effects everywhere. The candidate library (effects a
diagnosis can add): MoistureHardness, SoftSurfaceLayer, LoadHistoryAdhesion, CapillaryBridge,
ContactDamping, PlasticCreep. A user's effect: a subclass of :class:`Effect` in a file given with
``--plugin FILE.py``, or in a package's ``riceomm.effects`` entry points.
"""

from .base import Effect, Parameter, effect_from_dict, STRESS_ROLES
from .registry import PluginError, available, load_plugin, load_plugins
from .hardness import GrainHardness
from .adhesion import LJAdhesion, SoftRepulsion
from .core import GrainCore
from .fast_lj import FastLJAdhesion
from .moisture import MoistureHardness
from .surface_layer import SoftSurfaceLayer
from .history_adhesion import LoadHistoryAdhesion
from .capillary import CapillaryBridge
from .damping import ContactDamping
from .plastic import PlasticCreep
from .model import Model

BASE_EFFECTS = ("GrainHardness", "GrainCore", "LJAdhesion")
LIBRARY = ("MoistureHardness", "SoftSurfaceLayer", "LoadHistoryAdhesion", "CapillaryBridge", "ContactDamping",
           "PlasticCreep")

__all__ = ["Effect", "Parameter", "effect_from_dict", "STRESS_ROLES", "PluginError", "available", "load_plugin",
           "load_plugins", "GrainHardness", "LJAdhesion", "SoftRepulsion", "GrainCore", "FastLJAdhesion",
           "MoistureHardness", "SoftSurfaceLayer", "LoadHistoryAdhesion", "CapillaryBridge", "ContactDamping",
           "PlasticCreep", "Model", "BASE_EFFECTS", "LIBRARY"]
