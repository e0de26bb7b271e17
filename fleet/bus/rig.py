"""A rig process: owns one vehicle's plant (simulated or real) and ticks it on the bus.

Lifecycle: announce (liveliness token + metadata queryable) -> wait for ARM -> fetch the run
configuration -> check that the experiment's vehicle matches this rig (type and parameters)
-> ARMED -> START -> tick (see :mod:`fleet.bus.protocol` for the timing model) -> DONE ->
back to waiting (or exit with ``once``).
"""

from __future__ import annotations

import gc
import json
import math
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import zenoh

from ..experiment import ExperimentError, resolve_experiment
from ..pipeline import prepare
from .drivers import Driver, DriverError, QuanserConfig, QuanserDriver, SimDriver
from .hosttuning import CpuWakeLatency
from .keys import vehicle_key
from .node import BusNode
from .presence import announce_rig
from .protocol import Control, Outbox, ProtocolError, Role, Status, fetch_config
from .safety import SafetyConfig, SafetyConfigError, SafetySupervisor
from .security import Security
from .wire import Kind

PARAM_RTOL = 1e-9


class RigProcess(BusNode):
    role = Role.RIG

    def __init__(self, fleet: str, vehicle: str, vehicle_type: str, params: dict[str, float], driver: str,
                 connect: list[str], rig_config: str | None = None, rate_hz: float = 0.0,
                 security: Security | None = None, lowlatency: bool = True, connect_timeout: float = 60.0,
                 console: Callable[[str], None] | None = None):
        super().__init__(fleet, vehicle, connect, connect_timeout, security=security, lowlatency=lowlatency,
                         console=console)
        self.vehicle_type, self.params, self.driver_name = vehicle_type, params, driver
        self.rig_config = rig_config
        self.presence = announce_rig(self.session, fleet, vehicle, vehicle_type=vehicle_type, parameters=params,
                                     rate_hz=rate_hz, driver=driver)
        self._lock = threading.Condition()  # guards the driver and the tick state shared with _on_cmd
        self._run: RigRun | None = None

    # ----------------------------------------------------------------- serving
    def run_once(self, run: int) -> int:
        try:
            config = fetch_config(self.session, vehicle_key(self.fleet, self.vehicle, "config"))
            exp = resolve_experiment(config["experiment"], Path(f"<bus {self.fleet}>/experiment.yaml"))
            index = [v.id for v in exp.vehicles].index(self.vehicle)
            self.check_match(exp, index)
            prep = prepare(exp)
            self.safety = SafetySupervisor(SafetyConfig.for_vehicle(self.vehicle_type, self.rig_config),
                                           exp.vehicles[index].vtype, prep.models[index], exp.control_period)
            driver = self.make_driver(exp, index, prep.models[index])
            driver.open()
        except (ProtocolError, ExperimentError, DriverError, SafetyConfigError, ValueError) as exc:
            self.status(Status.REFUSED, 0, str(exc))
            return 3
        try:
            driver.warm_up()
            gc.collect()  # the one-off work before ARMED: tick 0 may be due soon after START
            self.status(Status.ARMED)
            start = self.next_control({Control.START}, run, timeout=60.0)
            if start is None or start[0] != Control.START:
                driver.safe_state()
                self.status(Status.ABORTED, 0, "no START within 60 s of arming" if start is None else "aborted")
                return 4
            t_start = float(start[2][0]) if start[2].size else time.time()
            with CpuWakeLatency(config["mode"] == "realtime" and config.get("host_tuning", True)) as wake:
                if wake.state not in ("held", "off"):
                    self.info(f"CPU wake-up latency request {wake.state}")
                return self.tick(exp, index, driver, config["mode"], t_start)
        except Exception as exc:  # noqa: BLE001 - any internal error: safe state, report, stay up
            driver.safe_state()
            self.status(Status.ERROR, 0, f"{type(exc).__name__}: {exc}")
            return 5
        finally:
            driver.close()

    def check_match(self, exp, index: int) -> None:
        """A rig only arms for an experiment whose vehicle type and parameters are its own."""
        v = exp.vehicles[index]
        if v.vtype.name != self.vehicle_type:
            raise ProtocolError(f"experiment {exp.name!r} wants a {v.vtype.name} as {self.vehicle}, "
                                f"this rig is a {self.vehicle_type}")
        for name, value in v.params.items():
            mine = self.params.get(name)
            if mine is None or not math.isclose(mine, value, rel_tol=PARAM_RTOL, abs_tol=1e-12):
                raise ProtocolError(f"experiment {exp.name!r}: parameter {name} of {self.vehicle} is {value!r}, "
                                    f"this rig has {mine!r}")

    def make_driver(self, exp, index: int, model) -> Driver:
        if self.driver_name == "sim":
            return SimDriver(exp, index, model)
        if self.driver_name == "quanser":
            if self.rig_config is None:
                raise DriverError("driver 'quanser' needs --rig-config FILE (encoder and DAC channels, gains)")
            return QuanserDriver(QuanserConfig.load(self.rig_config, exp.control_period))
        raise DriverError(f"unknown driver {self.driver_name!r} (sim, quanser)")

    # ----------------------------------------------------------------- ticking
    def _on_cmd(self, sample: zenoh.Sample) -> None:
        """A command for the tick in progress is applied at once (on zenoh-python's callback thread)."""
        t_recv = time.time_ns()
        msg = self.drops.decode(sample.payload.to_bytes())
        if msg is None:
            return
        with self._lock:
            run = self._run
            if run is None:
                self.drops.drop("idle", "command while not ticking")
            elif msg.kind != Kind.CMD or msg.vehicle != run.index or msg.payload.size != run.m + 2 * run.p:
                self.drops.drop("kind", "not a command for this rig")
            else:
                try:
                    why = run.command(msg.tick, msg.payload, t_recv)
                except Exception as exc:  # noqa: BLE001 - a driver error: the main thread lands the rig
                    run.fail(f"internal error applying the command: {type(exc).__name__}: {exc}", 5)
                    why = None
                if why:
                    self.drops.drop(why, f"command for tick {msg.tick} at tick {run.k}")
                else:
                    self._lock.notify_all()  # lockstep waits for it (nobody waits in realtime)

    def tick(self, exp, index: int, driver: Driver, mode: str, t_start: float) -> int:
        """Fly one run; see :mod:`fleet.bus.protocol` for the timing model. Returns an exit code."""
        vt = exp.vehicles[index].vtype
        Ts = exp.control_period
        ticks = exp.run.ticks
        realtime = mode == "realtime"
        key = lambda topic: vehicle_key(self.fleet, self.vehicle, topic)  # noqa: E731
        # lockstep must lose nothing (publishers block); in realtime a late sample is worthless and
        # blocking would stall the rig behind a slow subscriber, so congested samples are dropped
        state_out = Outbox(self.session, key("state"), Kind.STATE, index, self.vehicle, block=not realtime)
        z_out = Outbox(self.session, key("z"), Kind.Z, index, self.vehicle, block=not realtime, only_if_matched=True)
        truth_out = TruthBatcher(Outbox(self.session, key("truth"), Kind.STATE, index, self.vehicle),
                                 truth_batch(exp.run.control_rate), Ts)
        x0 = driver.x0_design if isinstance(driver, SimDriver) else np.zeros(vt.n)
        u0 = driver.plant.u0.copy() if isinstance(driver, SimDriver) else np.zeros(vt.m)
        run = RigRun(index, vt, driver, self.safety, realtime, u0, x0, exp.run.divergence_limit)
        cmd_sub = self.session.declare_subscriber(key("cmd"), zenoh.handlers.Callback(self._on_cmd, indirect=True))
        outputs = list(vt.output_states)

        def detach_and_publish() -> None:
            """Commands no longer touch the driver or the rows; the closed ticks' rows go out."""
            with self._lock:
                self._run = None
            truth_out.emit(run.final_rows())
            truth_out.flush()

        def land(reason: str, k: int, code: int, status: Status) -> int:
            """Every end of a run: the closed ticks' rows out, the descent flown, motors off, the
            outcome printed and logged. A fault is told to the bus (ABORTED/ERROR) before the
            descent; a completed run is DONE once the vehicle has landed."""
            t_trigger = time.time()
            detach_and_publish()
            if status != Status.DONE:
                self.status(status, k, reason)
            try:
                outcome = self.safety.descend(driver, wall_clock=realtime or not isinstance(driver, SimDriver))
            except DriverError as exc:  # e.g. the board's watchdog already dropped the outputs to 0 V
                driver.safe_state()
                outcome = {"landed": False, "descent_s": 0.0, "output": None, "trajectory": [],
                           "driver": f"no descent: {exc}"}
            event = {"event": "safe_state", "vehicle": self.vehicle, "reason": reason, "tick": k,
                     "t_trigger": t_trigger, "t_safe": time.time(), **outcome}
            try:
                print(json.dumps(event), flush=True)
            except OSError:  # the log's disk may be full: the bus log below still carries the event
                pass
            text = f"rig {self.vehicle}: safe state reached: {json.dumps({**event, 'trajectory': '...'})}"
            if status == Status.DONE:
                self.info(text)
                self.status(Status.DONE, ticks - 1)
            else:
                self.session.put(key("log"), text)
            return code

        try:
            gc.disable()  # no collector pauses inside the tick loop
            self.status(Status.RUNNING)
            driver.enable()
            with self._lock:
                self._run = run
            k = 0
            while k <= ticks:  # the pass at k == ticks only closes the last tick
                jitter, skip = 0.0, 0
                if realtime:  # tick k is due at t_start + k Ts on every rig of the fleet
                    due = t_start + k * Ts
                    _sleep_until(due)
                    jitter = time.time() - due
                    # overrun (the host stalled this rig): the ticks that passed meanwhile fly on the held
                    # input without publishing (misses), so the fleet stays on one schedule, with no burst
                    skip = min(int(jitter // Ts), ticks - k) if jitter > Ts else 0
                with self._lock:
                    if self.abort.is_set():
                        run.fail("emergency stop (abort from the bus or a signal)", 6)
                    if k > 0 and not run.fault:
                        run.close_tick()  # realtime: without a command the held input flies on (a miss)
                    for _ in range(skip):  # a real plant is not read in between (no back-to-back reads)
                        if run.fault:
                            break
                        run.open_tick(k, jitter, read=driver.simulated)
                        if run.fault:
                            break
                        run.close_tick()
                        k, jitter = k + 1, jitter - Ts
                    if skip:
                        driver.resync()
                    if not run.fault and k < ticks:
                        y = run.open_tick(k, jitter, deadline=t_start + (k + 1) * Ts if realtime else None)
                        if not run.fault:  # under the lock: the command may come back before send() returns
                            run.pub_ns[k] = state_out.send(y, tick=k, t_sim=k * Ts)
                    final = run.final_rows(before=k - 1)
                truth_out.emit(final)
                if run.fault:
                    return land(run.fault, k, run.fault_code, Status.ABORTED)
                if k == ticks:
                    break
                z_out.send(y[outputs], tick=k, t_sim=k * Ts)
                if not realtime:
                    self._wait_applied(run, k)
                k += 1
            self.report_drops()
            return land("run completed", ticks - 1, 0, Status.DONE)
        except Exception as exc:  # noqa: BLE001 - an internal error: land if the driver still can
            return land(f"internal error: {type(exc).__name__}: {exc}", run.k, 5, Status.ERROR)
        finally:
            with self._lock:
                self._run = None
            gc.enable()
            driver.disable()
            cmd_sub.undeclare()
            for out in (state_out, z_out, truth_out):
                out.close()

    def _wait_applied(self, run: "RigRun", k: int) -> None:
        """Lockstep: wait until the command of tick k is applied (or a fault, an abort, the timeout)."""
        timeout = self.safety.cfg.lockstep_timeout
        timeout_at = time.monotonic() + timeout
        with self._lock:
            while not run.applied and not run.fault and not self.abort.is_set():
                left = timeout_at - time.monotonic()
                if left <= 0:
                    run.fail(f"watchdog: no command for tick {k} within {timeout:g} s (lockstep)", 7)
                    return
                self._lock.wait(min(left, 0.2))

    def close(self) -> None:
        self.presence.close()
        super().close()


def truth_batch(rate_hz: float) -> int:
    """Ticks per ``truth`` message: about 100 messages per second per rig, at least one tick."""
    return max(1, int(rate_hz // 100))


class RigRun:
    """The tick state of one run, shared by the rig's main thread and its command callback
    (every method is called with the rig's lock held).

    Tick k is *opened* when its measurement is taken and published, and *closed* when the next
    tick is due (realtime) or its command has been applied (lockstep). A command for the open
    tick is applied on arrival: input written, simulated plant advanced one period. A command
    that arrives after its tick closed is a deadline miss; its latency is still recorded while
    its ``truth`` row waits one more period to be published (:meth:`final_rows`).

    ``truth`` row of tick k: ``[true state (n), input applied (m), command c (p), integral
    state xi (p), latency s (-1 = no command within two periods), jitter s, miss 0/1]``.
    """

    def __init__(self, index: int, vtype, driver: Driver, safety: SafetySupervisor, realtime: bool,
                 u0: np.ndarray, x0: np.ndarray, divergence_limit: float):
        self.index, self.n, self.m, self.p = index, vtype.n, vtype.m, vtype.p
        self.driver, self.safety, self.realtime = driver, safety, realtime
        self.u, self.tracked = u0.copy(), np.zeros(2 * self.p)  # held input, and what it tracked
        self.x0, self.limit = x0, divergence_limit
        self.k, self.applied = -1, True
        self.deadline_ns: int | None = None  # realtime: when the open tick's command stops being on time
        self.rows: dict[int, np.ndarray] = {}  # rows of ticks not yet published
        self.pub_ns: dict[int, int] = {}  # when their state went out, ns since the epoch
        self.fault: str | None = None
        self.fault_code = 0

    def fail(self, reason: str, code: int) -> None:
        if self.fault is None:
            self.fault, self.fault_code = reason, code

    def open_tick(self, k: int, jitter: float, read: bool = True, deadline: float | None = None) -> np.ndarray:
        """Measure for tick k (returned; ``read=False``: the last measurement), check the envelope
        (a violation faults the run) and start its row; ``deadline``: wall time (s) after which
        its command is late (realtime)."""
        y = self.driver.read_sensors() if read else self.driver.truth()
        row = np.empty(self.n + self.m + 2 * self.p + 3)
        row[: self.n] = self.driver.truth()
        row[-3:] = (-1.0, jitter, 1.0)
        self.rows[k] = row
        self.k, self.applied = k, False
        self.deadline_ns = None if deadline is None else int(deadline * 1e9)
        reason = self.safety.check_state(y)
        if reason:
            self.fail(reason, 9)
        return y

    def command(self, k: int, payload: np.ndarray, t_recv_ns: int) -> str | None:
        """File the command of tick k; a reason to drop it, or None."""
        if self.fault:
            return "after-fault"
        row = self.rows.get(k)
        if row is None or k not in self.pub_ns:
            return "future" if k > self.k else "stale"
        if k < self.k or (k == self.k and self.deadline_ns is not None and t_recv_ns > self.deadline_ns):
            # its tick has closed (or is due to): a deadline miss, whose latency is still worth knowing
            if row[-3] == -1.0:
                row[-3] = (t_recv_ns - self.pub_ns[k]) * 1e-9
            return "late"
        if self.applied:
            return "duplicate"
        row[-3] = (t_recv_ns - self.pub_ns[k]) * 1e-9
        u = payload[: self.m]
        reason = self.safety.check_input(u)
        if reason:
            self.fail(reason, 9)
            return None
        self.u, self.tracked = u.copy(), payload[self.m :].copy()
        row[-1] = 0.0
        self._apply()
        return None

    def close_tick(self) -> None:
        """The next tick is due: without a command the held input flies one more period."""
        if not self.applied:
            self._apply()
        reason = self.safety.command(self.rows[self.k][-1] == 0.0) if self.realtime else None
        if reason:
            self.fail(reason, 7)

    def _apply(self) -> None:
        row = self.rows[self.k]
        row[self.n : self.n + self.m] = self.u
        row[self.n + self.m : -3] = self.tracked
        self.driver.write_actuators(self.u)
        self.driver.step()
        self.applied = True
        state = self.driver.truth()
        finite = np.isfinite(state).all()
        if not finite or np.any(np.abs(state - self.x0) > self.limit):
            self.fail(f"{'runaway' if finite else 'non-finite'} state at tick {self.k}", 8)

    def final_rows(self, before: int | None = None) -> list[tuple[int, np.ndarray]]:
        """Remove and return the rows of closed ticks older than ``before`` (all closed ones if None)."""
        last = self.k if before is None else before
        done = sorted(t for t in self.rows if t < last or (before is None and t == last and self.applied))
        for t in done:
            self.pub_ns.pop(t, None)
        return [(t, self.rows.pop(t)) for t in done]


class TruthBatcher:
    """Collects the per-tick ``truth`` rows and publishes them ``batch`` ticks at a time (one
    message: the rows concatenated, tick = first tick of the batch). Flushed at the end of a
    run and before every abort, so at most ``batch - 1`` ticks are in flight when a rig dies."""

    def __init__(self, out: Outbox, batch: int, Ts: float):
        self.out, self.batch, self.Ts = out, batch, Ts
        self.rows: list[np.ndarray] = []
        self.first = 0

    def emit(self, rows: list[tuple[int, np.ndarray]]) -> None:
        for tick, row in rows:
            if self.rows and tick != self.first + len(self.rows):
                self.flush()  # a batch holds consecutive ticks only
            if not self.rows:
                self.first = tick
            self.rows.append(row)
            if len(self.rows) >= self.batch:
                self.flush()

    def flush(self) -> None:
        if self.rows:
            self.out.send(np.concatenate(self.rows), tick=self.first, t_sim=self.first * self.Ts)
            self.rows = []

    def close(self) -> None:
        self.flush()
        self.out.close()


def _sleep_until(wall: float) -> None:
    left = wall - time.time()
    if left > 0:
        time.sleep(left)
