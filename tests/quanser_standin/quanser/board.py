"""The stand-in HIL board: a process of its own, as a board is hardware of its own (tests only).

``python -m quanser.board CONFIG.json`` starts one board and listens on the Unix socket
``CONFIG["socket"]``; rig processes open it through :mod:`quanser.hardware` (environment variable
``HELILAB_STANDIN_BOARD`` = that socket), tests reach it through :class:`Hand` (the scripted hand of a
bring-up, and probes). The board outlives every process that opens it: its counters, its outputs and its
watchdog do not care whether the rig process closed cleanly, crashed or was killed.

Where each behaviour is taken from (Quanser's Python HIL binding, ``quanser/hardware/hil.py``, a cffi
binding whose docstrings quote the HIL C API documentation, and ``quanser/common/enumerations.py``):

* **Encoder counters keep their counts** across opens (``hil_set_encoder_counts``: "typically used to
  initialize the encoder counters to zero when the board is first opened"); they count from the power-on
  value ``initial_counts`` (a rig turned by hand before).
* **The task buffer is a FIFO sampled on the board's clock** (``hil_task_create_encoder_reader``: "an
  internal circular task buffer", ``hil_task_read_encoder``: "reads the specified number of samples ...
  blocks until the requested number of samples becomes available"): sample k of a task is taken at
  ``task_start + k / frequency`` (wall time, sample 0 at the start); a reader that leaves more than
  ``samples_in_buffer`` samples unread gets ``QERR_BUFFER_OVERFLOW`` (error code 111, returned negated as the
  binding's ``HILError(result)`` does) at its next read; the task must then be stopped and started again.
* **Watchdog** (``hil_watchdog_*``): expiration states only before ``watchdog_start``; on expiry the board
  "prevents further access to the hardware after setting the outputs to the configured expiration states"
  until ``watchdog_clear`` (across opens: the expired state is the board's); ``watchdog_reload`` returns
  False once expired. Outputs hold their value on expiry unless expiration states were set; on Q8-series
  cards ("q8" in the card type) the analog 0 V state takes effect only together with the digital tristate
  state, for every analog and digital output (``Q8_SERIES_EXPIRATIONS_NOT_CONFIGURED``, code 614, raised
  by ``watchdog_start`` when only some are configured; no configuration at all: outputs hold). The SDK
  names no error code for I/O on an expired board; the stand-in uses :data:`WATCHDOG_EXPIRED` (-2000).
* **One process at a time** (``QERR_BOARD_IN_USE``, 109) for a card whose driver has no multi-process
  access (every card here); a process that dies releases the card, its watchdog runs on.
* **The plant**: the project's ``vehicles.tandem3dof`` nonlinear model (Liu & Nowotny eqs 2-4), RK4 in
  1 ms steps on the board's clock, motor volts = DAC volts x ``amplifier_gain``, with the table as a stop:
  at power-on the helicopter rests on it (elevation ``rest_elevation`` rad, about -27 deg), and while it
  rests the table holds elevation, pitch and travel still (an inelastic stop with static friction).

Events go to the JSON-lines file ``CONFIG["log"]``: ``{"event": "write", "t", "elevation", "volts"}`` per
analog write, ``{"event": "read", "t", "index", "unread"}`` per task read (the index of the newest sample
returned and how many samples were left in the buffer: a fresh reader leaves none), ``{"event":
"expired", "t", "since_reload", "volts"}``.
"""

from __future__ import annotations

import json
import math
import os
import sys
import threading
import time
from multiprocessing.connection import Listener

import numpy as np

AUTHKEY = b"helilab-standin-board"
BUFFER_OVERFLOW = -111
BOARD_IN_USE = -109
INVALID_ARGUMENT = -4
Q8_SERIES_EXPIRATIONS_NOT_CONFIGURED = -614
WATCHDOG_EXPIRED = -2000
TRISTATE = 2
STEP = 1e-3  # s, the plant's integration step
#: (analog outputs, digital outputs, encoder inputs) per card type
CARDS = {"q8_usb": (8, 8, 8), "q8": (8, 32, 8), "q2_usb": (2, 8, 2), "qube_servo2_usb": (1, 0, 2)}
MESSAGES = {BUFFER_OVERFLOW: "For a read operation, the buffer has overflowed (oversampling: the task buffer was "
                             "not read in time)",
            BOARD_IN_USE: "The board is in use by another process",
            INVALID_ARGUMENT: "One of the arguments is invalid",
            Q8_SERIES_EXPIRATIONS_NOT_CONFIGURED: "Some of the analog or digital output expiration states have not "
                                                  "been configured. The Q8-series of boards requires that all analog "
                                                  "and digital output channels be configured",
            WATCHDOG_EXPIRED: "The watchdog timer has expired: the outputs are in their expiration states until "
                              "watchdog_clear"}


class BoardError(Exception):
    """An error a HIL call returns (negative Quanser error code)."""

    def __init__(self, code: int):
        super().__init__(code)
        self.code = code


class Task:
    """A hardware-timed encoder reader: a FIFO of ``size`` samples."""

    def __init__(self, size: int, channels: list[int]):
        self.size, self.channels = size, channels
        self.t0: float | None = None
        self.period = 0.0
        self.taken = 0  # samples taken since the start
        self.fifo: list[tuple[int, list[int]]] = []
        self.overflow = False


class Board:
    def __init__(self, cfg: dict):
        import vehicles

        self.cfg = cfg
        self.card = cfg["card_type"]
        n_ao, n_do, n_enc = CARDS[self.card]
        self.q8 = "q8" in self.card
        self.vt = vehicles.get_type("tandem3dof")
        self.p = self.vt.make_params([cfg["params"]]).values[0].copy()
        self.rest = float(cfg.get("rest_elevation", math.radians(-27.0)))
        self.x = np.array([self.rest, 0.0, 0.0, 0.0, 0.0, 0.0])
        self.cpr = np.asarray(cfg["counts_per_rev"], dtype=float)  # of encoder channels 0..2 (the wired ones)
        self.sign = np.asarray(cfg.get("encoder_sign", [1, 1, 1]), dtype=float)
        self.zero = np.zeros(n_enc)  # count offset per channel: counts = zero + sign q cpr / 2 pi
        self.zero[:3] = np.asarray(cfg.get("initial_counts", [0, 0, 0]), dtype=float) - self._raw()
        self.ao = np.zeros(n_ao)
        self.n_do = n_do
        self.gain = float(cfg["amplifier_gain"])
        self.lock = threading.Condition()
        self.owner: object | None = None
        self.tasks: dict[int, Task] = {}
        self.next_task = 1
        self.ao_expiration: dict[int, float] = {}
        self.do_expiration: dict[int, int] = {}
        self.wd_timeout: float | None = None
        self.wd_last = 0.0
        self.expired = False
        self.t = time.monotonic()
        self.held = False  # by the test's hand (hand "place" / "release")
        self.log = open(cfg["log"], "a", buffering=1)

    # ------------------------------------------------------------ the plant and the clock
    def _raw(self) -> np.ndarray:
        return self.sign * self.x[:3] * self.cpr / (2 * math.pi)

    def counts(self) -> np.ndarray:
        c = self.zero.copy()
        c[:3] += self._raw()
        return np.round(c).astype(np.int64)

    def _deriv(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        dx = np.empty(6)
        self.vt.rhs(x, u, self.p, dx)
        return dx

    def _step(self, h: float) -> None:
        u = self.ao[:2] * self.gain
        x = self.x
        k1 = self._deriv(x, u)
        k2 = self._deriv(x + h / 2 * k1, u)
        k3 = self._deriv(x + h / 2 * k2, u)
        k4 = self._deriv(x + h * k3, u)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if x[0] <= self.rest and (x[3] <= 0.0 or self._deriv(x, u)[3] <= 0.0):  # on the table
            x[0], x[3], x[4], x[5] = self.rest, 0.0, 0.0, 0.0
        self.x = x

    def run(self) -> None:
        """The board's clock: the plant in STEP s, task samples when due, the watchdog (lock held briefly)."""
        while True:
            with self.lock:
                now = time.monotonic()
                while self.t + STEP <= now:
                    self.t += STEP
                    if not self.held:
                        self._step(STEP)
                if now - self.t > 1.0:  # the board process itself was stopped: no catching up for ever
                    self.t = now
                wake = self.t + STEP
                for task in self.tasks.values():
                    if task.t0 is None:
                        continue
                    while task.t0 + task.taken * task.period <= now:
                        if len(task.fifo) >= task.size:
                            task.overflow = True
                        else:
                            task.fifo.append((task.taken, self.counts()[task.channels].tolist()))
                        task.taken += 1
                    wake = min(wake, task.t0 + task.taken * task.period)
                if self.wd_timeout is not None and not self.expired:
                    if now >= self.wd_last + self.wd_timeout:
                        self._expire(now)
                    else:
                        wake = min(wake, self.wd_last + self.wd_timeout)
                self.lock.notify_all()
            time.sleep(max(0.0, wake - time.monotonic()))

    def _expire(self, now: float) -> None:
        self.expired = True
        if self.ao_expiration:  # (watchdog_start checked that a q8 card has every state)
            for ch, v in self.ao_expiration.items():
                self.ao[ch] = v
        self._event("expired", since_reload=now - self.wd_last, volts=self.ao.tolist())

    def _event(self, event: str, **values) -> None:
        self.log.write(json.dumps({"event": event, "t": time.time(), **values}) + "\n")

    # ------------------------------------------------------------ the HIL calls (lock held)
    def _io(self) -> None:
        if self.expired:
            raise BoardError(WATCHDOG_EXPIRED)

    def _channels(self, channels: list[int], limit: int) -> None:
        if any(c < 0 or c >= limit for c in channels):
            raise BoardError(INVALID_ARGUMENT)

    def call(self, client: object, name: str, *args):
        if name == "open":
            if self.owner is not None and self.owner is not client:
                raise BoardError(BOARD_IN_USE)
            if args[0] != self.card:
                raise BoardError(-108)  # BOARD_NOT_FOUND: no card of that type here
            self.owner = client
            self.token = os.urandom(8).hex()
            return self.token
        if self.owner is not client:
            raise BoardError(INVALID_ARGUMENT)  # a closed card handle
        return getattr(self, "hil_" + name)(*args)

    def release(self, client: object) -> None:
        """The client closed the card or its process died: its tasks go, the watchdog runs on."""
        if self.owner is client:
            self.owner = None
            self.tasks.clear()

    def hil_close(self):
        self.tasks.clear()

    def hil_get_integer_property(self, props):
        table = {20: len(self.ao), 22: self.n_do, 17: len(self.zero)}
        if any(p not in table for p in props):
            raise BoardError(INVALID_ARGUMENT)
        return [table[p] for p in props]

    def hil_read_encoder(self, channels):
        self._io()
        self._channels(channels, len(self.zero))
        return self.counts()[channels].tolist()

    def hil_set_encoder_counts(self, channels, counts):
        self._io()
        self._channels(channels, len(self.zero))
        now = self.counts()
        for ch, c in zip(channels, counts):
            self.zero[ch] += c - now[ch]
        return None

    def hil_write_analog(self, channels, volts):
        self._io()
        self._channels(channels, len(self.ao))
        for ch, v in zip(channels, volts):
            self.ao[ch] = max(-10.0, min(10.0, v))  # the DAC's range
        self._event("write", elevation=float(self.x[0]), volts=self.ao[:2].tolist())
        return None

    def hil_task_create_encoder_reader(self, size, channels):
        self._channels(channels, len(self.zero))
        if size < 1:
            raise BoardError(INVALID_ARGUMENT)
        handle, self.next_task = self.next_task, self.next_task + 1
        self.tasks[handle] = Task(size, list(channels))
        return handle

    def _task(self, handle) -> Task:
        if handle not in self.tasks:
            raise BoardError(INVALID_ARGUMENT)
        return self.tasks[handle]

    def hil_task_start(self, handle, clock, frequency, num_samples):
        task = self._task(handle)
        if not frequency > 0:
            raise BoardError(INVALID_ARGUMENT)
        task.t0, task.period, task.taken, task.fifo, task.overflow = time.monotonic(), 1.0 / frequency, 0, [], False
        self.lock.notify_all()
        return None

    def hil_task_stop(self, handle):
        self._task(handle).t0 = None
        self.lock.notify_all()
        return None

    def hil_task_delete(self, handle):
        self._task(handle)
        del self.tasks[handle]
        return None

    def hil_task_read_encoder(self, handle, num_samples):
        """Blocks (the lock released) until num_samples are in the FIFO; returns them oldest first."""
        task = self._task(handle)
        if num_samples > task.size:
            raise BoardError(INVALID_ARGUMENT)
        while True:
            self._io()
            if task.overflow:
                raise BoardError(BUFFER_OVERFLOW)
            if task.t0 is None or self.tasks.get(handle) is not task:
                got, task.fifo = task.fifo[:num_samples], task.fifo[num_samples:]
                return [c for _, counts in got for c in counts]
            if len(task.fifo) >= num_samples:
                got, task.fifo = task.fifo[:num_samples], task.fifo[num_samples:]
                self._event("read", index=got[-1][0], unread=len(task.fifo))
                return [c for _, counts in got for c in counts]
            self.lock.wait(0.5)

    def hil_watchdog_set_analog_expiration_state(self, channels, volts):
        self._channels(channels, len(self.ao))
        if self.wd_timeout is not None or (self.q8 and any(v != 0.0 for v in volts)):
            raise BoardError(-601 if self.q8 else INVALID_ARGUMENT)  # ANALOG_EXPIRATION_STATE_NOT_ZERO
        self.ao_expiration.update(zip(channels, volts))
        return None

    def hil_watchdog_set_digital_expiration_state(self, channels, states):
        self._channels(channels, self.n_do)
        if self.wd_timeout is not None or (self.q8 and any(s != TRISTATE for s in states)):
            raise BoardError(-602 if self.q8 else INVALID_ARGUMENT)  # DIGITAL_EXPIRATION_STATE_NOT_TRISTATE
        self.do_expiration.update(zip(channels, states))
        return None

    def hil_watchdog_start(self, timeout):
        if self.q8 and (self.ao_expiration or self.do_expiration) and \
                (len(self.ao_expiration) < len(self.ao) or len(self.do_expiration) < self.n_do):
            raise BoardError(Q8_SERIES_EXPIRATIONS_NOT_CONFIGURED)
        if not timeout > 0:
            raise BoardError(INVALID_ARGUMENT)
        self.wd_timeout, self.wd_last = float(timeout), time.monotonic()
        self.lock.notify_all()
        return None

    def hil_watchdog_reload(self):
        if self.expired:
            return False
        self.wd_last = time.monotonic()
        return True

    def hil_watchdog_stop(self):
        self.wd_timeout = None
        return None

    def hil_watchdog_is_expired(self):
        return self.expired

    def hil_watchdog_clear(self):
        """Access again; the expiration states stay configured, the watchdog is stopped."""
        self.expired = False
        self.wd_timeout = None
        return None

    # ------------------------------------------------------------ the test's hand and probes
    def hand(self, what: str, *args):
        if what == "probe":
            return {"x": self.x.tolist(), "volts": self.ao.tolist(), "expired": self.expired, "held": self.held,
                    "counts": self.counts().tolist(), "watchdog": self.wd_timeout, "owner": self.owner is not None}
        if what == "place":  # the hand holds the helicopter at these angles (rad), still, until it lets go
            self.x[:3] = args[0]
            self.x[3:] = 0.0
            self.held = True
            return None
        if what == "release":
            self.held = False
            return None
        raise BoardError(INVALID_ARGUMENT)


def serve(board: Board) -> None:
    listener = Listener(board.cfg["socket"], family="AF_UNIX", authkey=AUTHKEY)
    threading.Thread(target=board.run, daemon=True).start()
    print("board ready", flush=True)
    while True:
        conn = listener.accept()
        threading.Thread(target=client, args=(board, conn), daemon=True).start()


def client(board: Board, conn) -> None:
    """One connection: the process that opened the card, or another thread of it (``attach`` with the
    card's token: HIL calls from several threads of one process, as the C library allows)."""
    me = object()
    opener = True
    try:
        while True:
            try:
                name, args = conn.recv()
            except (EOFError, OSError):
                return
            try:
                with board.lock:
                    if name == "attach":
                        if board.owner is None or args[0] != getattr(board, "token", None):
                            raise BoardError(INVALID_ARGUMENT)
                        me, opener = board.owner, False
                        reply = ("ok", None)
                    elif name.startswith("hand_"):
                        reply = ("ok", board.hand(name[5:], *args))
                    else:
                        reply = ("ok", board.call(me, name, *args))
                        if name == "close":
                            board.release(me)
            except BoardError as exc:
                reply = ("error", exc.code)
            conn.send(reply)
    finally:
        if opener:
            with board.lock:
                board.release(me)


def message(code: int) -> str:
    return MESSAGES.get(code, f"Quanser error {code}")


if __name__ == "__main__":
    with open(sys.argv[1]) as f:
        config = json.load(f)
    if os.path.exists(config["socket"]):
        os.unlink(config["socket"])
    serve(Board(config))
