"""One vehicle's part of a run in a rig process: its driver, safety supervisor, tick state,
publishers and, at every end of the run, its controlled descent.

A rig process (:class:`fleet.bus.rig.RigProcess`) flies one :class:`Flight` per vehicle it
serves in one tick loop; every method here is called by that loop (the ``*_tick`` ones with the
rig's lock held, since the command callback touches :attr:`Flight.run` too).
"""

from __future__ import annotations

import json
import math
import time
from typing import TYPE_CHECKING


from .drivers import Driver, DriverError
from .events import AirborneEvent, SafetyEvent, event_payload
from .keys import vehicle_key
from .protocol import Outbox, Status
from .rigrun import RigRun, TruthBatcher, truth_batch
from ..ramp import Ascent
from .safety import Descent, SafetySupervisor
from ..wire import Kind

if TYPE_CHECKING:
    from .rig import RigProcess


class Flight:
    """Vehicle ``vid`` (index ``index`` of experiment ``exp``) flown by rig process ``node``."""

    def __init__(self, node: "RigProcess", vid: str, index: int, exp, driver: Driver, safety: SafetySupervisor,
                 realtime: bool):
        self.node, self.vid, self.index, self.driver, self.safety = node, vid, index, driver, safety
        self.Ts, self.ticks, self.realtime = exp.control_period, exp.run.ticks, realtime
        vt = exp.vehicles[index].vtype
        self.outputs = list(vt.output_states)
        # the divergence check is relative to the driver's trim; before its first command the vehicle
        # holds the driver's initial input (motors off on hardware)
        self.run = RigRun(index, vt, driver, safety, realtime, driver.initial_input(), driver.trim[0],
                          exp.run.divergence_limit)
        self.rate = exp.run.control_rate
        self.flying = False
        self.descent: Descent | None = None
        self.ascent: Ascent | None = None  # the take-off from rest, before tick 0 (fleet.bus.takeoff)
        self.landing: tuple[str, int, int, Status, float] | None = None  # reason, tick, exit code, status, t_trigger
        self.code: int | None = None  # the exit code, once landed
        # the typed safety events (fleet.bus.events), from arming on: a flight may land before it begins;
        # a congested link drops one rather than hold up a descent (the rig's stdout line keeps it)
        self.event_out = Outbox(node.session, vehicle_key(node.fleet, vid, "event"), Kind.EVENT, index, vid,
                                block=False)

    # --------------------------------------------------------------- the run
    def begin(self, bundled: bool = False) -> None:
        """Publishers up, actuators energised: the vehicle flies from tick 0. ``bundled``: its host
        sends its state in a bundle (:mod:`fleet.bus.bundles`); its own ``state`` key then only
        goes out while somebody subscribes to it (a monitor)."""
        key = lambda topic: vehicle_key(self.node.fleet, self.vid, topic)  # noqa: E731
        session, block = self.node.session, not self.realtime
        # lockstep must lose nothing (publishers block); in realtime a late sample is worthless and
        # blocking would stall the rig behind a slow subscriber, so congested samples are dropped
        self.state_out = Outbox(session, key("state"), Kind.STATE, self.index, self.vid, block=block,
                                only_if_matched=bundled)
        self.z_out = Outbox(session, key("z"), Kind.Z, self.index, self.vid, block=block, only_if_matched=True)
        self.truth_out = TruthBatcher(Outbox(session, key("truth"), Kind.STATE, self.index, self.vid),
                                      truth_batch(self.rate), self.Ts)
        self.driver.enable()
        self.flying = True

    def close_tick(self, k: int, abort: str | None) -> None:
        """(lock held) Tick k is due: the previous tick closes (an abort, with its reason, faults the
        run first); its checks follow in :meth:`check_tick`, after the rig host's group advanced."""
        run = self.run
        if abort:
            run.fail(abort, 6)
        if k > 0 and not run.fault:
            run.close_tick(check=False)  # realtime: without a command the held input flies on (a miss)

    def check_tick(self, k: int) -> None:
        """(lock held) The checks of the tick closed by :meth:`close_tick` (its plant's state, the watchdog)."""
        if k > 0 and not self.run.fault:
            self.run.check_tick()

    def skip_ticks(self, k: int, skip: int, jitter: float) -> None:
        """(lock held) The host overran ticks k .. k+skip-1: they fly on the held input without
        publishing (misses); a real plant is not read in between (no back-to-back reads)."""
        run = self.run
        for s in range(skip):
            if run.fault:
                break
            run.open_tick(k + s, jitter - s * self.Ts, read=self.driver.simulated)
            if run.fault:
                break
            run.close_tick()  # (not deferred: the plant advanced and is checked)
        if skip:
            self.driver.resync()

    def open_tick(self, k: int, jitter: float, deadline: float | None) -> list:
        """(lock held) Measure tick k (unless the run faulted or is over) and stamp its publication
        time, so that its command may come back as soon as :meth:`publish` has sent it (a bundling
        rig host stamps again when it sends the bundle); the rows of the ticks closed before it, to
        publish outside the lock."""
        run = self.run
        self.publishing = not run.fault and k < self.ticks
        if self.publishing:
            self.y = run.open_tick(k, jitter, deadline=deadline)
            self.publishing = not run.fault
            if self.publishing:
                run.pub_ns[k] = time.time_ns()
        return run.final_rows(before=k - 1)

    def publish(self, k: int) -> None:
        """Outside the lock (the command callback must not wait for the other vehicles' sends): the
        state of tick k opened by :meth:`open_tick`, stamped with its time."""
        if self.publishing:
            self.state_out.send(self.y, tick=k, t_sim=k * self.Ts, t_wall_ns=self.run.pub_ns[k])

    def after_tick(self, k: int, rows: list) -> None:
        """Outside the lock: the closed rows out, the outputs to monitors; a fault or the end of
        the run starts the landing."""
        self.truth_out.emit(rows)
        if self.run.fault:
            self.start_landing(self.run.fault, k, self.run.fault_code, Status.ABORTED)
        elif k == self.ticks:
            self.start_landing("run completed", self.ticks - 1, 0, Status.DONE)
        else:
            self.z_out.send(self.y[self.outputs], tick=k, t_sim=k * self.Ts)

    # --------------------------------------------------------------- landing
    def start_landing(self, reason: str, k: int, code: int, status: Status) -> None:
        """Every end of a run: commands no longer reach the driver, the closed ticks' rows go out, a
        fault is told to the bus (ABORTED/ERROR) before the descent starts."""
        t_trigger = time.time()
        self.flying = False
        self.node.detach(self)
        try:
            if hasattr(self, "truth_out"):  # begun
                self.truth_out.emit(self.run.final_rows())
                self.truth_out.flush()
        finally:
            self.landing = (reason, k, code, status, t_trigger)
            if status != Status.DONE:
                self.node.status(status, k, reason, [self.vid])
            self.tell(self._event("landing"))
            try:
                self.descent = Descent(self.safety, self.driver)
            except DriverError as exc:
                self._landed(self._no_descent(exc))

    def step_landing(self) -> None:
        """Fly one period of the descent (landed: motors off, the outcome told)."""
        if self.descent is None or self.code is not None:
            return
        try:
            if self.descent.step():
                self._landed(self.descent.finish())
        except DriverError as exc:  # e.g. the board's watchdog already dropped the outputs to 0 V
            self._landed(self._no_descent(exc))

    @property
    def landed(self) -> bool:
        return self.code is not None

    def _no_descent(self, exc: DriverError) -> dict:
        self.driver.safe_state()
        return {"landed": False, "descent_s": 0.0, "output": None, "trajectory": [], "driver": f"no descent: {exc}"}

    def _event(self, kind: str, outcome: dict | None = None, t_safe: float | None = None) -> SafetyEvent:
        """The typed event (:class:`fleet.bus.events.SafetyEvent`) of the landing begun, or (``outcome``
        of the descent) of the safe state reached."""
        reason, k, code, status, t_trigger = self.landing
        out = outcome or {}
        finite = lambda v: float(v) if isinstance(v, (int, float)) and math.isfinite(v) else None  # noqa: E731
        u = out.get("u_before_off")
        return SafetyEvent(
            kind=kind, vehicle=self.vid, reason=reason[:500], status=status.name, tick=max(k, 0), code=code,
            t_trigger=t_trigger, t_safe=t_safe, landed=out.get("landed") if outcome else None,
            descent_s=finite(out.get("descent_s")), output=finite(out.get("output")), landing=finite(out.get("landing")),
            u_before_off=[finite(v) or 0.0 for v in u][:16] if isinstance(u, list) else None,
            driver=str(out["driver"])[:500] if out.get("driver") else None)

    def tell(self, event: SafetyEvent | AirborneEvent) -> None:
        """``event`` on the vehicle's ``event`` key (a bus error must not stop the take-off or the landing)."""
        try:
            if self.event_out is not None:
                self.event_out.send(event_payload(event), tick=event.tick, t_sim=event.tick * self.Ts)
        except Exception as exc:  # noqa: BLE001 - the descent goes on whatever the bus does
            self.node.say(f"{event.kind} event not sent: {type(exc).__name__}: {exc}", self.vid)

    def _landed(self, outcome: dict) -> None:
        """The outcome printed (one JSON line per vehicle) and sent as a typed ``safe_state`` event; a
        completed run is DONE now."""
        reason, k, code, status, t_trigger = self.landing
        t_safe = time.time()
        line = {"event": "safe_state", "vehicle": self.vid, "reason": reason, "tick": k,
                "t_trigger": t_trigger, "t_safe": t_safe, **outcome}
        try:
            print(json.dumps(line), flush=True)
        except OSError:  # the log's disk may be full: the bus event below still carries it
            pass
        event = self._event("safe_state", outcome, t_safe)
        self.tell(event)
        text = f"rig {self.vid}: landed ({reason}), descent {event.descent_s or 0.0:.2f} s" + \
            ("" if event.landed else ", not down: " + (event.driver or "descent ended before the landing height"))
        if status == Status.DONE:
            self.node.info(text, self.vid)
            self.node.status(Status.DONE, self.ticks - 1, vehicles=[self.vid])
        else:
            self.node.log(self.vid, text)
        self.code = code

    def close(self) -> None:
        """Publishers down, actuators off (whatever happened)."""
        self.driver.disable()
        for name in ("state_out", "z_out", "truth_out"):
            out = getattr(self, name, None)
            if out is not None:
                out.close()

    def release(self) -> None:
        """The event publisher down, once the flight is over (landed, or never begun)."""
        if self.event_out is not None:
            self.event_out.close()
            self.event_out = None
