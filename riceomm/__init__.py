"""riceomm: coarse-grained dynamics of rice grains packing and deforming in a rice ball.

All simulation quantities are in reduced Lennard-Jones units (sigma, epsilon, tau, bead mass m);
:mod:`riceomm.units` maps them to OpenMM's units in one place.
"""

__version__ = "0.1.0"
