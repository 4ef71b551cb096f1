"""Analysis: free volume, grain-level virial stress and contacts, from arrays or mdtraj trajectories.

Shapes and units are stated per function; all quantities are in reduced LJ units.
"""

from .pairs import interacting_pairs
from .freevolume import free_volume_fraction, void_fraction, body_radius
from .stress import grain_stress, GrainStress
from .contacts import grain_contacts, coordination_number

__all__ = ["interacting_pairs", "free_volume_fraction", "void_fraction", "body_radius", "grain_stress", "GrainStress",
           "grain_contacts", "coordination_number"]
