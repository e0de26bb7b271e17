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

    @property
    def completed(self) -> bool:
        return self.status == "completed"
