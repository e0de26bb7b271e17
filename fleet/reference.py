"""Reference signals sampled at the control ticks.

Each performance-output channel is the sum of its segments; values in experiment files are
in display units (degrees for angles, metres for lengths) and are deviations from trim.

* ``step``: ``magnitude`` from ``time`` on.
* ``sine``: ``offset + amplitude sin(2 pi frequency (t - start) + phase[deg])`` on [start, stop).
* ``waypoints``: piecewise-linear through (time, value) points (held before the first and after
  the last), then smoothed with a Gaussian of standard deviation ``smoothing`` seconds so the
  commanded path has continuous derivatives (flyable).
* ``prbs``, ``multisine``: excitation signals for identification flights (:mod:`fleet.excitation`).

:func:`sampled` is an experiment's reference on its control ticks: what the simulator, the agents, the
recorder and the checks of ``fleet run`` all fly and log.
"""

from __future__ import annotations

import json
import math
from typing import TYPE_CHECKING

import numpy as np

from .excitation import excitation_values, is_excitation
from .memo import Memo
from .units import display_factor

if TYPE_CHECKING:
    from .experiment import Experiment


def segment_values(segment: dict, t: np.ndarray, Ts: float) -> np.ndarray:
    """One segment sampled at times t (display units)."""
    if "step" in segment:
        s = segment["step"]
        return np.where(t >= s["time"] - 1e-12, float(s["magnitude"]), 0.0)
    if "sine" in segment:
        s = segment["sine"]
        start, stop = s.get("start", 0.0), s.get("stop")
        on = (t >= start - 1e-12) & ((t < stop) if stop is not None else True)
        phase = math.radians(s.get("phase", 0.0))
        wave = s.get("offset", 0.0) + s["amplitude"] * np.sin(2 * math.pi * s["frequency"] * (t - start) + phase)
        return np.where(on, wave, 0.0)
    if is_excitation(segment):
        return excitation_values(segment, t)
    w = segment["waypoints"]
    pts = np.asarray(w["points"], dtype=float)
    values = np.interp(t, pts[:, 0], pts[:, 1])
    sigma = w.get("smoothing", 0.0) / Ts
    if sigma > 0:
        from scipy.ndimage import gaussian_filter1d  # only smoothed waypoints need it (0.1 s of start-up)

        values = gaussian_filter1d(values, sigma, mode="nearest")
    return values


def reference_signal(reference: dict[str, list[dict]], channels: tuple[str, ...], units: list[str],
                     t: np.ndarray, Ts: float) -> np.ndarray:
    """Reference r(t) at the ticks t, shape (T, p), SI deviation units (radians for angles)."""
    r = np.zeros((t.shape[0], len(channels)))
    for k, (name, unit) in enumerate(zip(channels, units)):
        factor = display_factor(unit)[0]
        for segment in reference.get(name, []):
            r[:, k] += segment_values(segment, t, Ts) / factor
    return r


def sampled(exp: "Experiment", stride: int = 1) -> np.ndarray:
    """The experiment's reference at the control ticks k = 0, stride, 2 stride, ... < ``run.ticks``
    (t = k / ``run.control_rate``), shape (rows, p), SI deviations from trim in the units of the leader's
    outputs (radians for angles).

    Always the whole run's grid: smoothed waypoints are filtered over the samples taken, so a shorter
    log takes the first rows of this (``sampled(exp)[:kept]``), never a shorter grid. ``stride`` > 1
    thins the grid (the smoothing's width stays in seconds). Each call returns its own array; a process
    computes the reference of one set of segments and grid once (up to :data:`SAMPLED_BYTES`).
    """
    Ts = exp.control_period
    units = tuple(s.unit for s in exp.vehicles[0].vtype.outputs)

    def make() -> np.ndarray:
        t = np.arange(0, exp.run.ticks, stride) * Ts
        return reference_signal(exp.reference, exp.channels, list(units), t, Ts * stride)

    if -(-exp.run.ticks // stride) * len(exp.channels) * 8 > SAMPLED_BYTES:  # a long run's reference is not kept
        return make()
    try:  # the segments in full (floats exactly: json writes their repr; a segment's keys in any order)
        segments = json.dumps(exp.reference, sort_keys=True, default=_listed)
    except (TypeError, ValueError):  # something json cannot write in full: not kept
        return make()
    return _sampled.get((segments, exp.channels, units, exp.run.ticks, Ts, stride), make).copy()


def _listed(value):
    """numpy values for the reference's key, in full (never numpy's abbreviated repr)."""
    if isinstance(value, (np.ndarray, np.generic)):
        return value.tolist()
    raise TypeError(type(value).__name__)


#: sampled references kept per process (each at most SAMPLED_BYTES), keyed by everything they are computed
#: from (segments, channels, units, grid): the runs of a sweep that leave the reference alone share one
SAMPLED_BYTES = 8 << 20
_sampled: Memo[np.ndarray] = Memo(8)
