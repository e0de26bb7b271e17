"""A bus run's per-tick arrays from its ``truth`` rows (as the recorder receives them, or read back
from ``bus/truth.chunks``, :mod:`fleet.chunks`), and the run log they make
(:class:`fleet.runlog.RunLog`), so that reports come from the same code as the simulator's.

``truth`` row of tick k of a vehicle with n states, m inputs and p outputs (:func:`truth_width`
values, the rig builds them in :class:`fleet.bus.rigrun.RigRun`): true state x (n), input applied u
(m), command c (p), integral state xi (p), board sample (index of the board sample the tick's
measurement came from, -1: no board clock), latency s (state(k) published -> cmd(k) received at the
rig; -1: none within two periods), jitter s (tick start - schedule), miss flag (0/1). A ``truth``
message (kind STATE, :mod:`fleet.wire`) carries one or more consecutive rows from its tick on.
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from .chunks import read_chunks
from .experiment import Experiment
from .reference import sampled
from .runlog import RunLog
from .wire import DropCounter, Kind, Message

#: values after the integral state in a ``truth`` row: board sample, latency, jitter, miss
TRUTH_TAIL = 4
#: the same before the board sample column (runs recorded by earlier versions)
TRUTH_TAIL_BEFORE_BOARD = 3


def truth_width(n: int, m: int, p: int) -> int:
    """Values per ``truth`` row of a vehicle with n states, m inputs, p outputs."""
    return n + m + 2 * p + TRUTH_TAIL


class TruthTable:
    """Per-tick arrays of a bus run, filled from ``truth`` messages (one or more ticks each)."""

    def __init__(self, exp: Experiment, x0_design: list[np.ndarray]):
        self.exp = exp
        self.x0 = x0_design
        N, p = exp.N, exp.vehicles[0].vtype.p
        self.ticks = exp.run.ticks
        T = self.ticks
        self.n = [v.vtype.n for v in exp.vehicles]
        self.m = [v.vtype.m for v in exp.vehicles]
        self.x = np.full((T, N, max(self.n)), np.nan)
        self.u = np.full((T, N, max(self.m)), np.nan)
        self.c = np.full((T, N, p), np.nan)
        self.xi = np.full((T, N, p), np.nan)
        self.latency = np.full((T, N), np.nan)
        self.jitter = np.full((T, N), np.nan)
        self.miss = np.zeros((T, N), dtype=bool)
        self.board_sample = np.full((T, N), -1.0)  # -1: no board clock
        self.have_truth = np.zeros((T, N), dtype=bool)
        self.drops = DropCounter("recorder")
        self.lock = threading.Lock()

    def ingest(self, msg: Message | None) -> bool:
        """File one decoded ``truth`` message; False (and counted) when it does not fit."""
        if msg is None:
            return False
        p = self.c.shape[2]
        i = msg.vehicle
        if msg.kind != Kind.STATE or i >= self.exp.N:
            self.drops.drop("kind", f"{msg.kind.name} of vehicle {i} on a truth key")
            return False
        n, m = self.n[i], self.m[i]
        width = truth_width(n, m, p)
        if msg.payload.size % width:  # a run recorded before rows had the board sample column
            width -= TRUTH_TAIL - TRUTH_TAIL_BEFORE_BOARD
        rows = msg.payload.size // width
        if rows == 0 or msg.payload.size != rows * width or msg.tick + rows > self.ticks:
            self.drops.drop("length", f"truth of vehicle {i}: {msg.payload.size} values at tick {msg.tick}")
            return False
        values = msg.payload.reshape(rows, width)
        ticks = slice(msg.tick, msg.tick + rows)
        with self.lock:
            self.x[ticks, i, :n] = values[:, :n]
            self.u[ticks, i, :m] = values[:, n : n + m]
            self.c[ticks, i] = values[:, n + m : n + m + p]
            self.xi[ticks, i] = values[:, n + m + p : n + m + 2 * p]
            if width == truth_width(n, m, p):
                self.board_sample[ticks, i] = values[:, -4]
            latency, jitter, miss = values[:, -3], values[:, -2], values[:, -1]
            self.latency[ticks, i] = np.where(latency != -1.0, latency, np.inf)  # inf: no command within 2 periods
            self.jitter[ticks, i] = jitter
            self.miss[ticks, i] = miss != 0
            self.have_truth[ticks, i] = True
        return True

    def finished(self, vehicle: int, through: int | None = None) -> bool:
        """Whether ticks 0 .. ``through`` - 1 (default: every tick) of one vehicle have been recorded."""
        with self.lock:
            return bool(self.have_truth[:through, vehicle].all())

    def uncommanded(self) -> list[int]:
        """The vehicles to which no command came in time at any tick recorded (none recorded: not listed)."""
        with self.lock:
            lat = self.latency[self.have_truth.all(axis=1)]
        return [i for i in range(lat.shape[1]) if lat.shape[0] and np.isinf(lat[:, i]).all()]

    def progress(self) -> int:
        """Number of leading ticks whose truth has arrived from every rig."""
        with self.lock:
            done = self.have_truth.all(axis=1)
        return int(np.argmin(done)) if not done.all() else self.ticks

    def log(self, status: str, message: str, mode: str) -> RunLog:
        exp = self.exp
        kept = self.progress()
        Ts = exp.control_period
        t = np.arange(kept) * Ts
        r = sampled(exp)[:kept]
        p = self.c.shape[2]
        z = np.empty((kept, exp.N, p))
        for i, v in enumerate(exp.vehicles):
            idx = list(v.vtype.output_states)
            z[:, i] = self.x[:kept, i, idx] - self.x0[i][idx]
        log = RunLog(t=t, r=r, z=z, c=self.c[:kept], x=self.x[:kept], u=self.u[:kept], xi=self.xi[:kept],
                     status=status, message=message)
        log.meta["timing"] = self.timing(kept, mode)
        log.meta["bus_drops"] = dict(self.drops.counts)
        return log

    def timing(self, kept: int, mode: str) -> dict:
        """Latency state published -> command received at the rig, tick jitter, deadline misses."""
        recorded = self.have_truth[:kept]
        lat = self.latency[:kept][recorded] * 1e6
        jit = np.abs(self.jitter[:kept][np.isfinite(self.jitter[:kept])]) * 1e6
        misses = int(self.miss[:kept].sum())
        return {
            "mode": mode,
            "definition": "latency: wall time from a rig publishing state(k) to it receiving cmd(k), per rig and "
                          "tick, microseconds, over every tick: a command that came after its deadline counts "
                          "with its arrival time, one that did not come within two periods counts as infinite "
                          "(percentiles that fall on those are null, see 'lost'); jitter: |tick start - schedule| "
                          "(realtime), microseconds; a deadline miss is a cmd(k) that had not arrived when tick "
                          "k+1 was due (the previous input was held); an overrun is a tick that started more than "
                          "a period late (the host stalled the rig); the ticks it overran fly on the held input "
                          "without publishing (misses, lost commands) so that every rig stays on one schedule",
            "latency_us": _stats(lat),
            "jitter_us": _stats(jit) if mode == "realtime" else None,
            "deadline_misses": misses,
            "miss_percent": 100.0 * misses / max(1, int(recorded.sum())),
            "late": int(np.sum(self.miss[:kept][recorded] & np.isfinite(lat))),
            "overruns": int(np.sum(jit > self.exp.control_period * 1e6)) if mode == "realtime" else 0,
            "lost": int(np.sum(~np.isfinite(lat))),
            "samples": int(np.isfinite(lat).sum()),
            "board_staleness_periods": self.staleness(kept),
        }

    def staleness(self, kept: int) -> dict[str, int]:
        """Per vehicle on a board-paced driver: the largest age, in periods, of a tick's measurement (tick
        index minus the board sample it came from, relative to tick 0; 0 = every reading fresh)."""
        out = {}
        for i, v in enumerate(self.exp.vehicles):
            b = self.board_sample[:kept, i]
            have = np.nonzero(self.have_truth[:kept, i] & (b >= 0))[0]
            if have.size:
                age = (have - b[have]) - (have[0] - b[have[0]])
                out[v.id] = int(age.max())
        return out


def _stats(values: np.ndarray) -> dict | None:
    """p50/p99/max/mean of ``values`` (inf allowed: such statistics are None)."""
    if not values.size:
        return None
    finite = values[np.isfinite(values)]
    q = lambda p: np.percentile(values, p, method="inverted_cdf")  # noqa: E731  (a sample value: inf-safe)
    out = {"p50": q(50), "p99": q(99), "max": values.max(),
           "mean": finite.mean() if finite.size == values.size else np.inf}
    return {k: (float(v) if np.isfinite(v) else None) for k, v in out.items()}



def read_truth(path: Path, table: TruthTable) -> tuple[list[Message], int]:
    """Fill ``table`` from the chunk file ``path`` (bounded, :func:`fleet.chunks.read_chunks`): its
    ``truth`` records go into the table; returns (every other decodable record, e.g. the typed events,
    bytes of a torn last record). Every record is decoded and checked like a sample from the bus; a bad
    one is counted in ``table.drops``."""
    records, torn = read_chunks(path)
    others = []
    for raw in records:
        msg = table.drops.decode(raw)
        if msg is not None and msg.kind != Kind.STATE:
            others.append(msg)
        else:
            table.ingest(msg)
    return others, torn
