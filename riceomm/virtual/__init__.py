"""Virtual lab tests: each mirrors one measurement of the paper."""

from .single_grain import single_grain_compression, apparent_modulus

__all__ = ["single_grain_compression", "apparent_modulus"]
