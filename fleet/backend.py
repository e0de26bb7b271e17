"""Where a strategy flies: the one interface every backend offers :func:`fleet.pipeline.run_strategy`.

* :class:`SimBackend` (here): the in-process fixed-step simulation (:mod:`fleet.sim`);
* :class:`fleet.bus.backend.BusBackend`: rigs and controllers as processes on a Zenoh bus.

The core of ``fleet`` knows only this interface; the bus sits on top of it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:
    from .experiment import Experiment
    from .pipeline import Prepared
    from .runlog import RunLog
    from .sim.build import ControlLaws


class Backend(Protocol):
    """Flies one strategy of an experiment and returns what it recorded (also when it aborted)."""

    name: str

    def fly(self, exp: "Experiment", strategy: str, K: np.ndarray, laws: "ControlLaws | None",
            prep: "Prepared", progress: bool) -> "RunLog":
        """Run with gain K (u = u0 - K x_aug, deviations from the design trim) and the vehicles' own laws."""


class SimBackend:
    """The in-process simulation: truth plant and controller kernels in compiled chunks."""

    name = "sim"

    def fly(self, exp, strategy, K, laws, prep, progress) -> "RunLog":
        from .sim.runner import SimulationDiverged, simulate

        try:
            return simulate(exp, K, prep.aug.Ce, prep.aug.De, prep.models, progress=progress, laws=laws,
                            label=f"{exp.name} {strategy}")
        except SimulationDiverged as exc:
            return exc.log
