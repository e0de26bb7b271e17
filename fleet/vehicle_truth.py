"""A truth plant's parameter set resolved once: its validated row, trim, actuator limits and friction
inertia, shared by the plant arrays (:mod:`fleet.sim.build`), the limits chain (:mod:`fleet.limits`)
and a sweep's effort metrics (:mod:`fleet.sweep.effort`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .memo import Memo


@dataclass(frozen=True)
class VehicleTruth:
    """What a truth plant's parameter set gives (read-only arrays, shared): the parameter row, the trim,
    the actuator limits and the inertia of the friction axis (None without one)."""

    values: np.ndarray  # (parameters,) in the type's order
    x0: np.ndarray      # (n,) trim state
    u0: np.ndarray      # (m,) trim input (hover), input units (V)
    lo: np.ndarray      # (m,) actuator limits, input units
    hi: np.ndarray
    inertia: float | None  # kg m^2 about the friction axis


#: vehicle truths kept per process, by type and parameter values
_truths: Memo[VehicleTruth] = Memo(256)


def vehicle_truth(vtype, params: dict[str, float], where: str) -> VehicleTruth:
    """The :class:`VehicleTruth` of ``vtype`` with ``params`` (validated by ``vtype.make_params``; ``where``
    names them in its error), computed once per type and parameter values: the runs of one scenario (its
    strategies) and the effort metrics of its rows share them."""
    return _truths.get((vtype, tuple(sorted(params.items()))), lambda: _resolve(vtype, params, where))


def _resolve(vtype, params: dict[str, float], where: str) -> VehicleTruth:
    array = vtype.make_params([params], [where])
    xs, us = vtype.trim(array)
    lo, hi = vtype.input_limits(array)
    inertia = float(vtype.friction_inertia(array)[0]) if vtype.friction_axis is not None else None
    arrays = [np.array(a[0], dtype=float) for a in (array.values, xs, us, lo, hi)]
    for a in arrays:
        a.setflags(write=False)
    return VehicleTruth(*arrays, inertia)
