"""Parameter sweeps on Dask with a results catalog (SQLite) that survives crashes.

``run_sweep(PROTOCOL, OUT)`` runs every run of a protocol; :class:`Catalog` reads what ran."""

from .catalog import Catalog
from .runner import run_sweep

__all__ = ["Catalog", "run_sweep"]
