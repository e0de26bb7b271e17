"""What a run recorded: the one log type of every backend (simulator, bus recorder, report)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class RunLog:
    """What a run recorded, one row per logged control tick (SI units, see log.npz schema)."""

    t: np.ndarray         # (T,) s
    r: np.ndarray         # (T, p) reference, deviation from trim
    z: np.ndarray         # (T, N, p) true performance outputs, deviation from trim
    c: np.ndarray         # (T, N, p) commands each vehicle tracked (from measured outputs)
    x: np.ndarray         # (T, N, nmax) true states (absolute; NaN-padded for mixed fleets)
    u: np.ndarray         # (T, N, mmax) applied (saturated) inputs (absolute)
    xi: np.ndarray        # (T, N, p) integral states
    status: str = "completed"
    message: str = ""
    meta: dict = field(default_factory=dict)
    ascent: "AscentLog | None" = None  # the take-off from rest before tick 0 (in-process simulation)

    @property
    def completed(self) -> bool:
        return self.status == "completed"


@dataclass
class AscentLog:
    """The take-off from rest before the experiment's tick 0 (:class:`fleet.ramp.Ascent`), one row per
    control period, each vehicle's rows ending at the period before tick 0 (t < 0; NaN before the
    take-off of a vehicle whose ascent was shorter, and for a vehicle that started at trim)."""

    t: np.ndarray        # (A,) s, negative: time before the experiment's clock started
    z: np.ndarray        # (A, N, p) true performance outputs, deviation from trim
    x: np.ndarray        # (A, N, nmax) true states (absolute)
    u: np.ndarray        # (A, N, mmax) inputs the regulator commanded (absolute)
    seconds: np.ndarray  # (N,) each vehicle's ascent, s (0: it started at trim)
