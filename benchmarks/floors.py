"""The machine's own floor for realtime benchmarks: a bare loop that only sleeps to its next tick."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def sleep_loop_lateness(ticks: int, period: float, clock: Callable[[], float] = time.monotonic) -> np.ndarray:
    """Lateness (s) of each of ``ticks`` wake-ups of a loop sleeping to ``t0 + k * period`` (s), nothing else."""
    late = np.empty(ticks)
    t0 = clock() + 0.01
    for k in range(ticks):
        due = t0 + k * period
        left = due - clock()
        if left > 0:
            time.sleep(left)
        late[k] = clock() - due
    return late
