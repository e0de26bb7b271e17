"""Deterministic fixed-step fleet simulation: one run, what ``fleet run`` flies in process.

RK4 at ``run.integration_step``, the controller at ``run.control_rate`` with zero-order
hold, input saturation with clamping anti-windup, seeded measurement noise (one stream per
vehicle: :class:`fleet.sim.tick.NoiseStream`), encoder quantisation, rates measured or
differenced from the measured angles, and a measurement transport delay rounded to whole
control ticks (the tick: ``simulate_ticks`` of :mod:`fleet.sim.plant_template`). Vehicles that start at rest
(``initial: rest``) first take off to trim (:mod:`fleet.sim.ascent`); tick 0 follows once all are
airborne, and the take-off is kept apart from the run's log (``RunLog.ascent``). The run flies through the
harness that also flies sweep batches (:mod:`fleet.sim.harness`): compiled chunks of ticks, between which
Python draws the noise, updates the progress bar and checks for divergence; the results do not depend on
the chunk size. A Ctrl-C (KeyboardInterrupt) ends the run after the last whole chunk: the log up to there
is returned with status ``interrupted at t = ... s``.
"""

from __future__ import annotations

import numpy as np

from ..experiment import Experiment
from ..runlog import RunLog
from .build import ControlLaws
from .harness import DIVERGED, Run, SimulationDiverged, fly, prepare


def simulate(exp: Experiment, K: np.ndarray, Ce: np.ndarray, De: np.ndarray, linear_models: list,
             progress: bool = True, laws: ControlLaws | None = None, label: str | None = None) -> RunLog:
    """Run the experiment's scenario with gain K (u = -K x_aug) and optional extra control laws
    (:class:`fleet.sim.build.ControlLaws`); ``label`` names the progress bar (default: the
    experiment's name). Raises :class:`fleet.sim.harness.SimulationDiverged` (its ``log``: what was
    recorded) when the run diverges or its take-off fails."""
    log = fly([prepare(Run(exp, K, Ce, De, linear_models, laws))], progress=progress, label=label,
              interruptible=True)[0]
    if log.status in DIVERGED:
        raise SimulationDiverged(log.message, log)
    return log
