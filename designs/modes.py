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
    """Damping ratio and slowest time constant of a closed loop's dominant modes (module docstring).

    Parameters
    ----------
    eigenvalues : array_like
        Closed-loop eigenvalues: s-plane (1/s) for a continuous design, z-plane for a discrete one.
    sample_period : float or None
        Ts in s of a discrete design (its z are mapped by ``s = ln(z) / Ts``); None for continuous.
    floor : float, optional
        Decay rate in 1/s below which a mode is always dominant (default 0: none).

    Returns
    -------
    zeta : float
        The smallest damping ratio ``-Re(s) / |s|`` among the dominant modes (dimensionless).
    tau : float
        The slowest time constant ``1 / min(-Re(s))`` in s.
        Both are nan for an unstable or marginal closed loop.

    Examples
    --------
    >>> from designs.modes import dominant_modes
    >>> zeta, tau = dominant_modes([-1 + 1j, -1 - 1j, -20.0], None)   # 1/s
    >>> round(zeta, 4), tau
    (0.7071, 1.0)
    """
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
