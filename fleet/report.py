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

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .experiment import Experiment
from .metrics import Inputs, StepResponses, first_change, l2_norms, step_responses, time_last
from .units import display_factor

#: an output whose errors (and excursions) stay below this fraction of the largest output's is not excited:
#: tables say so instead of printing numerical noise, figures leave it out
UNEXCITED = 1e-6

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
        The commands, in the units of ``r`` and ``z`` (a view of :func:`commands_time_last`'s array).
    """
    return np.moveaxis(commands_time_last(exp, time_last(r), time_last(z)), -1, 0)


def commands_time_last(exp: Experiment, r: np.ndarray, z: np.ndarray) -> np.ndarray:
    """:func:`commands` in the metrics' layout: ``r`` (p, T) and ``z`` (N, p, T) give ``c`` (N, p, T).

    Each command is its sources' weighted sum, edge by edge (the command map's diagonal blocks), so a
    vehicle's command is NaN only where a source it tracks is (not where some other vehicle's output is).
    """
    N, p, _ = z.shape
    wr, pairs = _command_weights(N, p, tuple(exp.edges))
    c = wr[:, :, None] * r[None]
    for i, j, w in pairs:  # one term per edge between vehicles
        c[i] += w[:, None] * z[j]
    return c


@lru_cache(maxsize=64)
def _command_weights(N: int, p: int, edges: tuple) -> tuple[np.ndarray, list]:
    """The command map's diagonal blocks: (weights of r (N, p), [(follower, leader, weights (p,)), ...])."""
    from designs import Topology

    Gr, Gz = Topology.from_edges(N, edges, unit_sum=False).command_matrices(p)
    wr = np.einsum("ikk->ik", Gr.reshape(N, p, p))         # (N, p): weight of r_k in c_ik
    wz = np.einsum("ikjk->ijk", Gz.reshape(N, p, N, p))    # (N, N, p): weight of z_jk in c_ik
    wr.setflags(write=False)  # shared by every call with these edges
    return wr, [(i, j, wz[i, j]) for i, j in zip(*np.nonzero(np.any(wz != 0.0, axis=2)))]


def l2(e: np.ndarray, t: np.ndarray) -> float:
    """The continuous L2 norm ``sqrt(integral e(t)^2 dt)`` by the trapezoidal rule
    (:func:`fleet.metrics.l2_norms` of one signal).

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
    return float(l2_norms(e, t))


def step_metrics(t: np.ndarray, y: np.ndarray, c: np.ndarray, t_ref: float | None) -> dict | None:
    """Step response of output y tracking command c: rise (10-90 %), overshoot (%), 2 % settling
    time (s from t_ref, null if y is outside the band at the end) and ``basis``
    (:func:`fleet.metrics.step_responses` of one signal, whose notes give the bases).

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
        ``t_ref``), ``step`` (the command's net change) and ``basis`` ("step" or "range"); None when
        the command does not move or there is no reference change.
    """
    return step_responses(t, y[None], c[None], np.nan if t_ref is None else t_ref).entry(0)


#: reference segments a step response is computed for (waypoints: a flight out and back, see ``basis``)
STEP_SEGMENTS = ("step", "waypoints")


def not_a_step(exp: Experiment, channel: str) -> str | None:
    """The segment kinds of ``channel``'s reference when it is not made of steps (or waypoints): a
    sine, PRBS or multisine has no step response; None when it is a step reference (or has none)."""
    kinds = sorted({next(iter(seg), "?") for seg in exp.reference.get(channel, [])})
    return ", ".join(kinds) if any(kind not in STEP_SEGMENTS for kind in kinds) else None


@dataclass
class RunMetrics:
    """Every tracking and input metric of one run's log, as arrays over (vehicles, outputs) or
    (vehicles, inputs): what report.json and a sweep's result row are both written from.

    Conventions: errors ``e = c - z`` with the commands of :func:`commands`; outputs in display units
    (deg, m: ``factors``); inputs absolute in their own units (V); NaN where a value does not exist.
    """

    factors: np.ndarray        # (N, p) display factor of each vehicle's output (value_display = f * value_SI)
    l2: np.ndarray             # (N, p) L2 norm of e, deg*s^0.5 or m*s^0.5 (fleet.metrics.l2_norms)
    final_error: np.ndarray    # (N, p) e at the last tick, display units; NaN without ticks
    steps: StepResponses       # (N, p) step responses, from the first change of each output's reference
    not_a_step: list           # (p,) the reference's segment kinds of an output that is not a step reference, else None
    peak_input: np.ndarray     # (N, m_max) max |u| over the ticks, NaN for padding and without ticks
    inputs: Inputs             # the inputs in the metrics' layout and their extremes (for the input metrics)


def run_metrics(exp: Experiment, log) -> RunMetrics:
    """The metrics of one run's log (``t`` s, ``r`` (T, p), ``z`` (T, N, p) SI deviations, ``u``
    (T, N, m) absolute), computed over every vehicle and output at once."""
    t = log.t
    r, z = time_last(log.r), time_last(log.z)
    c = commands_time_last(exp, r, z)
    factors = np.array([[display_factor(o.unit)[0] for o in v.vtype.outputs[: len(exp.channels)]]
                        for v in exp.vehicles])
    kinds = [not_a_step(exp, name) for name in exp.channels]
    steps = step_responses(t, z, c, np.where([k is None for k in kinds], first_change(t, r), np.nan), factors)
    e = np.subtract(c, z, out=c)  # the commands are not needed any more
    e *= factors[:, :, None]  # display units
    final_error = e[..., -1].copy() if t.size else np.full(factors.shape, np.nan)
    inputs = Inputs.of(log.u)
    return RunMetrics(factors=factors, l2=l2_norms(e, t, overwrite=True), final_error=final_error, steps=steps,
                      not_a_step=kinds, peak_input=inputs.peak, inputs=inputs)


def tracking_report(exp: Experiment, strategy: str, log, metrics: RunMetrics | None = None) -> dict:
    """The ``report.json`` content for one run (the same code for every backend).

    Parameters
    ----------
    exp : Experiment
        The experiment flown.
    strategy : str
        The strategy's name.
    log : RunLog
        The run's log (SI units, deviation variables for ``r``, ``z``).
    metrics : RunMetrics, optional
        :func:`run_metrics` of the log when the caller has it.

    Returns
    -------
    dict
        ``experiment``, ``strategy``, ``status``, ``message``, ``duration`` (s), ``norm`` (the
        definition), ``units``, ``pairs`` (``r -> heli1``, ...), ``errors[output]`` (one L2
        error per vehicle, deg·s^0.5 for angles, m·s^0.5 for lengths), ``totals[output]``,
        ``vehicles`` (per output: final error and step response; peak inputs) and, for bus runs,
        ``timing``. The layout is described in ``docs/getting-started.md`` ("What a run writes").
    """
    m = metrics or run_metrics(exp, log)
    t = log.t
    errors, totals, units = {}, {}, {}
    per_vehicle = [{"id": v.id, "type": v.vtype.name, "outputs": {}, "peak_input": {}} for v in exp.vehicles]
    for k, name in enumerate(exp.channels):
        shown = [display_factor(v.vtype.outputs[k].unit)[1] for v in exp.vehicles]
        names = sorted({f"{unit}*s^0.5" for unit in shown})
        # mixed fleets (e.g. elevation in deg tracked as altitude in m): one unit per vehicle
        units[name] = names[0] if len(names) == 1 else [f"{unit}*s^0.5" for unit in shown]
        errs = m.l2[:, k].tolist()
        errors[name] = errs
        totals[name] = float(sum(errs))
        for i, unit_i in enumerate(shown):
            if m.not_a_step[k] is None:
                step = m.steps.entry((i, k))
            else:
                step = {"rise_time": None, "overshoot_percent": None, "settling_time": None, "step": None,
                        "basis": "not a step reference", "reference": m.not_a_step[k]}
            per_vehicle[i]["outputs"][name] = {
                "unit": unit_i,
                "final_error": float(m.final_error[i, k]) if t.size else None,
                "step_response": step,
            }
    for i, v in enumerate(exp.vehicles):
        for j, sig in enumerate(v.vtype.inputs):
            per_vehicle[i]["peak_input"][sig.name] = {"value": float(m.peak_input[i, j]) if t.size else None,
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
