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

import numpy as np

from ..metrics import Inputs, largest_deviation, mean_square

NOISE_WINDOW = 0.1  # s, width of the moving average that noise_rms subtracts
NAN = float("nan")


def input_noise_rms(u: np.ndarray, ticks: int, axis: int = 0) -> float:
    """rms of u (NaN-padded; time along ``axis``: 0 for a log's (T, N, m), -1 for the metrics'
    (N, m, T)) minus its centred moving average over ``ticks`` ticks."""
    from scipy.ndimage import uniform_filter1d

    fast = uniform_filter1d(u, max(1, ticks), axis=axis, mode="nearest")
    np.subtract(u, fast, out=fast)
    return float(np.sqrt(mean_square(fast, scratch=True)))


def has_noise(exp) -> bool:
    """Whether some vehicle's truth plant measures with noise or through an encoder."""
    return any(any(s > 0 for s in v.plant.noise.values()) or v.plant.encoder_counts for v in exp.vehicles)


def _slots(exp, width: int, values) -> np.ndarray:
    """(N, width) array of the vehicles' per-input ``values`` (one array of m_i values each, or None:
    none), NaN-padded."""
    out = np.full((exp.N, width), np.nan)
    for i, (v, value) in enumerate(zip(exp.vehicles, values)):
        if value is not None:
            out[i, : v.vtype.m] = value
    return out


def _truth_params(exp) -> list:
    return [v.vtype.make_params([v.params], [f"fleet[{i}].params"]) for i, v in enumerate(exp.vehicles)]


def effort_columns(exp, log, inputs: Inputs | None = None) -> dict[str, float]:
    """``effort_peak``, ``effort_rms`` and ``noise_rms`` of one run (NaN without logged ticks);
    ``inputs``: :class:`fleet.metrics.Inputs` of the log when the caller has them."""
    if not log.t.size or log.u.ndim != 3:
        return {"effort_peak": NAN, "effort_rms": NAN, "noise_rms": NAN}
    inputs = inputs or Inputs.of(log.u)
    u = inputs.u
    trim = _slots(exp, u.shape[1], [v.vtype.trim(p)[1][0] for v, p in zip(exp.vehicles, _truth_params(exp))])
    valid = ~np.isnan(trim)  # a mixed fleet's padding holds no input
    used = u.reshape(-1, u.shape[-1]) if valid.all() else u[valid]  # (inputs, T)
    centre = trim[valid][:, None]
    peak = largest_deviation(inputs.lo[valid], inputs.hi[valid], centre[:, 0])
    return {"effort_peak": float(np.fmax.reduce(peak)),
            "effort_rms": float(np.sqrt(mean_square(used - centre, scratch=True))),
            "noise_rms": input_noise_rms(used, int(round(NOISE_WINDOW * exp.run.control_rate)), axis=-1)}


def input_use(exp, log, inputs: Inputs | None = None) -> tuple[float, float]:
    """(``saturated``, ``input_use``) of one run (see the module docstring); ``inputs`` as for
    :func:`effort_columns`."""
    if not log.t.size or log.u.ndim != 3 or not any(v.plant.saturation for v in exp.vehicles):
        return NAN, NAN
    inputs = inputs or Inputs.of(log.u)
    u = inputs.u
    limits = [v.vtype.input_limits(p) if v.plant.saturation else None
              for v, p in zip(exp.vehicles, _truth_params(exp))]
    lo = _slots(exp, u.shape[1], [None if b is None else b[0][0] for b in limits])  # NaN: no limit
    hi = _slots(exp, u.shape[1], [None if b is None else b[1][0] for b in limits])
    tol = 1e-9 * (1.0 + np.abs(hi) + np.abs(lo))
    u_lo, u_hi = inputs.lo, inputs.hi
    share = np.fmax.reduce(largest_deviation(u_lo, u_hi, (hi + lo) / 2) / ((hi - lo) / 2), axis=None)
    reach = (u_hi >= hi - tol) | (u_lo <= lo + tol)  # inputs that touch a limit at some tick
    if not reach.any():
        return 0.0, float(share)
    top, bottom = (hi - tol)[reach][:, None], (lo + tol)[reach][:, None]
    hit = ((u[reach] >= top) | (u[reach] <= bottom)).any(axis=0)  # (T,) some input at a limit
    return float(hit.mean()), float(share)
