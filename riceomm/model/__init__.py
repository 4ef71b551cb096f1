"""Model building: the rice-grain bead aggregate, grain-filling packings, the OpenMM System."""
