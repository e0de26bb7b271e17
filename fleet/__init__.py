"""helilab's fleet layer: experiments, simulation, sweeps, the bus and the command line."""

import vehicles.blas  # noqa: F401  (before numpy loads: one BLAS thread per process)
