"""Reduced Lennard-Jones units and their one mapping to OpenMM units.

The simulation works in reduced units: length sigma, energy epsilon, mass m (one bead),
time tau = sigma * sqrt(m / epsilon). OpenMM is given

* 1 sigma   = 1 nm
* 1 epsilon = 1 kJ/mol
* 1 m       = 1 dalton (g/mol)

so that 1 tau = 1 ps exactly, forces in kJ/mol/nm are epsilon/sigma and stresses in
kJ/mol/nm^3 are epsilon/sigma^3. Only this module multiplies by OpenMM unit objects.
"""

from __future__ import annotations

import openmm.unit as u

LENGTH = u.nanometer
ENERGY = u.kilojoule_per_mole
MASS = u.dalton
TIME = u.picosecond

#: Boltzmann constant in OpenMM units (kJ/mol/K).
KB_KJ_PER_MOL_K = u.MOLAR_GAS_CONSTANT_R.value_in_unit(u.kilojoule_per_mole / u.kelvin)

#: Paper: 298 K with epsilon = 1 eV gives kT/epsilon = 0.02568 (reduced temperature).
PAPER_TEMPERATURE_K = 298.0
PAPER_EPSILON_EV = 1.0
BOLTZMANN_EV_PER_K = 8.617333262e-5
PAPER_REDUCED_TEMPERATURE = BOLTZMANN_EV_PER_K * PAPER_TEMPERATURE_K / PAPER_EPSILON_EV


def length(x_sigma: float):
    """Reduced length (sigma) -> OpenMM Quantity."""
    return x_sigma * LENGTH


def energy(e_epsilon: float):
    """Reduced energy (epsilon) -> OpenMM Quantity."""
    return e_epsilon * ENERGY


def time(t_tau: float):
    """Reduced time (tau) -> OpenMM Quantity."""
    return t_tau * TIME


def mass(m_bead: float):
    """Reduced mass (bead masses) -> OpenMM Quantity."""
    return m_bead * MASS


def temperature(t_reduced: float):
    """Reduced temperature kT/epsilon -> OpenMM temperature in kelvin."""
    return (t_reduced / KB_KJ_PER_MOL_K) * u.kelvin


def friction(gamma_per_tau: float):
    """Langevin friction (1/tau) -> OpenMM Quantity (1/ps)."""
    return gamma_per_tau / TIME


def strip(quantity, unit) -> float:
    """OpenMM Quantity -> float in the reduced unit that maps to ``unit``."""
    return quantity.value_in_unit(unit)
