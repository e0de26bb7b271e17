"""Sweeps (many scenarios of one experiment) and weight tuning; see docs/sweeps-tuning.md."""

#: where sweep tasks run (fleet.sweep.engines)
ENGINES = ("local", "dask", "serial")
