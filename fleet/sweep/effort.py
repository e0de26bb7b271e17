"""Control effort and input use of one run from its log: how far the inputs move from the hover trim,
how much fast noise they carry, and how close they come to their limits.

Conventions (inputs absolute, in their own units: V for the tandem helicopter's motors; statistics
over every logged tick, vehicle and input, NaN ticks and a mixed fleet's padding ignored):

* ``effort_peak``: max of |u - u_trim|, u_trim the truth plant's trim input
  (:meth:`vehicles.base.VehicleType.trim`, the hover voltage of every motor);
* ``effort_rms``: rms of u - u_trim;
* ``noise_rms``: rms of u minus its centred 0.1 s moving average (what is faster than about
  10 Hz: sensor noise and encoder steps passed to the motors);
* ``saturated``: share of the ticks at which some input sits at a limit of the truth plant's
  saturation (within 1e-9 relative), ``input_use``: max |u - centre| / half-range of the limits
  (1 = at a limit); NaN without saturation limits.

Each takes the run's inputs in the metrics' layout with their extremes (:class:`fleet.metrics.Inputs`,
:attr:`fleet.report.RunMetrics.inputs`) when the caller has them, else builds them from ``log.u``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..metrics import Inputs, largest_deviation, mean_of_squares
from ..vehicle_truth import vehicle_truth

NOISE_WINDOW = 0.1  # s, width of the moving average that noise_rms subtracts
NAN = float("nan")


def input_noise_rms(u: np.ndarray, ticks: int, axis: int = 0) -> float:
    """rms of u (NaN-padded; time along ``axis``: 0 for a log's (T, N, m), -1 for the metrics'
    (N, m, T)) minus its centred moving average over ``ticks`` ticks."""
    signals = np.moveaxis(u, axis, -1)
    signals = np.ascontiguousarray(signals).reshape(-1, signals.shape[-1])
    return residual_rms(signals, np.zeros(signals.shape[0]), ticks)[1]


def residual_rms(u: np.ndarray, centre: np.ndarray, ticks: int) -> tuple[float, float]:
    """(rms of u - centre, rms of u minus its centred moving average over ``ticks`` ticks) over every
    input and tick of ``u`` (inputs, T), ``centre`` (inputs,): one compiled pass
    (:func:`fleet.metric_kernels.residual_squares`: the average as :func:`scipy.ndimage.uniform_filter1d`
    with ``mode="nearest"``), the sums of squares numpy's."""
    from ..metric_kernels import residual_squares

    squares = np.empty((2,) + u.shape)
    residual_squares(u, centre, max(1, ticks), squares[0], squares[1])
    return math.sqrt(mean_of_squares(squares[0])), math.sqrt(mean_of_squares(squares[1]))


def has_noise(exp) -> bool:
    """Whether some vehicle's truth plant measures with noise or through an encoder."""
    return any(any(s > 0 for s in v.plant.noise.values()) or v.plant.encoder_counts for v in exp.vehicles)


@dataclass
class TruthInputs:
    """The truth plants' input trims and saturation limits, (N, m_max) each, NaN-padded (NaN limits:
    no saturation). The same for every strategy of a scenario."""

    trim: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    @classmethod
    def of(cls, exp) -> TruthInputs:
        width = max(v.vtype.m for v in exp.vehicles)
        out = cls(*(np.full((exp.N, width), np.nan) for _ in range(3)))
        for i, v in enumerate(exp.vehicles):
            truth = vehicle_truth(v.vtype, v.params, f"fleet[{i}].params")
            out.trim[i, : v.vtype.m] = truth.u0
            if v.plant.saturation:
                out.lo[i, : v.vtype.m], out.hi[i, : v.vtype.m] = truth.lo, truth.hi
        return out


def effort_columns(exp, log, inputs: Inputs | None = None, truth: TruthInputs | None = None) -> dict[str, float]:
    """``effort_peak``, ``effort_rms`` and ``noise_rms`` of one run (NaN without logged ticks);
    ``inputs``: :class:`fleet.metrics.Inputs` of the log, ``truth``: :class:`TruthInputs` of ``exp``,
    when the caller has them."""
    if not log.t.size or log.u.ndim != 3:
        return {"effort_peak": NAN, "effort_rms": NAN, "noise_rms": NAN}
    inputs = inputs or Inputs.of(log.u)
    trim = (truth or TruthInputs.of(exp)).trim
    u = inputs.u
    valid = ~np.isnan(trim)  # a mixed fleet's padding holds no input
    used = u.reshape(-1, u.shape[-1]) if valid.all() else u[valid]  # (inputs, T)
    centre = trim[valid]
    peak = largest_deviation(inputs.lo[valid], inputs.hi[valid], centre)
    rms, noise = residual_rms(used, centre, int(round(NOISE_WINDOW * exp.run.control_rate)))
    return {"effort_peak": float(np.fmax.reduce(peak)), "effort_rms": rms, "noise_rms": noise}


def input_use(exp, log, inputs: Inputs | None = None, truth: TruthInputs | None = None) -> tuple[float, float]:
    """(``saturated``, ``input_use``) of one run (see the module docstring); ``inputs``, ``truth`` as for
    :func:`effort_columns`."""
    if not log.t.size or log.u.ndim != 3 or not any(v.plant.saturation for v in exp.vehicles):
        return NAN, NAN
    inputs = inputs or Inputs.of(log.u)
    truth = truth or TruthInputs.of(exp)
    u, lo, hi = inputs.u, truth.lo, truth.hi
    tol = 1e-9 * (1.0 + np.abs(hi) + np.abs(lo))
    share = np.fmax.reduce(largest_deviation(inputs.lo, inputs.hi, (hi + lo) / 2) / ((hi - lo) / 2), axis=None)
    reach = (inputs.hi >= hi - tol) | (inputs.lo <= lo + tol)  # inputs that touch a limit at some tick
    if not reach.any():
        return 0.0, float(share)
    top, bottom = (hi - tol)[reach][:, None], (lo + tol)[reach][:, None]
    hit = ((u[reach] >= top) | (u[reach] <= bottom)).any(axis=0)  # (T,) some input at a limit
    return float(hit.mean()), float(share)
