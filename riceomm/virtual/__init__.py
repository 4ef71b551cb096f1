"""Virtual lab tests: each mirrors one measurement of the paper.

``single_grain`` (Fig. 2: apparent modulus, inflection point), ``adhesion`` (Table 2: pull-off
force), ``molding`` (Tables 3-6: void fraction, coordination number); as protocols
``protocols/virtual_*.toml`` run by :func:`riceomm.virtual.registry.run_virtual_protocol`.
"""

from .inflection import inflection_point
from .single_grain import single_grain_compression, apparent_modulus

__all__ = ["single_grain_compression", "apparent_modulus", "inflection_point"]
