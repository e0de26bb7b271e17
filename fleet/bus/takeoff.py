"""A rig's take-off from rest, between ARMED and the experiment's tick 0 (``initial: rest``).

Protocol (:mod:`fleet.bus.protocol`): once every rig and agent is ARMED the supervisor sends TAKEOFF.
Every vehicle of the rig that rests flies :class:`fleet.ramp.Ascent` (its own local regulator, the
descent's mirror: the first output ramped from the resting value to trim at ``ascent_rate``, the
command inside the input envelope, the state checked against the envelope every period; the
experiment's controller is not running, so its integrators stay at zero). A vehicle that starts at
trim has nothing to fly. The rig then reports AIRBORNE for each vehicle (``tick``: the periods its
take-off took) and, paced by the wall clock (realtime, or a real plant), hovers at trim with the same
regulator until the START's tick 0 is due; a lockstep simulated rig waits with its plant frozen (no
time passes), which is what the in-process simulator does (:mod:`fleet.sim.ascent`). A take-off that
fails (envelope, not airborne in time), an ABORT, a signal, the supervisor leaving the bus, or no
START within ``hold_timeout`` of being airborne: :func:`take_off` returns why, and the rig lands every
vehicle by its descent.
"""

from __future__ import annotations

import json
import math
import time
from typing import TYPE_CHECKING

from ..ramp import Ascent, rest_problem, told_outcome
from .protocol import INFO, Control, Status, start_check

#: what a rig's log line telling its take-off starts with (after ``info: rig <id>: ``), then the outcome as JSON
AIRBORNE_LINE = "airborne: "

if TYPE_CHECKING:
    import numpy as np

    from .flight import Flight
    from .rig import RigProcess


def told_take_offs(lines: list[str]) -> dict:
    """The take-offs the rigs told in the run's log lines (vehicle id -> outcome, JSON not yet checked)."""
    told = {}
    for line in lines:
        head, _, rest = line.partition(f": {AIRBORNE_LINE}")
        if not rest or not head.startswith(f"{INFO}rig "):
            continue
        try:
            told[head[len(f"{INFO}rig "):]] = json.loads(rest)
        except ValueError:
            continue
    return told


def check_rest(flight: "Flight") -> str | None:
    """At arming: does the vehicle of ``flight`` rest (:func:`fleet.ramp.rest_problem`)? If it does, its
    driver zeroes its counters there (``zero_at_rest``), the resting state as the offset."""
    driver, safety = flight.driver, flight.safety
    vt, cfg = safety.vtype, safety.cfg
    problem = rest_problem(driver, cfg, vt, safety.Ts, absolute=getattr(driver, "absolute_angles", True))
    if problem:
        return f"{flight.vid}: {problem}"
    zero = getattr(driver, "zero_at_rest", None)
    if zero is not None:
        zero(rest_state(flight))
    return None


def rest_state(flight: "Flight") -> "np.ndarray":
    """The resting state (SI, absolute): the design trim with the first output at the resting value."""
    reg = flight.safety.regulator
    x = reg.model.x0.copy()
    x[reg.k_out] = flight.safety.cfg.rest / reg.factor
    return x


def take_off(node: "RigProcess", flights: list["Flight"], run: int, wall_clock: bool) -> tuple:
    """Fly the take-off of every resting vehicle of ``flights`` and hover until START (see the module text).
    Returns ``(start, None)`` with the START control, or ``(None, reason)``: the rig must land them all.
    A supervisor that leaves the bus meanwhile (its liveliness token) is an ABORT."""
    watch = node.watch_supervisor()
    try:
        return _take_off(node, flights, run, wall_clock)
    finally:
        watch.undeclare()


def _take_off(node: "RigProcess", flights: list["Flight"], run: int, wall_clock: bool):
    Ts = flights[0].Ts
    climbing = []
    for f in flights:
        if node.exp.vehicles[f.index].at_rest:
            f.driver.enable()
            f.ascent = Ascent(f.safety.regulator, f.driver, f.safety.check_state)
            climbing.append(f)
    t0, passes = time.monotonic(), 0
    while climbing:
        if node.abort.is_set():
            return None, f"{node.abort_reason} during the take-off"
        # a real plant cannot wait: the vehicles already airborne hover while the others climb
        hovering = [f for f in flights if f.ascent is not None and f.ascent.airborne] if wall_clock else []
        with node.together():  # the simulated plants of the pass advance in one call
            for f in climbing:
                f.ascent.step()
            reason = _hover(flights, hovering)
        if reason:
            return None, reason
        failed = [f for f in climbing if f.ascent.failure]
        if failed:
            return None, "; ".join(f"{f.vid}: {f.ascent.failure}" for f in failed)
        climbing = [f for f in climbing if not f.ascent.airborne]
        passes += 1
        if wall_clock:
            _sleep_until_mono(t0 + passes * Ts)
    for f in flights:
        periods = round(f.ascent.airborne_at / Ts) if f.ascent is not None else 0  # (not the hover after it)
        if f.ascent is not None:
            event = {"event": "airborne", "vehicle": f.vid, **f.ascent.outcome()}
            print(json.dumps(event), flush=True)  # the trajectory in the rig's log, as the descent's
            node.info(f"{AIRBORNE_LINE}{json.dumps(told_outcome(f.ascent.outcome()))}", f.vid)
        node.status(Status.AIRBORNE, periods, vehicles=[f.vid])
    return _wait_for_start(node, flights, run, wall_clock, Ts)


def _hover(flights: list["Flight"], airborne: list["Flight"]) -> str | None:
    """One period of hover for every airborne vehicle; an envelope violation's reason."""
    for f in airborne:
        reason = f.ascent.hold()
        if reason:
            return f"{f.vid}: {reason}"
    return None


def _wait_for_start(node: "RigProcess", flights: list["Flight"], run: int, wall_clock: bool, Ts: float):
    """Hover (``wall_clock``) or wait until START, then until its tick 0 is one period away."""
    hold = min(f.safety.cfg.hold_timeout for f in flights)
    hovering = [f for f in flights if f.ascent is not None]
    if not wall_clock or not hovering:
        start = node.next_control({Control.START}, run, timeout=hold, check=start_check(Ts))
        if start is None or start[0] != Control.START:
            return None, f"no START within {hold:g} s of being airborne" if start is None else "aborted"
        return start, None
    t0, passes, start = time.monotonic(), 0, None
    while True:
        with node.together():
            reason = _hover(flights, hovering)
        if reason:
            return None, reason
        passes += 1
        due = t0 + passes * Ts
        if start is None:
            start = node.next_control({Control.START}, run, timeout=max(1e-4, due - time.monotonic()),
                                      check=start_check(Ts))
            if start is not None and start[0] != Control.START:
                return None, "aborted"
            if start is None and time.monotonic() - t0 > hold:
                return None, f"no START within {hold:g} s of being airborne"
        if node.abort.is_set():
            return None, node.abort_reason
        if start is not None:
            t_start = float(start[2][0]) if start[2].size else time.time()
            if time.time() + Ts >= t_start or not math.isfinite(t_start):
                return start, None  # the next period is the experiment's tick 0
        _sleep_until_mono(due)


def _sleep_until_mono(when: float) -> None:
    left = when - time.monotonic()
    if left > 0:
        time.sleep(left)
