"""The recorder: subscribes to every rig's ``truth`` (true state, applied input, the command
and integral state the agent sent with it, timing) and builds the run log (:class:`fleet.sim.runner.RunLog`),
so reports come from the same code as the simulator's.

Crash safety: every ``truth`` sample is also appended, as received, to ``truth.chunks`` (records
of ``u32 length, u32 CRC-32, wire message``), flushed and fsynced by a writer thread every
``sync_period`` seconds (:data:`SYNC_PERIOD`, 0.1 s, by default; ``fleet run --recorder-sync``).
That is the unsynced window: a recorder killed with SIGKILL loses at most the samples of the
last ``sync_period`` (measured: 44-60 ms of rows at 0.1 s), a shorter period costs one fsync
more per period. A recorder killed at any moment leaves a file whose records are all intact
except possibly the last one, which :func:`read_chunks` detects and skips; ``fleet report DIR``
rebuilds the log and the report from it.

Disk full: a write error stops the writer (:attr:`ChunkWriter.error` says why; the supervisor
aborts the run on it); the file is cut back to its last complete record, and the writer's
reserve (:data:`RESERVE_BYTES`, allocated when it opens) is released, so that the report of
the aborted run still finds room.
"""

from __future__ import annotations

import errno
import json
import os
import struct
import threading
import zlib
from pathlib import Path

import numpy as np
import zenoh

from ..experiment import Experiment
from ..reference import sampled
from ..runlog import RunLog
from .events import EventError, read_event
from .keys import vehicle_key
from .rigrun import TRUTH_TAIL, TRUTH_TAIL_BEFORE_BOARD, truth_width
from .origin import Origins
from .wire import DropCounter, Kind, Message

SYNC_PERIOD = 0.1  # s between fsyncs of the chunk file (the unsynced window), by default
RECORD = struct.Struct("<II")  # length, CRC-32 of the message bytes
RESERVE_BYTES = 256 * 1024  # disk space held back for the report of a run whose disk filled up


class ChunkWriter:
    """Append-only record file, flushed and fsynced every ``sync_period`` s from a background thread.

    A write error (e.g. ENOSPC) stops it: :attr:`error` says why, the file is cut back to its
    last complete record, the reserve ``<path>.reserve`` is deleted to make room for the report.
    """

    def __init__(self, path: Path, sync_period: float = SYNC_PERIOD):
        if not (0 < sync_period < float("inf")):
            raise ValueError(f"recorder sync period {sync_period!r}: expected a positive number of seconds")
        self.path, self.sync_period = path, sync_period
        self.reserve = path.with_name(path.name + ".reserve")
        with open(self.reserve, "wb") as ballast:
            try:
                os.posix_fallocate(ballast.fileno(), 0, RESERVE_BYTES)
            except OSError as exc:
                if exc.errno == errno.ENOSPC:
                    raise
                ballast.write(bytes(RESERVE_BYTES))  # a file system without fallocate
        self.file = open(path, "ab", buffering=0)  # unbuffered: nothing is left to write after an error
        self.good = self.file.tell()  # bytes of complete, synced records
        self.error: str | None = None
        self.pending: list[bytes] = []
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="chunk-writer", daemon=True)
        self.thread.start()

    def append(self, raw: bytes) -> None:
        with self.lock:
            if self.error is None:
                self.pending.append(RECORD.pack(len(raw), zlib.crc32(raw)) + raw)

    def _flush(self) -> None:
        with self.lock:
            batch, self.pending = self.pending, []
        if not batch or self.error is not None:
            return
        data = memoryview(b"".join(batch))
        try:
            written = 0
            while written < len(data):  # a short write (the disk filling up) is followed by the error
                written += self.file.write(data[written:])
            os.fsync(self.file.fileno())
            self.good += len(data)
        except OSError as exc:
            self._failed(exc)

    def _failed(self, exc: OSError) -> None:
        self.error = f"cannot write {self.path} ({exc.strerror or exc}); the recording stops at the last " \
                     "complete record"
        self.release()
        try:  # a torn record would be skipped anyway; cutting it frees its space
            os.truncate(self.path, self.good)
        except OSError:
            pass

    def release(self) -> None:
        """Give the reserved disk space back."""
        try:
            self.reserve.unlink()
        except FileNotFoundError:
            pass

    def _run(self) -> None:
        while not self.stop.wait(self.sync_period):
            self._flush()

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=5)
        self._flush()
        try:
            self.file.close()
        except OSError as exc:  # the buffered rest could not be written
            self._failed(exc)
        self.release()


def read_chunks(path: Path) -> tuple[list[bytes], int]:
    """(intact records, number of bytes at the end that were not a complete record)."""
    data = Path(path).read_bytes()
    records, offset = [], 0
    while offset + RECORD.size <= len(data):
        length, crc = RECORD.unpack_from(data, offset)
        start, end = offset + RECORD.size, offset + RECORD.size + length
        if end > len(data) or zlib.crc32(data[start:end]) != crc:
            break
        records.append(data[start:end])
        offset = end
    return records, len(data) - offset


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
        self.board_sample = np.full((T, N), -1.0)  # -1: no board clock (fleet.bus.rigrun.RigRun)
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


class Recorder(TruthTable):
    """A :class:`TruthTable` fed by the bus, mirrored into ``workdir/truth.chunks``; it also keeps
    each vehicle's last typed event of each kind (:mod:`fleet.bus.events`, checked for origin like
    ``truth``): the safety events, which its log carries as ``meta["safety_events"]``
    (``{vehicle: {"landing": {...}, "safe_state": {...}}}``), and the ``airborne`` ones in
    :attr:`take_offs` (``{vehicle: {...}}``, from which the supervisor logs the take-off)."""

    def __init__(self, session: zenoh.Session, fleet: str, exp: Experiment, x0_design: list[np.ndarray],
                 workdir: Path, run_info: dict, sync_period: float = SYNC_PERIOD):
        super().__init__(exp, x0_design)
        workdir.mkdir(parents=True, exist_ok=True)
        (workdir / "run.json").write_text(json.dumps(run_info, indent=2))
        self.chunks = ChunkWriter(workdir / "truth.chunks", sync_period)
        self.origins = Origins(fleet, [v.id for v in exp.vehicles], "truth")
        self.event_origins = Origins(fleet, [v.id for v in exp.vehicles], "event")
        self.events: dict[str, dict[str, dict]] = {}
        self.take_offs: dict[str, dict] = {}
        self.subs = [session.declare_subscriber(vehicle_key(fleet, "*", "truth"), self._on_truth),
                     session.declare_subscriber(vehicle_key(fleet, "*", "event"), self._on_event)]

    def _on_truth(self, sample: zenoh.Sample) -> None:
        raw = sample.payload.to_bytes()
        msg = self.drops.decode(raw)
        forged = msg is not None and self.origins.check(str(sample.key_expr), msg)
        if forged:  # the key (which the router's ACL guards) and the header must name one vehicle
            self.drops.drop(*forged)
        elif self.ingest(msg):
            self.chunks.append(raw)

    def _on_event(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        try:
            event = read_event(key, self.drops.decode(sample.payload.to_bytes()), self.event_origins)
        except EventError as exc:
            self.drops.drop(exc.reason, str(exc))
            return
        with self.lock:
            if event.kind == "airborne":
                self.take_offs[event.vehicle] = event.model_dump(exclude_none=True)
            else:
                self.events.setdefault(event.vehicle, {})[event.kind] = event.model_dump(exclude_none=True)

    def log(self, status: str, message: str, mode: str) -> RunLog:
        log = super().log(status, message, mode)
        with self.lock:
            log.meta["safety_events"] = {vid: dict(kinds) for vid, kinds in self.events.items()}
        return log

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()
        self.chunks.close()


def replay(workdir: Path, exp: Experiment, x0_design: list[np.ndarray]) -> tuple[TruthTable, dict, int]:
    """Rebuild a run's table from ``workdir/truth.chunks``: (table, run info, bytes of a torn last record)."""
    info = json.loads((workdir / "run.json").read_text())
    table = TruthTable(exp, x0_design)
    records, torn = read_chunks(workdir / "truth.chunks")
    for raw in records:
        table.ingest(table.drops.decode(raw))
    return table, info, torn
