"""Sweeps (many scenarios of one experiment) and weight tuning; see README, "Sweeps and tuning"."""

#: where sweep tasks run (fleet.sweep.engines)
ENGINES = ("local", "dask", "serial")
