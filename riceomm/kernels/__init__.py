"""Compiled kernels: the C++ ``GrainBondedForce`` plugin (bonds, angles, GrainCore in one force).

See :mod:`riceomm.kernels.plugin`; the engine uses it by default where it builds
(``EngineSettings(bonded="auto")``) and falls back to OpenMM's own forces elsewhere.
"""
