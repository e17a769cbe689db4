"""rplan.lattice."""
