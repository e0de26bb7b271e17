"""Metrics of logged signals, vectorised over vehicles and outputs: the one definition behind the
run's ``report.json`` (:mod:`fleet.report`), the sweeps' result rows (:mod:`fleet.sweep.evaluate`)
and the dashboard's live metrics.

Layout: time is the LAST axis, ``(..., T)`` (``(N, p, T)`` for every vehicle's outputs), so each
metric is a numpy reduction along contiguous memory; :func:`time_last` turns a log's ``(T, N, p)``
array into that layout once. NaN marks a value that does not exist (no step, not settled); the
reports write it as null.

Definitions (t in s, signals in their display units, deg or m):

* L2 norm ``sqrt(integral_0^T e(t)^2 dt)``, trapezoidal rule on the logged ticks (Liu & Nowotny
  eq 40): deg*s^0.5 for an angle error, m*s^0.5 for a length; 0 for fewer than two ticks.
* Step response of y tracking command c (:func:`step_responses`): 10-90 % rise time (s),
  overshoot (% of the step), 2 % settling time (s after the reference change), the command's net
  change and the basis ("step" or, for a command that returns, "range").
* Peak: max |signal| over the ticks, ignoring NaN rows and padding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: codes of :attr:`StepResponses.basis`
NO_STEP, STEP, RANGE = 0, 1, 2
BASIS_NAMES = {STEP: "step", RANGE: "range"}
#: a command whose range (max - min) is below this moves nowhere: it has no step response
STILL = 1e-9
#: 10 % and 90 % of the step (rise), the band of 2 % (settling)
RISE_FROM, RISE_TO, BAND = 0.1, 0.9, 0.02


#: rows per block of :func:`time_last`'s transposing copy (a block's source and target stay in cache)
TRANSPOSE_ROWS = 2048


def time_last(a: np.ndarray) -> np.ndarray:
    """A log array ``(T, ...)`` as a contiguous ``(..., T)`` copy (the layout of every metric here).

    A long strided log (a run's columns of a stacked batch's log) is copied block by block of
    :data:`TRANSPOSE_ROWS` ticks, which keeps both sides in cache (the values are the same)."""
    moved = np.moveaxis(a, 0, -1)
    if a.ndim < 2 or a.shape[0] <= TRANSPOSE_ROWS or moved.flags.c_contiguous:
        return np.ascontiguousarray(moved)
    rows = a.reshape(a.shape[0], -1)  # (T, signals): a view of a log's column block
    out = np.empty((rows.shape[1], rows.shape[0]), dtype=a.dtype)
    for k in range(0, rows.shape[0], TRANSPOSE_ROWS):
        out[:, k : k + TRANSPOSE_ROWS] = rows[k : k + TRANSPOSE_ROWS].T
    return out.reshape(moved.shape)


def l2_norms(e: np.ndarray, t: np.ndarray, overwrite: bool = False) -> np.ndarray:
    """The continuous L2 norm ``sqrt(integral e(t)^2 dt)`` of every signal, trapezoidal rule.

    Parameters
    ----------
    e : ndarray, shape (..., T)
        The errors at the ticks, in their unit (reports: degrees for angles, metres for lengths).
    t : ndarray, shape (T,)
        The ticks' times in s.
    overwrite : bool, optional
        ``e`` is a temporary of the caller's: square it in place.

    Returns
    -------
    ndarray, shape (...)
        The norms in the error's unit times s^0.5 (deg*s^0.5 in reports); 0 for fewer than two ticks.
        Each is bit for bit ``sqrt(numpy.trapezoid(e_i**2, t))`` of the signal alone.

    Examples
    --------
    >>> import numpy as np
    >>> from fleet.metrics import l2_norms
    >>> t = np.linspace(0.0, 4.0, 4001)                # s
    >>> l2_norms(np.stack([np.ones_like(t), 2 * np.ones_like(t)]), t)   # 1 and 2 deg held for 4 s
    array([2., 4.])
    """
    if t.shape[0] < 2:
        return np.zeros(e.shape[:-1])
    sq = np.multiply(e, e, out=e if overwrite else None)
    area = sq[..., 1:] + sq[..., :-1]  # numpy.trapezoid's sum of d * (y[1:] + y[:-1]) / 2, in place
    area *= np.diff(t)
    # halving each term or their sum is the same in binary floating point (a power of two: exact)
    return np.sqrt(np.add.reduce(area, axis=-1) / 2.0)


@dataclass
class StepResponses:
    """Step responses of signals of one shape ``S`` (NaN where a value does not exist)."""

    rise_time: np.ndarray          # S, s from 10 % to 90 % of the step (step basis only)
    overshoot_percent: np.ndarray  # S, % of the step beyond the final command (step basis only)
    settling_time: np.ndarray      # S, s after the reference change; NaN: outside the band at the end
    step: np.ndarray               # S, the command's net change c[-1] - c[0] (display units)
    basis: np.ndarray              # S, NO_STEP (no response: the command does not move), STEP or RANGE

    def entry(self, index) -> dict | None:
        """The response of one signal as report.json writes it (None without a response)."""
        code = int(self.basis[index])
        if code == NO_STEP:
            return None
        value = lambda a: None if np.isnan(a[index]) else float(a[index])  # noqa: E731
        return {"rise_time": value(self.rise_time), "overshoot_percent": value(self.overshoot_percent),
                "settling_time": value(self.settling_time), "step": float(self.step[index]),
                "basis": BASIS_NAMES[code]}


def step_responses(t: np.ndarray, y: np.ndarray, c: np.ndarray, t_ref, scale=1.0) -> StepResponses:
    """Step responses of outputs ``scale * y`` tracking commands ``scale * c``.

    Parameters
    ----------
    t : ndarray, shape (T,)
        The ticks' times in s.
    y, c : ndarray, shape (..., T)
        The outputs and the commands they track.
    t_ref : float or ndarray broadcastable to shape (...)
        Time in s of the reference change each settling time counts from; NaN: no change (no response).
    scale : float or ndarray broadcastable to shape (...), positive
        Factor to the display units the metrics are in (deg, m: :func:`fleet.units.display_factor`);
        only the outputs with a response are scaled.

    Returns
    -------
    StepResponses
        Shape (...). ``basis`` STEP: the command's net change ``c[-1] - c[0]`` is at least half its
        range, so the run is a step response and the band is 2 % of that step. RANGE: a command that
        returns (waypoints out and back) has no step worth the name; the band is 2 % of the command's
        range (max - min), the settling time is when y last entered it around the final command, and
        rise and overshoot are NaN (they would divide by a net change of a few hundredths). NO_STEP:
        fewer than two ticks, no reference change, or a command whose range is below :data:`STILL`.
    """
    shape = y.shape[:-1]
    n = t.shape[0]
    out = StepResponses(*(np.full(shape, np.nan) for _ in range(4)), np.full(shape, NO_STEP))
    if n < 2:
        return out
    t_ref = np.broadcast_to(np.asarray(t_ref, dtype=float), shape)
    f = np.broadcast_to(np.asarray(scale, dtype=float), shape)
    # a positive factor keeps the order of the samples, so the scaled extremes are the extremes scaled
    final, first = f * c[..., -1], f * c[..., 0]
    span = f * c.max(axis=-1) - f * c.min(axis=-1)
    moves = ~(span < STILL) & ~np.isnan(t_ref)
    at = np.nonzero(moves)
    if not at[0].size:
        return out
    delta, span, final = final[at] - first[at], span[at], final[at]
    ys = y[at]  # (K, T): only the outputs with a response (a copy), scaled in place
    ys *= f[at][:, None]
    step = np.abs(delta) >= 0.5 * span
    unit = np.where(step, delta, 1.0)[:, None]  # step entries divide by their net change
    with np.errstate(invalid="ignore"):
        progress = ys - ys[:, :1]
        progress /= unit
        rise = _first(t, progress >= RISE_TO) - _first(t, progress >= RISE_FROM)
        dev = np.subtract(ys, final[:, None], out=progress)  # progress is not needed any more
        # max of dev / delta, without dividing every tick: division by delta keeps (delta > 0) or reverses
        # (delta < 0) the order of the ticks, so it is the largest (or the least) deviation divided
        peak = _signed_extreme(dev, unit[:, 0] > 0) / unit[:, 0] * 100.0
        band = np.where(step, BAND * np.abs(delta), BAND * span)
        outside = np.abs(dev, out=dev) > band[:, None]
    back = np.argmax(outside[:, ::-1], axis=-1)  # ticks from the end to the last tick outside the band
    ever = outside[np.arange(back.shape[0]), n - 1 - back]
    entered = t[np.minimum(n - back, n - 1)] - t_ref[at]  # the tick after the last one outside
    out.settling_time[at] = np.where(ever, np.where(back > 0, entered, np.nan), 0.0)
    out.rise_time[at] = np.where(step, rise, np.nan)
    out.overshoot_percent[at] = np.where(step, np.where(peak > 0.0, peak, 0.0), np.nan)
    out.step[at] = delta
    out.basis[at] = np.where(step, STEP, RANGE)
    return out


def _signed_extreme(a: np.ndarray, largest: np.ndarray) -> np.ndarray:
    """Per row of ``a`` (K, T) its max where ``largest`` (K,), else its min (each reduction only where needed)."""
    if largest.all():
        return a.max(axis=-1)
    if not largest.any():
        return a.min(axis=-1)
    return np.where(largest, a.max(axis=-1), a.min(axis=-1))


def _first(t: np.ndarray, hit: np.ndarray) -> np.ndarray:
    """Time of the first tick with ``hit`` (K, T) of each signal; NaN where there is none."""
    k = np.argmax(hit, axis=-1)
    return np.where(hit[np.arange(hit.shape[0]), k], t[k], np.nan)


def first_change(t: np.ndarray, r: np.ndarray, tol: float = 1e-12) -> np.ndarray:
    """Time in s of the first tick at which each reference ``r`` (p, T) leaves its initial value by
    more than ``tol``; NaN where it never does (or there is no tick)."""
    if t.shape[0] == 0:
        return np.full(r.shape[:-1], np.nan)
    return _first(t, np.abs(r - r[:, :1]) > tol)


@dataclass
class Inputs:
    """A run's inputs in the metrics' layout and their extremes over the ticks (NaN ticks ignored;
    NaN for a mixed fleet's padding and without ticks)."""

    u: np.ndarray   # (N, m_max, T) absolute inputs, their units (V)
    lo: np.ndarray  # (N, m_max) min over the ticks
    hi: np.ndarray  # (N, m_max) max over the ticks

    @classmethod
    def of(cls, u: np.ndarray) -> Inputs:
        """From a log's ``u`` (T, N, m_max)."""
        layout = time_last(u)
        return cls(layout, *extremes(layout))

    @property
    def peak(self) -> np.ndarray:
        """(N, m_max) max |u| over the ticks."""
        return largest_deviation(self.lo, self.hi, 0.0)


def extremes(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(min, max) of ``a`` along the last axis, NaN ticks ignored; NaN for a signal without a finite
    tick (padding of a mixed fleet's narrower vehicles) or without ticks.

    Every metric of a signal's largest excursion is one of these two: ``|x - m|`` is largest at an
    extreme of x, and floating-point subtraction and abs are monotone, so ``max_t |x(t) - m|`` is
    exactly ``max(|min x - m|, |max x - m|)``."""
    if a.shape[-1] == 0:
        empty = np.full(a.shape[:-1], np.nan)
        return empty, empty.copy()
    lo, hi = np.min(a, axis=-1), np.max(a, axis=-1)
    gaps = np.isnan(hi)
    if gaps.any():  # NaN rows (an aborted run's last tick) or padding: fmin/fmax skip NaN, all-NaN stays NaN
        lo[gaps], hi[gaps] = np.fmin.reduce(a[gaps], axis=-1), np.fmax.reduce(a[gaps], axis=-1)
    return lo, hi


def largest_deviation(lo: np.ndarray, hi: np.ndarray, centre) -> np.ndarray:
    """``max_t |x(t) - centre|`` from the :func:`extremes` ``lo``, ``hi`` of x (NaN stays NaN)."""
    return np.fmax(np.abs(lo - centre), np.abs(hi - centre))


def mean_of_squares(sq: np.ndarray) -> float:
    """Mean of the squares ``sq`` over every entry, NaN entries ignored (NaN when every entry is NaN)."""
    total = float(sq.sum())
    if not np.isnan(total):
        return total / sq.size if sq.size else np.nan
    count = int(np.count_nonzero(~np.isnan(sq)))
    return float(np.nansum(sq)) / count if count else np.nan
