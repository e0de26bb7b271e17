"""Dominant closed-loop modes of a design (damping ratio and slowest time constant).

Definition used by ``fleet sweep`` and ``fleet tune``: the closed-loop eigenvalues s of the
design model (continuous A - B K; a discrete design's z = e^{s Ts} are mapped back by
s = ln(z) / Ts) whose decay rate -Re(s) is within a factor ``DOMINANT_FACTOR`` of the slowest
decay rate, or below the absolute rate ``floor`` (1/s) when one is given, are the dominant modes
(the floor keeps a very slow mode that the run never excites, e.g. the travel integrator in an
elevation step, from hiding a poorly damped faster pair); the reported damping ratio is the smallest
zeta = -Re(s) / |s| among them, and the slowest time constant is 1 / min(-Re(s)) in seconds.
"""

from __future__ import annotations

import numpy as np

#: a mode is dominant when its decay rate is at most this many times the slowest one
DOMINANT_FACTOR = 10.0


def dominant_modes(eigenvalues: np.ndarray, sample_period: float | None, floor: float = 0.0) -> tuple[float, float]:
    """(minimum damping ratio of the dominant modes, slowest time constant in s); (nan, nan)
    for an unstable or marginal closed loop."""
    lam = np.asarray(eigenvalues, dtype=complex)
    s = lam if sample_period is None else np.log(lam) / sample_period
    rate = -s.real
    if s.size == 0 or not np.all(rate > 0):
        return float("nan"), float("nan")
    slowest = float(rate.min())
    dominant = s[rate <= max(DOMINANT_FACTOR * slowest, floor)]
    zeta = -dominant.real / np.abs(dominant)
    return float(zeta.min()), 1.0 / slowest

#: 1/s: modes decaying slower than this are always dominant (``fleet tune --dominant-rate`` default in reports)
REPORT_FLOOR = 2.0
