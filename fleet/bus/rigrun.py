"""The tick state of one vehicle's run in a rig process, and the batching of its ``truth`` rows."""

from __future__ import annotations

import numpy as np

from ..truth import TRUTH_TAIL, truth_width
from .drivers import Driver
from .protocol import Outbox
from .safety import SafetySupervisor


def truth_batch(rate_hz: float) -> int:
    """Ticks per ``truth`` message: about 100 messages per second per rig, at least one tick."""
    return max(1, int(rate_hz // 100))


class RigRun:
    """The tick state of one run, shared by the rig's main thread and its command callback
    (every method is called with the rig's lock held).

    Tick k is *opened* when its measurement is taken and published, and *closed* when the next
    tick is due (realtime) or its command has been applied (lockstep). A command for the open
    tick is applied on arrival: input written, simulated plant advanced one period (checked for a
    runaway when the tick closes). A command that arrives after its tick closed is a deadline
    miss; its latency is still recorded while its ``truth`` row waits one more period to be
    published (:meth:`final_rows`).

    ``truth`` row of tick k: ``[true state (n), input applied (m), command c (p), integral
    state xi (p), board sample (the index of the board sample the tick's measurement came from, 0 =
    the run's first; -1 = a driver without a board clock), latency s (-1 = no command within two
    periods), jitter s, miss 0/1]``. Staleness of tick k's measurement: ``k - board sample`` minus its
    value at tick 0, in periods.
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
        row = np.empty(truth_width(self.n, self.m, self.p))
        row[: self.n] = self.driver.truth()
        row[-4:] = (self.driver.sample_index, -1.0, jitter, 1.0)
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

    def close_tick(self, check: bool = True) -> None:
        """The next tick is due: without a command the held input flies one more period; then
        (``check``) :meth:`check_tick`. A rig host whose simulated plants advance together (at the
        end of :meth:`fleet.bus.simgroup.SimGroup.together`) checks after that, with ``check=False`` here."""
        if not self.applied:
            self._apply()
        if check:
            self.check_tick()

    def check_tick(self) -> None:
        """The closed tick's checks, the graver first: the state its period left the plant in (one
        farther than ``divergence_limit``, the experiment's, in the state's SI units: rad, m, ...,
        from the design trim in any state, or non-finite: code 8), then the watchdog (realtime: code 7)."""
        state = self.driver.truth()
        if not (np.abs(state - self.x0) <= self.limit).all():  # also False for NaN: one check per tick
            finite = np.isfinite(state).all()
            self.fail(f"{'runaway' if finite else 'non-finite'} state at tick {self.k}", 8)
        reason = self.safety.command(self.rows[self.k][-1] == 0.0) if self.realtime else None
        if reason:
            self.fail(reason, 7)

    def _apply(self) -> None:
        row = self.rows[self.k]
        row[self.n : self.n + self.m] = self.u
        row[self.n + self.m : -TRUTH_TAIL] = self.tracked
        self.driver.write_actuators(self.u)
        self.driver.step()
        self.applied = True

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
