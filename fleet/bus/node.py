"""What rigs and agents share: joining the bus, following run control, reporting status.

A node serves one vehicle (the per-vehicle layout) or several (a *host*: a rig host flies the
rigs of one computer, a controller host the controllers of several or all vehicles). Status,
log lines and console text stay per vehicle, on each vehicle's own keys.
"""

from __future__ import annotations

import queue
import signal
import threading
import time
from collections.abc import Callable

import numpy as np
import zenoh

from .hosttuning import reduce_timer_slack
from .keys import KeyNameError, fleet_key, parse_rig_key, rig_key, vehicle_key
from .protocol import INFO, Control, Outbox, Role, Status
from .security import Security, SecurityConfigError, secure_endpoints
from .session import open_client, open_peer
from ..wire import FLEET_WIDE, DropCounter, Kind


ABORTED_BY_BUS = "emergency stop (abort from the bus or a signal)"
SUPERVISOR_LEFT = "emergency stop: the supervisor left the bus (its liveliness token disappeared)"
#: s a direct controller host waits, before it arms, to reach the rigs whose states it needs
DIRECT_LINK_TIMEOUT = 10.0

#: console line of each status (``run``: the run number, ``reason``: why)
STATUS_TEXT = {Status.IDLE: "waiting to be armed", Status.ARMED: "armed for run {run}", Status.RUNNING: "running run {run}",
               Status.DONE: "finished run {run}", Status.REFUSED: "refused run {run}: {reason}",
               Status.ABORTED: "run {run} aborted: {reason}", Status.ERROR: "run {run} failed: {reason}",
               Status.AIRBORNE: "airborne for run {run}, hovering until START"}


class BusNode:
    """A process on the bus serving the vehicles ``vehicles`` in one role (rig or agent).

    Control messages are queued by the zenoh callback and consumed by the main thread
    (:meth:`next_control`); SIGINT/SIGTERM set :attr:`stopping`. ``vehicles`` may be empty
    until the first run is armed (a controller host serving ``--all``: :meth:`serve_vehicles`).
    """

    role: Role

    def __init__(self, fleet: str, vehicles: list[str], connect: list[str], connect_timeout: float = 60.0,
                 security: Security | None = None, lowlatency: bool = True,
                 console: Callable[[str], None] | None = None, direct: bool = False):
        """``console`` (e.g. ``print`` of ``fleet rig``) is told what the process does: connecting,
        connected, waiting to be armed, armed for run N, refused (why), finished. ``direct``: join
        as a loopback peer linking directly to the other peers (:func:`fleet.bus.session.open_peer`;
        no access control)."""
        if direct and security is not None:
            raise ValueError("direct peer links bypass the router's access control: not with a security file")
        self.fleet, self.vehicles, self.direct = fleet, list(vehicles), direct
        self.console, self.current_run = console, None
        reduce_timer_slack()  # before zenoh starts its threads, which inherit it
        self.say(f"connecting to {', '.join(_as_dialled(connect, security))}")
        self.session: zenoh.Session = open_peer(connect, lowlatency) if direct else open_client(
            connect, connect_timeout, security=security, lowlatency=lowlatency,
            on_wait=lambda waited: self.say(f"no router answers at {', '.join(connect)} within {waited:.0f} s; "
                                            "still trying (Ctrl-C to stop)"))
        self.say("connected")
        self.drops = DropCounter(f"{self.role.name.lower()} {' '.join(vehicles) or 'host'}")
        self.controls: queue.Queue = queue.Queue()
        self.stopping = threading.Event()
        self.abort = threading.Event()
        self.abort_reason = ABORTED_BY_BUS
        self.run_over = threading.Event()  # STOP or ABORT seen (or the supervisor left)
        self.status_out: dict[str, Outbox] = {}
        self.run_cpu = 0.0  # CPU seconds (every thread, user + system) of this process's last tick loop
        self.serve_vehicles(self.vehicles)
        self._control_subs = [self.session.declare_subscriber(fleet_key(fleet, "control"), self._on_control),
                              self.session.declare_subscriber(fleet_key(fleet, "abort"), self._on_abort)]

    @property
    def name(self) -> str:
        """How this process names itself in logs: ``rig heli1`` or ``agent heli1+heli2``."""
        return f"{self.role.name.lower()} {'+'.join(self.vehicles) or 'host'}"

    def serve_vehicles(self, vehicles: list[str]) -> None:
        """From now on serve ``vehicles`` (each gets its status publisher)."""
        self.vehicles = list(vehicles)
        for vid in self.vehicles:
            if vid not in self.status_out:
                self.status_out[vid] = Outbox(self.session, vehicle_key(self.fleet, vid, "status"), Kind.STATUS,
                                              FLEET_WIDE, vid)

    def serve(self, once: bool = False) -> int:
        """Serve runs until SIGINT/SIGTERM (or after one run with ``once``); returns an exit code."""
        self.status(Status.IDLE)
        code, last_run = 0, None
        while not self.stopping.is_set():
            ctl = self.next_control({Control.ARM}, None, timeout=3600.0)
            if ctl is None or ctl[0] != Control.ARM or ctl[1] == last_run:
                continue  # repeated ARMs of a run already served are ignored
            last_run = self.current_run = ctl[1]
            self.run_cpu = 0.0
            self.abort_reason = ABORTED_BY_BUS
            self.abort.clear()
            self.run_over.clear()
            code = self.run_once(ctl[1])
            if once:
                break
            if not self.stopping.is_set():
                self.say("waiting to be armed")
        return code

    def run_once(self, run: int) -> int:
        """Fetch the configuration of run ``run``, arm, run it; returns an exit code."""
        raise NotImplementedError

    def watch_supervisor(self):
        """While a run flies: the supervisor's liveliness token (on the fleet's control key, declared
        before START) going away ends the run like an ABORT, whatever path the commands take (hosts
        linked directly keep exchanging them without the router). Returns the subscriber to undeclare."""
        def on_token(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.DELETE:
                self.abort_reason = SUPERVISOR_LEFT
                self.abort.set()
                self.run_over.set()
        return self.session.liveliness().declare_subscriber(fleet_key(self.fleet, "control"), on_token, history=True)

    def upstream_vehicles(self) -> list[str]:
        """The vehicles whose rigs this node must reach before it arms: a controller host's served
        vehicles (override to add the others whose states its gains need); none for a rig."""
        return list(self.vehicles) if self.role == Role.AGENT else []

    def unreachable_rigs(self, vehicles: list[str], timeout: float) -> list[str]:
        """Those of ``vehicles`` whose rig's liveliness token this session does not see within
        ``timeout`` s. Seeing it means the rig's declarations, and so its samples, reach this session
        (a router answers only for what it forwards: not for a peer it left to link directly)."""
        if not vehicles:
            return []
        deadline = time.monotonic() + timeout
        while True:
            seen = set()
            for reply in self.session.liveliness().get(rig_key(self.fleet, "*"), timeout=1.0):
                try:
                    seen.add(parse_rig_key(str(reply.ok.key_expr))[1])
                except (AttributeError, KeyNameError):  # an error reply (ok is None) or a foreign key
                    continue
            missing = [v for v in vehicles if v not in seen]
            if not missing or time.monotonic() >= deadline or self.stopping.is_set():
                return missing
            time.sleep(0.1)

    def direct_link_problem(self, timeout: float = DIRECT_LINK_TIMEOUT) -> str:
        """Why this direct peer cannot arm ('' if it can): the rigs of :meth:`upstream_vehicles` it
        does not reach, i.e. no direct link to their host (the router that introduces peers needs
        gossip; a router does not forward between peers) and no route through the router either."""
        missing = self.unreachable_rigs(self.upstream_vehicles(), timeout)
        if not missing:
            return ""
        linked = ", ".join(str(z) for z in self.session.info.peers_zid()) or "none"
        rigs = f"the rigs of {', '.join(missing)} are" if len(missing) > 1 else f"the rig of {missing[0]} is"
        return (f"direct peer link: {rigs} not reachable within {timeout:g} s (peers linked: {linked}); --direct "
                "needs a router whose gossip introduces the peers (the one 'fleet run' hosts), not 'fleet router'; "
                "without --direct the hosts go through the router")

    def install_signal_handlers(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: (self.stopping.set(), self.abort.set()))

    def _on_control(self, sample: zenoh.Sample, only: Control | None = None) -> None:
        """A control message (``only``: the one code this key may carry, else dropped and counted)."""
        t_recv = time.time()
        msg = self.drops.decode(sample.payload.to_bytes())
        if msg is None:
            return
        if msg.kind != Kind.CONTROL or msg.payload.size < 2:
            self.drops.drop("kind", f"{msg.kind.name} on the control key")
            return
        try:
            code = Control(int(msg.payload[0]))
        except ValueError:
            self.drops.drop("range", f"unknown control code {msg.payload[0]}")
            return
        if only is not None and code != only:
            self.drops.drop("role", f"{code.name} on the {only.name.lower()} key")
            return
        if code == Control.ABORT:
            self.abort.set()
        if code in (Control.STOP, Control.ABORT):
            self.run_over.set()
        self.controls.put((code, int(msg.payload[1]), msg.payload[2:].copy(), t_recv))

    def _on_abort(self, sample: zenoh.Sample) -> None:
        """The fleet's ``abort`` key (monitors, e.g. a dashboard's stop): ABORT and nothing else."""
        self._on_control(sample, only=Control.ABORT)

    def next_control(self, wanted: set[Control], run: int | None, timeout: float,
                     check: Callable[[Control, np.ndarray, float], str] | None = None,
                     ) -> tuple[Control, int, np.ndarray] | None:
        """The next control message of ``wanted`` codes (and run number, if given; while a run is
        armed, an ABORT of any run number too), or None;
        ``check(code, extra, t_received)`` says why a wanted message cannot be obeyed (it is then
        dropped, counted and told to the run's log) or ''."""
        deadline = time.monotonic() + timeout
        while not self.stopping.is_set():
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            try:
                code, number, extra, t_recv = self.controls.get(timeout=min(left, 0.2))
            except queue.Empty:
                continue
            if code == Control.ABORT and (run is not None or Control.ABORT in wanted):
                return code, number, extra  # armed: any ABORT ends the run (the abort flag is set already)
            if code in wanted and (run is None or number == run):
                why = check(code, extra, t_recv) if check is not None else ""
                if not why:
                    return code, number, extra
                self.drops.drop("control", why)
                if self.vehicles:
                    self.info(f"ignored {code.name}: {why}")
        return None

    def log(self, vehicle: str, text: str) -> None:
        """A line on ``vehicle``'s log key, which the supervisor keeps (a fault unless it starts with INFO)."""
        self.session.put(vehicle_key(self.fleet, vehicle, "log"), text)

    def info(self, text: str, vehicle: str | None = None) -> None:
        """A message for the run's log that is not a fault (the supervisor never aborts on it), on
        ``vehicle``'s log key (default: the first vehicle served)."""
        vid = vehicle or self.vehicles[0]
        self.log(vid, f"{INFO}{self.role.name.lower()} {vid}: {text}")

    def report_drops(self) -> None:
        """Tell the run's log which samples this process dropped (by reason), if any."""
        if self.drops.total and self.vehicles:
            self.info(f"dropped samples ({self.name}): {self.drops.counts}")

    def say(self, text: str, vehicle: str | None = None) -> None:
        """One line for the person watching this process (nothing without a ``console``)."""
        if self.console is not None:
            self.console(f"{vehicle or '+'.join(self.vehicles) or 'host'}: {text}")

    def status(self, code: Status, tick: int = 0, reason: str = "", vehicles: list[str] | None = None) -> None:
        """Publish a status for ``vehicles`` (default: every one served); a reason (refusal, abort,
        error) also goes to each vehicle's log key (and every status to the console, see :meth:`say`).
        A direct node arms only once it reaches its rigs (:meth:`direct_link_problem`), else it refuses."""
        if code == Status.ARMED and self.direct:
            problem = self.direct_link_problem()
            if problem:
                code, reason = Status.REFUSED, problem
        for vid in self.vehicles if vehicles is None else vehicles:
            self.say(STATUS_TEXT[code].format(run=self.current_run, reason=reason or "no reason given"), vid)
            if reason:
                self.log(vid, f"{self.role.name.lower()} {vid}: {code.name}: {reason}")
            # the 4th value: this vehicle's share of the process's CPU seconds in its last tick loop
            self.status_out[vid].send([float(code), float(tick), float(self.role),
                                       self.run_cpu / max(1, len(self.vehicles))], tick=tick)

    def close(self) -> None:
        try:
            for sub in self._control_subs:
                sub.undeclare()
            for out in self.status_out.values():
                out.close()
            self.session.close()
        except zenoh.ZError:
            pass


def _as_dialled(connect: list[str], security: Security | None) -> list[str]:
    """The endpoints as the session dials them (``tls/...`` when the security file turns TLS on);
    as given if they are malformed (opening the session then says what is wrong with them)."""
    try:
        return secure_endpoints(connect, security)
    except SecurityConfigError:
        return list(connect)
