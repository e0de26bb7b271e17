"""A rig process: owns the plants (simulated or real) of one or several vehicles and ticks them on the bus.

Per-vehicle layout: one process per vehicle (``fleet rig --id heli1``). A *rig host* flies the
rigs of one computer (``fleet rig --id heli1 --id heli2`` or ``fleet rig --host FILE``) in one
tick loop: one wake-up per tick for all of them, each vehicle with its own driver, safety
supervisor and tick state (:class:`fleet.bus.flight.Flight`). One vehicle's fault lands that
vehicle at once (its controlled descent, while the others fly on until the supervisor's ABORT
lands them too); every vehicle lands by its controlled descent at every end of a run.

Lifecycle: announce every vehicle (liveliness token + metadata queryable) -> wait for ARM ->
fetch each vehicle's run configuration -> check that the experiment's vehicle matches the rig
(type and parameters) -> ARMED -> START -> tick (see :mod:`fleet.bus.protocol` for the timing
model) -> land -> DONE -> back to waiting (or exit with ``once``).
"""

from __future__ import annotations

import contextlib
import gc
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from ..experiment import ExperimentError, resolve_experiment
from ..limits import check_rig, rig_hardware
from ..pipeline import prepare
from .drivers import DriverContext, DriverError
from .drivers.registry import SIMULATION, get_driver
from .bundles import bundle_host
from .flight import Flight
from .hosttuning import RealtimeHost, settings_line
from .keys import host_key, vehicle_key
from .node import BusNode
from .presence import announce_rig
from .origin import BundleOrigins
from .protocol import BundleOutbox, Control, ProtocolError, Role, Status, fetch_config, start_check
from .safety import SafetyConfig, SafetyConfigError, SafetySupervisor
from .security import Security
from .simgroup import SimGroup
from .takeoff import check_rest, rest_state, take_off
from ..wire import Kind

PARAM_RTOL = 1e-9
ABORT_POLL = 0.05  # s: the longest a rig's wait for a tick goes without looking at its abort flag


@dataclass(frozen=True)
class RigSpec:
    """One vehicle a rig process serves: its id, type, parameters, driver and configuration file."""

    vehicle: str
    vehicle_type: str
    params: dict[str, float] = field(default_factory=dict)
    driver: str = SIMULATION
    rig_config: str | None = None


class RigProcess(BusNode):
    """The rigs of ``rigs`` (one: the per-vehicle layout; several: a rig host)."""

    role = Role.RIG

    def __init__(self, fleet: str, rigs: list[RigSpec], connect: list[str], rate_hz: float = 0.0,
                 security: Security | None = None, lowlatency: bool = True, connect_timeout: float = 60.0,
                 console: Callable[[str], None] | None = None, direct: bool = False):
        ids = [r.vehicle for r in rigs]
        if len(set(ids)) != len(ids):
            raise ValueError(f"a rig process serves each vehicle once (got {', '.join(ids)})")
        super().__init__(fleet, ids, connect, connect_timeout, security=security, lowlatency=lowlatency,
                         console=console, direct=direct)
        self.rigs = {r.vehicle: r for r in rigs}
        # a host of several rigs may bundle their states and commands (fleet.bus.bundles)
        self.host = bundle_host(ids, security) if len(ids) > 1 else None
        self.presence = [announce_rig(self.session, fleet, r.vehicle, vehicle_type=r.vehicle_type,
                                      parameters=r.params, rate_hz=rate_hz, driver=r.driver, host=self.host)
                         for r in rigs]
        self._lock = threading.Condition()  # guards the drivers and the tick states shared with _on_cmd
        self._flights: dict[int, Flight] = {}  # fleet index -> the flight its commands go to, while it flies
        self._cmd_index: dict[str, int] = {}  # cmd key -> fleet index, of the vehicles served
        self._served: frozenset[int] = frozenset()  # their fleet indices
        self.bundled: list[str] = []  # the vehicles whose states and commands go in this host's bundles
        self.group: SimGroup | None = None  # the simulated plants of the run, advanced together
        self.state_bundle: BundleOutbox | None = None  # while a bundling run flies
        self._bundle_origins: BundleOrigins | None = None  # the vehicles this host's command bundles may carry

    # ----------------------------------------------------------------- serving
    def run_once(self, run: int) -> int:
        flights, code = self.arm()
        if not flights:
            return code
        try:
            for f in flights:
                f.driver.warm_up()
            gc.collect()  # the one-off work before ARMED: tick 0 may be due soon after START
            self.status(Status.ARMED, vehicles=[f.vid for f in flights])
            start = self.next_control({Control.START, Control.TAKEOFF}, run, timeout=60.0,
                                      check=start_check(self.exp.control_period))
            if start is not None and start[0] == Control.TAKEOFF:  # initial: rest (fleet.bus.takeoff)
                realtime_clock = self.mode == "realtime" or not all(f.driver.simulated for f in flights)
                start, failure = take_off(self, flights, run, realtime_clock)
                if failure:
                    for f in flights:
                        f.start_landing(f"take-off: {failure}", 0, 6, Status.ABORTED)
                    self.land_all(flights, self.exp.control_period, wall_clock=realtime_clock)
                    return 6
            if start is None or start[0] != Control.START:
                for f in flights:
                    f.driver.safe_state()
                self.status(Status.ABORTED, 0, "no START within 60 s of arming" if start is None else "aborted",
                            [f.vid for f in flights])
                return 4
            t_start = float(start[2][0])
            # a host of several rigs takes CPU slot 1, a single rig 2 i + 1 (fleet.bus.hosttuning)
            slot = 1 if len(flights) > 1 else 2 * flights[0].index + 1
            with RealtimeHost(self.host_tuning, enabled=self.mode == "realtime", slot=slot) as host:
                if host.enabled:
                    self.info(settings_line(host.states))
                return self.fly(flights, t_start)
        except Exception as exc:  # noqa: BLE001 - any internal error: safe state, report, stay up
            if any(f.ascent is not None and f.landing is None for f in flights):  # in the air: land first
                for f in flights:
                    f.start_landing(f"internal error: {type(exc).__name__}: {exc}", 0, 5, Status.ERROR)
                self.land_all(flights, self.exp.control_period, wall_clock=True)
                return 5
            for f in flights:
                f.driver.safe_state()
            self.status(Status.ERROR, 0, f"{type(exc).__name__}: {exc}", [f.vid for f in flights])
            return 5
        finally:
            for f in flights:
                f.driver.close()
                f.release()

    def arm(self) -> tuple[list[Flight], int]:
        """Fetch every served vehicle's run configuration and arm those that match it; a vehicle
        that cannot fly this run is REFUSED (with why), the others arm. The simulated ones share
        one :class:`fleet.bus.simgroup.SimGroup` (one compiled plant call per advance). Returns the
        flights and, when none arms, the exit code."""
        accepted, exp, prep, document = [], None, None, None
        for vid, spec in self.rigs.items():
            try:
                config = fetch_config(self.session, vehicle_key(self.fleet, vid, "config"))
                if exp is None:
                    document = config["experiment"]
                    exp = resolve_experiment(document, Path(f"<bus {self.fleet}>/experiment.yaml"))
                    prep = prepare(exp)
                    self.mode, self.host_tuning = config["mode"], config.get("host_tuning", True)
                    self.bundled = list(config.get("bundles", {}).get(self.host, [])) if self.host else []
                elif config["experiment"] != document or config["mode"] != self.mode:
                    raise ProtocolError(f"{vid}: the run configuration is not the one of the other vehicles "
                                        "of this rig host")
                index = [v.id for v in exp.vehicles].index(vid)
                self.check_match(spec, exp, index)
                safety = SafetySupervisor(SafetyConfig.for_vehicle(spec.vehicle_type, spec.rig_config),
                                          exp.vehicles[index].vtype, prep.models[index], exp.control_period)
                vtype = exp.vehicles[index].vtype  # the rig's limits chain, and the experiment's controller in it
                check_rig(vtype, exp.vehicles[index].params, safety.cfg, spec.rig_config,
                          rig_hardware(vtype, spec.rig_config), exp, index)
                cls = get_driver(spec.driver)
                if cls.capabilities.needs_rig_config and spec.rig_config is None:
                    raise DriverError(f"{vid}: driver {spec.driver!r} needs a rig configuration file (its "
                                      "channels and gains)")
                if self.mode != "realtime" and not cls.capabilities.lockstep:
                    raise DriverError(f"{vid}: driver {spec.driver!r} drives real hardware: lockstep is refused (a "
                                      "board's watchdog does not wait for a command); run with --mode realtime")
            except (ProtocolError, ExperimentError, DriverError, SafetyConfigError, ValueError) as exc:
                self.status(Status.REFUSED, 0, str(exc), [vid])
                continue
            accepted.append((vid, spec, index, safety))
        self.exp = exp
        classes = {vid: get_driver(spec.driver) for vid, spec, _, _ in accepted}
        simulated = [index for vid, _, index, _ in accepted if classes[vid].capabilities.truth_plant]
        group = SimGroup(exp, simulated, [prep.models[i] for i in simulated]) if simulated else None
        flights, pacer = [], None
        for vid, spec, index, safety in accepted:
            cls = classes[vid]
            try:
                if cls.capabilities.board_paced and pacer is not None:
                    raise DriverError(f"{vid}: this rig host is paced by the board of {pacer}; fly a second board's "
                                      "vehicle in a rig process of its own")
                driver = cls.build(DriverContext(exp, index, prep.models[index], spec.rig_config, group))
                driver.open()
            except (DriverError, ValueError) as exc:
                self.status(Status.REFUSED, 0, str(exc), [vid])
                continue
            for note in getattr(driver, "notes", ()):
                self.say(note, vid)
                self.info(note, vid)
            flight = Flight(self, vid, index, exp, driver, safety, self.mode == "realtime")
            # it must rest, and its counters are set there (fleet.bus.takeoff): a vehicle that takes off, and a real
            # rig with relative encoders, which rests on the table with its motors off (zeroed while it falls or
            # swings, every angle of the run would be off by where it was)
            zeroed_on_the_table = (driver.capabilities.hardware and not driver.absolute_angles
                                   and safety.cfg.rest is not None)
            try:
                problem = check_rest(flight) if exp.vehicles[index].at_rest or zeroed_on_the_table else None
            except DriverError as exc:
                problem = f"{vid}: {exc}"
            if problem:  # a vehicle that moves (or does not rest where it should) does not take off
                driver.safe_state()
                driver.close()
                self.status(Status.REFUSED, 0, problem, [vid])
                continue
            if cls.capabilities.board_paced:
                pacer = vid
            flights.append(flight)
        self.group = group if any(f.driver.simulated for f in flights) else None
        return flights, 0 if flights else 3

    def check_match(self, spec: RigSpec, exp, index: int) -> None:
        """A rig only arms for an experiment whose vehicle type and parameters are its own."""
        v = exp.vehicles[index]
        if v.vtype.name != spec.vehicle_type:
            raise ProtocolError(f"experiment {exp.name!r} wants a {v.vtype.name} as {spec.vehicle}, "
                                f"this rig is a {spec.vehicle_type}")
        for name, value in v.params.items():
            mine = spec.params.get(name)
            if mine is None or not math.isclose(mine, value, rel_tol=PARAM_RTOL, abs_tol=1e-12):
                raise ProtocolError(f"experiment {exp.name!r}: parameter {name} of {spec.vehicle} is {value!r}, "
                                    f"this rig has {mine!r}")

    # ----------------------------------------------------------------- ticking
    def _on_cmd(self, sample: zenoh.Sample) -> None:
        """A command for the tick in progress is applied at once (on zenoh-python's callback thread)."""
        t_recv = time.time_ns()
        msg = self.drops.decode(sample.payload.to_bytes())
        if msg is None:
            return
        with self._lock:
            if self._apply(self._cmd_index.get(str(sample.key_expr), -1), msg, t_recv):
                self._lock.notify_all()  # lockstep waits for it (nobody waits in realtime)

    def _on_cmd_bundle(self, sample: zenoh.Sample) -> None:
        """This host's bundle of commands (one per vehicle it flies), applied at once."""
        t_recv = time.time_ns()
        key = str(sample.key_expr)
        origins = self._bundle_origins  # decoded and checked before the locks: the tick loop never waits on it
        mine = []
        for msg in self.drops.decode_bundle(sample.payload.to_bytes(), len(self.bundled)):
            bad = origins.check(key, msg)  # the bundle may only carry this host's vehicles
            if bad:
                self.drops.drop(*bad)
            elif msg.vehicle in self._served:
                mine.append(msg)
            # else: a vehicle of another rig host under the same identity (one host key for both)
        if not mine:
            return
        applied = False
        with self._lock, self.together():  # every simulated plant commanded advances in one call
            for msg in mine:
                applied |= self._apply(msg.vehicle, msg, t_recv)
            if applied:
                self._lock.notify_all()

    def _apply(self, index: int, msg, t_recv: int) -> bool:
        """(lock held) Apply a command for vehicle ``index`` (-1: none); whether it was."""
        flight = self._flights.get(index)
        run = None if flight is None else flight.run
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
            return not why
        return False

    def together(self):
        """The block in which the simulated plants that come due advance in one compiled call at its end."""
        return self.group.together() if self.group is not None else contextlib.nullcontext()

    def detach(self, flight: Flight) -> None:
        """Commands no longer reach ``flight`` (it lands, or the run is over)."""
        with self._lock:
            self._flights.pop(flight.index, None)

    def fly(self, flights: list[Flight], t_start: float) -> int:
        """Fly one run of every flight in one tick loop, then land them; an exit code (the first
        fault's, 0 when the run completed). See :mod:`fleet.bus.protocol` for the timing model."""
        realtime = self.mode == "realtime"
        Ts, ticks = self.exp.control_period, self.exp.run.ticks
        keys = [vehicle_key(self.fleet, f.vid, "cmd") for f in flights]
        subs = [self.session.declare_subscriber(key, zenoh.handlers.Callback(self._on_cmd, indirect=True))
                for key in keys] + [self.watch_supervisor()]
        bundled = {f.index: f.vid for f in flights if f.vid in self.bundled}
        self.state_bundle = None
        if bundled:  # one state bundle out and one command bundle in per tick (fleet.bus.bundles)
            ids = [v.id for v in self.exp.vehicles]
            self._bundle_origins = BundleOrigins(self.fleet, ids, {self.host: self.bundled}, "cmd")
            subs.append(self.session.declare_subscriber(host_key(self.fleet, self.host, "cmd"),
                                                        zenoh.handlers.Callback(self._on_cmd_bundle, indirect=True)))
            self.state_bundle = BundleOutbox(self.session, host_key(self.fleet, self.host, "state"), Kind.STATE,
                                             bundled, block=not realtime)
        try:
            gc.disable()  # no collector pauses inside the tick loop
            self.status(Status.RUNNING, vehicles=[f.vid for f in flights])
            for f in flights:
                f.begin(bundled=f.index in bundled)
            with self._lock:
                self._flights = {f.index: f for f in flights}
                self._cmd_index = {key: f.index for key, f in zip(keys, flights)}
                self._served = frozenset(f.index for f in flights)
            cpu0 = time.process_time()
            try:
                self.tick_loop(flights, t_start, Ts, ticks, realtime)
                self.report_drops()
            except Exception as exc:  # noqa: BLE001 - an internal error: land whoever still flies
                for f in flights:
                    if f.flying:
                        f.start_landing(f"internal error: {type(exc).__name__}: {exc}", f.run.k, 5, Status.ERROR)
            self.run_cpu = time.process_time() - cpu0  # the tick loop's, told with each vehicle's DONE
            self.land_all(flights, Ts, wall_clock=realtime or not all(f.driver.simulated for f in flights))
            return next((f.code for f in flights if f.code), 0)
        finally:
            with self._lock:
                self._flights = {}
            gc.enable()
            for sub in subs:
                sub.undeclare()
            if self.state_bundle is not None:
                self.state_bundle.close()
            for f in flights:
                f.close()

    def tick_loop(self, flights: list[Flight], t_start: float, Ts: float, ticks: int, realtime: bool) -> None:
        """Ticks 0 .. ticks (the pass at ``ticks`` only closes the last tick) while any vehicle flies;
        vehicles that faulted descend meanwhile, one period per pass."""
        k, first_sample = 0, None
        while k <= ticks:
            flying = [f for f in flights if f.flying]
            if not flying:
                return
            jitter, skip = 0.0, 0
            pacer = next((f for f in flying if f.driver.capabilities.board_paced), None) if realtime else None
            if pacer is not None and k < ticks:  # the board is the clock: its sample j is tick j
                if k == 0:
                    self.wait_until(t_start)  # its task starts at the run's start
                try:
                    j = pacer.driver.next_sample()  # blocks on the board's next sample, the newest of those due
                except DriverError as exc:
                    pacer.run.fail(str(exc), 5)
                    j = None
                if j is not None:
                    first_sample = j - k if first_sample is None else first_sample
                    jitter = time.time() - (t_start + k * Ts)
                    # after a stall every sample due was read and the newest kept: the ticks of the others
                    # fly on the held input without publishing (misses), as an overrun of the OS timer
                    skip = min(max(0, j - first_sample - k), ticks - k)
            elif realtime:  # tick k is due at t_start + k Ts on every rig of the fleet
                due = t_start + k * Ts
                self.wait_until(due)
                jitter = time.time() - due
                # overrun (the host stalled this rig): the ticks that passed meanwhile fly on the held
                # input without publishing (misses), so the fleet stays on one schedule, with no burst
                skip = min(int(jitter // Ts), ticks - k) if jitter > Ts else 0
            abort = self.abort_reason if self.abort.is_set() else None
            with self._lock:
                with self.together():  # the held inputs of the tick's misses: one plant call
                    for f in flying:
                        f.close_tick(k, abort)
                for f in flying:
                    f.check_tick(k)
                    f.skip_ticks(k, skip, jitter)
                k, jitter = k + skip, jitter - skip * Ts
                deadline = t_start + (k + 1) * Ts if realtime else None
                rows = [f.open_tick(k, jitter, deadline) for f in flying]
            # every state of the tick first: the controllers wait for all of them
            if self.state_bundle is not None:
                sending = [f for f in flying if f.publishing]
                now = time.time_ns()  # "published" (the latency's start) is now, for every state in the bundle
                for f in sending:  # (a dict store: tick k's command cannot come back before this send)
                    f.run.pub_ns[k] = now
                self.state_bundle.send({f.index: f.y for f in sending}, tick=k, t_sim=k * Ts, t_wall_ns=now)
            for f in flying:  # a bundled vehicle's own state key: only while somebody subscribes to it
                f.publish(k)
            for f, r in zip(flying, rows):
                f.after_tick(k, r)
            for f in flights:
                f.step_landing()
            if not realtime:
                self._wait_applied([f for f in flights if f.flying], k)
            k += 1

    def wait_until(self, wall: float) -> None:
        """Until wall time ``wall`` (s), or within :data:`ABORT_POLL` of ABORT, SIGINT or SIGTERM (which
        set :attr:`abort`): a rig never sleeps through them. A wait shorter than that (every tick's at
        20 Hz and faster) is one plain sleep, as precise as before."""
        while not self.abort.is_set():
            left = wall - time.time()
            if left <= 0:
                return
            time.sleep(min(left, ABORT_POLL))

    def land_all(self, flights: list[Flight], Ts: float, wall_clock: bool) -> None:
        """Every vehicle not yet down descends, all in one loop (one period per pass; paced by the
        wall clock for a realtime run or a real plant); bounded by each descent's own length."""
        t0 = time.monotonic()
        passes = 0
        while not all(f.landed for f in flights):
            for f in flights:
                if f.landing is None:  # never started (an internal error before its first tick)
                    f.start_landing("run ended", f.run.k, 5, Status.ERROR)
                f.step_landing()
            passes += 1
            if wall_clock:
                _sleep_until_mono(t0 + passes * Ts)

    def _wait_applied(self, flights: list[Flight], k: int) -> None:
        """Lockstep: wait until the commands of tick k are applied (or a fault, an abort, the timeout)."""
        timeout = min(f.safety.cfg.lockstep_timeout for f in flights) if flights else 0.0
        timeout_at = time.monotonic() + timeout
        with self._lock:
            while not self.abort.is_set():
                waiting = [f for f in flights if not f.run.applied and not f.run.fault]
                if not waiting:
                    return
                left = timeout_at - time.monotonic()
                if left <= 0:
                    for f in waiting:
                        f.run.fail(f"watchdog: no command for tick {k} within {timeout:g} s (lockstep)", 7)
                    return
                self._lock.wait(min(left, 0.2))

    def close(self) -> None:
        for presence in self.presence:
            presence.close()
        super().close()


def _sleep_until_mono(when: float) -> None:
    left = when - time.monotonic()
    if left > 0:
        time.sleep(left)

