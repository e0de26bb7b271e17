"""What rigs and agents share: joining the bus, following run control, reporting status."""

from __future__ import annotations

import queue
import signal
import threading
import time
from collections.abc import Callable

import numpy as np
import zenoh

from .hosttuning import reduce_timer_slack
from .keys import fleet_key, vehicle_key
from .protocol import INFO, Control, Outbox, Role, Status
from .security import Security
from .session import open_client
from .wire import FLEET_WIDE, DropCounter, Kind


#: console line of each status (``run``: the run number, ``reason``: why)
STATUS_TEXT = {Status.IDLE: "waiting to be armed", Status.ARMED: "armed for run {run}", Status.RUNNING: "running run {run}",
               Status.DONE: "finished run {run}", Status.REFUSED: "refused run {run}: {reason}",
               Status.ABORTED: "run {run} aborted: {reason}", Status.ERROR: "run {run} failed: {reason}"}


class BusNode:
    """A process on the bus serving one vehicle in one role (rig or agent).

    Control messages are queued by the zenoh callback and consumed by the main thread
    (:meth:`next_control`); SIGINT/SIGTERM set :attr:`stopping`.
    """

    role: Role

    def __init__(self, fleet: str, vehicle: str, connect: list[str], connect_timeout: float = 60.0,
                 security: Security | None = None, lowlatency: bool = True,
                 console: Callable[[str], None] | None = None):
        """``console`` (e.g. ``print`` of ``fleet rig``) is told what the process does: connecting,
        connected, waiting to be armed, armed for run N, refused (why), finished."""
        self.fleet, self.vehicle = fleet, vehicle
        self.console, self.current_run = console, None
        reduce_timer_slack()  # before zenoh starts its threads, which inherit it
        self.say(f"connecting to {', '.join(connect)}")
        self.session: zenoh.Session = open_client(
            connect, connect_timeout, security=security, lowlatency=lowlatency,
            on_wait=lambda waited: self.say(f"no router answers at {', '.join(connect)} within {waited:.0f} s; "
                                            "still trying (Ctrl-C to stop)"))
        self.say("connected")
        self.drops = DropCounter(f"{self.role.name.lower()} {vehicle}")
        self.controls: queue.Queue = queue.Queue()
        self.stopping = threading.Event()
        self.abort = threading.Event()
        self.run_over = threading.Event()  # STOP or ABORT seen
        self.status_out = Outbox(self.session, vehicle_key(fleet, vehicle, "status"), Kind.STATUS, FLEET_WIDE, vehicle)
        self._control_sub = self.session.declare_subscriber(fleet_key(fleet, "control"), self._on_control)

    def serve(self, once: bool = False) -> int:
        """Serve runs until SIGINT/SIGTERM (or after one run with ``once``); returns an exit code."""
        self.status(Status.IDLE)
        code, last_run = 0, None
        while not self.stopping.is_set():
            ctl = self.next_control({Control.ARM}, None, timeout=3600.0)
            if ctl is None or ctl[0] != Control.ARM or ctl[1] == last_run:
                continue  # repeated ARMs of a run already served are ignored
            last_run = self.current_run = ctl[1]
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

    def install_signal_handlers(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: (self.stopping.set(), self.abort.set()))

    def _on_control(self, sample: zenoh.Sample) -> None:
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
        if code == Control.ABORT:
            self.abort.set()
        if code in (Control.STOP, Control.ABORT):
            self.run_over.set()
        self.controls.put((code, int(msg.payload[1]), msg.payload[2:].copy()))

    def next_control(self, wanted: set[Control], run: int | None, timeout: float) -> tuple[Control, int, np.ndarray] | None:
        """The next control message of ``wanted`` codes (and run number, if given), or None."""
        deadline = time.monotonic() + timeout
        while not self.stopping.is_set():
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            try:
                code, number, extra = self.controls.get(timeout=min(left, 0.2))
            except queue.Empty:
                continue
            if code in wanted and (run is None or number == run):
                return code, number, extra
            if code == Control.ABORT and (run is None or number == run):
                return code, number, extra
        return None

    def info(self, text: str) -> None:
        """A message for the run's log that is not a fault (the supervisor never aborts on it)."""
        self.session.put(vehicle_key(self.fleet, self.vehicle, "log"),
                         f"{INFO}{self.role.name.lower()} {self.vehicle}: {text}")

    def report_drops(self) -> None:
        """Tell the run's log which samples this process dropped (by reason), if any."""
        if self.drops.total:
            self.info(f"dropped samples: {self.drops.counts}")

    def say(self, text: str) -> None:
        """One line for the person watching this process (nothing without a ``console``)."""
        if self.console is not None:
            self.console(f"{self.vehicle}: {text}")

    def status(self, code: Status, tick: int = 0, reason: str = "") -> None:
        """Publish a status; a reason (refusal, abort, error) also goes to the vehicle's log key
        (and every status to the console, see :meth:`say`)."""
        self.say(STATUS_TEXT[code].format(run=self.current_run, reason=reason or "no reason given"))
        if reason:
            self.session.put(vehicle_key(self.fleet, self.vehicle, "log"),
                             f"{self.role.name.lower()} {self.vehicle}: {code.name}: {reason}")
        self.status_out.send([float(code), float(tick), float(self.role)], tick=tick)

    def close(self) -> None:
        try:
            self._control_sub.undeclare()
            self.session.close()
        except zenoh.ZError:
            pass
