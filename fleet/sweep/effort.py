"""Control effort of one run from its log: how far the inputs move from the hover trim, and how
much fast noise they carry.

Conventions (inputs in their own units: V for the tandem helicopter's motors):

* ``effort_peak``: max over ticks, vehicles and inputs of |u - u_trim|, u_trim the truth plant's
  trim input (:meth:`vehicles.base.VehicleType.trim`, the hover voltage of every motor);
* ``effort_rms``: rms of u - u_trim over every tick, vehicle and input;
* ``noise_rms``: rms of u minus its centred 0.1 s moving average (what is faster than about
  10 Hz: sensor noise and encoder steps passed to the motors), over every tick, vehicle and input.
"""

from __future__ import annotations

import numpy as np

NOISE_WINDOW = 0.1  # s, width of the moving average that noise_rms subtracts
NAN = float("nan")


def input_noise_rms(u: np.ndarray, ticks: int) -> float:
    """rms of u (T, N, m; NaN-padded) minus its centred moving average over ``ticks`` ticks."""
    from scipy.ndimage import uniform_filter1d

    fast = u - uniform_filter1d(u, max(1, ticks), axis=0, mode="nearest")
    return float(np.sqrt(np.nanmean(fast ** 2)))


def has_noise(exp) -> bool:
    """Whether some vehicle's truth plant measures with noise or through an encoder."""
    return any(any(s > 0 for s in v.plant.noise.values()) or v.plant.encoder_counts for v in exp.vehicles)


def effort_columns(exp, log) -> dict[str, float]:
    """``effort_peak``, ``effort_rms`` and ``noise_rms`` of one run (NaN without logged ticks)."""
    u = log.u
    if not log.t.size or u.ndim != 3:
        return {"effort_peak": NAN, "effort_rms": NAN, "noise_rms": NAN}
    trim = np.full(u.shape[1:], np.nan)
    for i, v in enumerate(exp.vehicles):
        vt = v.vtype
        trim[i, : vt.m] = vt.trim(vt.make_params([v.params], [f"fleet[{i}].params"]))[1][0]
    du = u - trim
    return {"effort_peak": float(np.nanmax(np.abs(du))), "effort_rms": float(np.sqrt(np.nanmean(du ** 2))),
            "noise_rms": input_noise_rms(u, int(round(NOISE_WINDOW * exp.run.control_rate)))}
