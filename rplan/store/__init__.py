"""rplan.store."""
