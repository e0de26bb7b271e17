"""Tracking-error reports computed from a run log (the same code for every backend).

Definition (Liu & Nowotny eq 40): for every performance output and every vehicle i,
``e_i = || c_i - z_i ||`` with ``c_i`` the command vehicle i tracks, rebuilt from the logged
true outputs and the topology (``c_1 = r``, ``c_i = z_{i-1}`` in the serial chain, so the list
is ``[e_1, e_12, e_23, ...]``), and ``E = sum_i e_i``. The norm is the continuous L2 norm
``sqrt(integral_0^T e(t)^2 dt)`` over the logged run, trapezoidal rule on the logged ticks,
with e in degrees for angles and metres for lengths (values in deg s^0.5 or m s^0.5). The logged run
is the experiment's window from tick 0 on: a take-off from rest before it (``initial: rest``) is
reported in its own section (``ascent``) and not counted.
"""

from __future__ import annotations

import math

import numpy as np

from .experiment import Experiment
from .units import display_factor

NORM = ("continuous L2 norm sqrt(integral_0^T e(t)^2 dt) of each vehicle's tracking error e_i = c_i - z_i "
        "over the logged run (trapezoidal rule on the control ticks); c_1 = r for the leader and c_i = the "
        "output of the vehicle it tracks (z_{i-1} in the serial chain), so errors = [e_1, e_12, e_23, ...] "
        "(Liu & Nowotny eq 40); e in degrees for angles and metres for lengths, so values are in "
        "deg*s^0.5 or m*s^0.5 (each vehicle in its own output's unit); totals = sum over vehicles; the run is "
        "the experiment's window from tick 0 on (a take-off from rest before it is not counted)")
ASCENT = ("take-off from rest before tick 0 (initial: rest): a local LQ regulator ramps the first output from "
          "the resting value to trim at the safety settings' ascent_rate inside the envelope, the experiment's "
          "controller and its integrators idle; the clock starts once every vehicle is airborne; seconds per vehicle")


def commands(exp: Experiment, r: np.ndarray, z: np.ndarray) -> np.ndarray:
    """The command each vehicle tracks, rebuilt from the reference and the outputs.

    ``c = Gr r + Gz z`` with the topology's own command map
    (:meth:`designs.Topology.command_matrices`): ``c_1 = r`` and ``c_i = z_{i-1}`` in a serial chain.

    Parameters
    ----------
    exp : Experiment
        The experiment (its topology's edges).
    r : ndarray, shape (T, p)
        The reference, deviations from trim, SI units.
    z : ndarray, shape (T, N, p)
        The vehicles' performance outputs, deviations from trim, SI units.

    Returns
    -------
    ndarray, shape (T, N, p)
        The commands, in the units of ``r`` and ``z``.
    """
    from designs import Topology

    T, N, p = z.shape
    Gr, Gz = Topology.from_edges(N, exp.edges, unit_sum=False).command_matrices(p)
    return (r @ Gr.T + z.reshape(T, N * p) @ Gz.T).reshape(T, N, p)


def l2(e: np.ndarray, t: np.ndarray) -> float:
    """The continuous L2 norm ``sqrt(integral e(t)^2 dt)`` by the trapezoidal rule.

    Parameters
    ----------
    e : ndarray, shape (T,)
        The error at each tick, in its unit (reports use degrees for angles, metres for lengths).
    t : ndarray, shape (T,)
        The ticks' times in s.

    Returns
    -------
    float
        The norm in the error's unit times s^0.5 (deg·s^0.5 in reports); 0 for fewer than two ticks.

    Examples
    --------
    >>> import numpy as np
    >>> from fleet.report import l2
    >>> t = np.linspace(0.0, 4.0, 4001)                # s
    >>> l2(np.ones_like(t), t)                          # 1 deg held for 4 s
    2.0
    """
    return math.sqrt(float(np.trapezoid(e * e, t))) if t.shape[0] > 1 else 0.0


def step_metrics(t: np.ndarray, y: np.ndarray, c: np.ndarray, t_ref: float | None) -> dict | None:
    """Step response of output y tracking command c: rise (10-90 %), overshoot (%), 2 % settling
    time (s from t_ref, null if y is outside the band at the end) and ``basis``.

    Parameters
    ----------
    t : ndarray, shape (T,)
        The ticks' times in s.
    y : ndarray, shape (T,)
        The output, display units (deg, m).
    c : ndarray, shape (T,)
        The command it tracks, same units.
    t_ref : float or None
        Time in s of the reference change the settling time counts from (None: no change).

    Returns
    -------
    dict or None
        ``rise_time`` (s), ``overshoot_percent`` (% of the step), ``settling_time`` (s after
        ``t_ref``), ``step`` (the command's net change) and ``basis``; None when the command
        does not move or there is no reference change.

    Notes
    -----
    ``basis = "step"``: the command's net change ``c[-1] - c[0]`` is at least half its range, so the
    run is a step response and the band is 2 % of that step. ``basis = "range"``: a command that
    returns (waypoints out and back) has no step worth the name; the band is 2 % of the command's
    range (max - min), the settling time is when y last entered it around the final command, and
    rise and overshoot are null (they would divide by a net change of a few hundredths).
    """
    if t_ref is None or t.size < 2:
        return None
    delta = float(c[-1] - c[0])
    span = float(np.ptp(c))
    if span < 1e-9:
        return None
    if abs(delta) >= 0.5 * span:
        progress = (y - y[0]) / delta
        above10 = np.nonzero(progress >= 0.1)[0]
        above90 = np.nonzero(progress >= 0.9)[0]
        rise = float(t[above90[0]] - t[above10[0]]) if above90.size and above10.size else None
        overshoot = max(0.0, float(np.max((y - c[-1]) / delta)) * 100.0)
        band, basis = 0.02 * abs(delta), "step"
    else:
        rise, overshoot, band, basis = None, None, 0.02 * span, "range"
    outside = np.nonzero(np.abs(y - c[-1]) > band)[0]
    settled = outside.size == 0 or outside[-1] < t.shape[0] - 1
    settling = (float(t[outside[-1] + 1] - t_ref) if outside.size else 0.0) if settled else None
    return {"rise_time": rise, "overshoot_percent": overshoot, "settling_time": settling, "step": delta,
            "basis": basis}


def tracking_report(exp: Experiment, strategy: str, log) -> dict:
    """The ``report.json`` content for one run (the same code for every backend).

    Parameters
    ----------
    exp : Experiment
        The experiment flown.
    strategy : str
        The strategy's name.
    log : RunLog
        The run's log (SI units, deviation variables for ``r``, ``z``).

    Returns
    -------
    dict
        ``experiment``, ``strategy``, ``status``, ``message``, ``duration`` (s), ``norm`` (the
        definition), ``units``, ``pairs`` (``r -> heli1``, ...), ``errors[output]`` (one L2
        error per vehicle, deg·s^0.5 for angles, m·s^0.5 for lengths), ``totals[output]``,
        ``vehicles`` (per output: final error and step response; peak inputs) and, for bus runs,
        ``timing``. The layout is described in ``docs/getting-started.md`` ("What a run writes").
    """
    t, r, z = log.t, log.r, log.z
    c = commands(exp, r, z)
    errors, totals, units = {}, {}, {}
    per_vehicle = [{"id": v.id, "type": v.vtype.name, "outputs": {}, "peak_input": {}} for v in exp.vehicles]
    for k, name in enumerate(exp.channels):
        factors = [display_factor(v.vtype.outputs[k].unit) for v in exp.vehicles]
        names = sorted({f"{unit}*s^0.5" for _, unit in factors})
        # mixed fleets (e.g. elevation in deg tracked as altitude in m): one unit per vehicle
        units[name] = names[0] if len(names) == 1 else [f"{unit}*s^0.5" for _, unit in factors]
        errs = [l2(factors[i][0] * (c[:, i, k] - z[:, i, k]), t) for i in range(exp.N)]
        errors[name] = errs
        totals[name] = float(sum(errs))
        moved = np.nonzero(np.abs(r[:, k] - r[0, k]) > 1e-12)[0] if t.size else np.array([], dtype=int)
        t_ref = float(t[moved[0]]) if moved.size else None
        for i, v in enumerate(exp.vehicles):
            f_i, unit_i = display_factor(v.vtype.outputs[k].unit)
            per_vehicle[i]["outputs"][name] = {
                "unit": unit_i,
                "final_error": float(f_i * (c[-1, i, k] - z[-1, i, k])) if t.size else None,
                "step_response": step_metrics(t, f_i * z[:, i, k], f_i * c[:, i, k], t_ref),
            }
    for i, v in enumerate(exp.vehicles):
        for j, sig in enumerate(v.vtype.inputs):
            per_vehicle[i]["peak_input"][sig.name] = {"value": float(np.nanmax(np.abs(log.u[:, i, j]))) if t.size else None,
                                                     "unit": sig.unit}
    for i, v in enumerate(exp.vehicles):
        if v.estimator is not None:  # the controller fed back its Kalman filter's estimate (fleet.estimator)
            per_vehicle[i]["estimator"] = {"type": "kalman",
                                           "measured": [v.vtype.states[k].name for k in v.estimator.measured]}
    pairs = [_pair_name(exp, i) for i in range(exp.N)]
    return {
        "experiment": exp.name,
        "strategy": strategy,
        "status": log.status,
        "message": log.message,
        "duration": float(t[-1]) if t.size else 0.0,
        "norm": NORM,
        "units": units,
        "pairs": pairs,
        "errors": errors,
        "totals": totals,
        "vehicles": per_vehicle,
        "conventions": "reference and outputs are deviations from each vehicle's trim; u = u0 - K x_aug",
        **({"ascent": ascent} if (ascent := ascent_section(exp, log)) else {}),
        **({"timing": log.meta["timing"]} if "timing" in log.meta else {}),
        **({"bus_messages": log.meta["bus_messages"]} if log.meta.get("bus_messages") else {}),
        **({"safety_events": log.meta["safety_events"]} if log.meta.get("safety_events") else {}),
        **({"bus_drops": log.meta["bus_drops"]} if log.meta.get("bus_drops") else {}),
    }


def ascent_section(exp: Experiment, log) -> dict | None:
    """The take-off's section of the report: its definition and each vehicle's duration (s), from the
    simulator's :class:`fleet.runlog.AscentLog` or the rigs' outcomes (``meta["ascent"]``); None without one."""
    if log.meta.get("ascent"):
        seconds = {vid: outcome.get("ascent_s") for vid, outcome in log.meta["ascent"].items()}
    elif getattr(log, "ascent", None) is not None:
        seconds = {v.id: float(s) for v, s in zip(exp.vehicles, log.ascent.seconds)}
    else:
        return None
    return {"definition": ASCENT, "seconds": seconds}


def _pair_name(exp: Experiment, i: int) -> str:
    sources = [e for e in exp.edges if e.follower == i]
    names = ["r" if e.leader is None else exp.vehicles[e.leader].id for e in sources]
    return f"{'+'.join(names)} -> {exp.vehicles[i].id}"
