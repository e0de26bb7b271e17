"""Run protocol of the bus: control and status codes, run configurations, publishers.

Timing model (one control tick k of period Ts, at every rig):

1. the rig reads its sensors and publishes ``state`` (measured state, tick k); ``z`` only
   goes out while a monitor subscribes;
2. every agent that has the states it needs for tick k runs the controller and publishes
   ``cmd`` (tick k: input, command tracked, integral state);
3. the rig applies ``cmd`` of tick k on arrival (a simulated rig integrates the period).
   ``lockstep``: tick k+1 waits for it (a stall timeout); ``realtime``: tick k+1 comes when it
   is due (START time + (k+1) Ts, the same schedule on every rig); a command that has not
   arrived by then is a deadline miss and the previous input flies that period. A rig that
   starts a tick more than a period late (overrun) flies the ticks it overran on the held
   input without publishing them;
4. a period later the rig publishes ``truth`` for tick k: true state (simulated rigs; the
   measurement for real ones), the input actually applied, and timing (latency state->cmd,
   also for a command that came late, jitter, miss).

Control (``helilab/<fleet>/control``, kind CONTROL, payload ``[code, run number]``): ARM asks
every rig and agent to fetch its configuration from the supervisor's ``config`` queryable;
TAKEOFF (only for an experiment with vehicles at rest, ``initial: rest``) has every rig fly its
take-off to trim (:mod:`fleet.bus.takeoff`); each answers AIRBORNE (tick: the take-off's periods) and
hovers; START (sent once every rig is airborne, with a start time a moment ahead) begins ticking;
STOP ends the run; ABORT ends it at once (safe state).

Monitors (a dashboard's stop) send ABORT on the fleet's
``abort`` key (``helilab/<fleet>/abort``, the same encoding), which carries ABORT and nothing else:
rigs and agents drop any other code there, and a secured router lets monitors publish there only.
Once armed, a rig or agent obeys an ABORT of any run number.

Control messages are checked against physics: a rig obeys a START only if its ``t_start`` lies
within :func:`start_window` of the moment the START arrived (the supervisor sends ``now`` in
lockstep, ``now + START_LEAD`` in realtime); any other START is dropped, counted and told to the
run's log, and the rig keeps waiting for a valid one (or ABORT, SIGINT/SIGTERM, the 60 s timeout).
Every wait of a rig before and between ticks returns at once on ABORT, SIGINT or SIGTERM.

Status (``<vehicle>/status``, kind STATUS, payload ``[code, tick, role, cpu]``) answers each step;
``cpu``: the vehicle's share (a host serving n vehicles: 1/n) of its process's CPU seconds over
its last tick loop (0 before the first), which the supervisor sums into ``timing.cpu_us_per_tick``.
"""

from __future__ import annotations

import json
import struct
import threading
import time
import zlib
from enum import IntEnum
from typing import Any

import numpy as np
import zenoh

from ..wire import FLEET_WIDE, Kind, encode_fields, vehicle_hash

SCHEMA = 1
STALL_TIMEOUT = 10.0  # s without progress in lockstep before a process gives up
START_LEAD = 1.0  # s from START to tick 0 of a realtime run (the message must reach every process)
START_SLACK = 0.5  # s (at least; 5 control periods if longer) a START's time may lie outside [now, now + START_LEAD]
INFO = "info: "  # prefix of log messages that report, rather than explain a fault


class Control(IntEnum):
    ARM = 1
    START = 2
    STOP = 3
    ABORT = 4
    TAKEOFF = 5


class Status(IntEnum):
    IDLE = 0
    ARMED = 1
    RUNNING = 2
    DONE = 3
    REFUSED = 4
    ABORTED = 5
    ERROR = 6
    AIRBORNE = 7


class Role(IntEnum):
    RIG = 1
    AGENT = 2


def start_window(period: float) -> tuple[float, float]:
    """(earliest, latest) ``t_start - t_received`` (s) a rig obeys: ``[-slack, START_LEAD + slack]``,
    slack the larger of :data:`START_SLACK` and 5 control periods ``period`` (s); clock offsets
    between the hosts of a lab (NTP: milliseconds) and the START's transit fit in it."""
    slack = max(START_SLACK, 5.0 * period)
    return -slack, START_LEAD + slack


def start_problem(extra: np.ndarray, t_received: float, period: float) -> str:
    """Why a START whose payload after ``[code, run]`` is ``extra`` (``[t_start]``, wall time s),
    received at ``t_received`` (wall time s), must not be obeyed; '' if it may."""
    if extra.size < 1 or not np.isfinite(extra[0]):
        return "a START without a finite start time"
    lo, hi = start_window(period)
    ahead = float(extra[0]) - t_received
    if not lo <= ahead <= hi:
        return (f"a START whose start time lies {ahead:+.3f} s from its arrival, outside [{lo:+.3f}, {hi:+.3f}] s "
                "(a start time must lie near now)")
    return ""


def start_check(period: float):
    """The ``check`` of :meth:`fleet.bus.node.BusNode.next_control` for a rig waiting for START (and
    TAKEOFF): a START is obeyed only when :func:`start_problem` finds nothing (control period ``period``, s)."""
    return lambda code, extra, t_received: start_problem(extra, t_received, period) if code == Control.START else ""


class ProtocolError(RuntimeError):
    """A run configuration or protocol step that cannot be honoured; the text says why."""


CONFIG_PART = 32 * 1024  # bytes per reply: zenoh's lowlatency transport does not fragment (64 KiB batches)
_PART = struct.Struct("<4sIII")  # b"HCFG", crc32 of the whole configuration, part index, part count


def config_parts(config: dict[str, Any]) -> list[bytes]:
    """The replies that carry one run configuration (JSON), each at most CONFIG_PART bytes of it."""
    raw = json.dumps({"schema": SCHEMA, **config}, allow_nan=False).encode()
    crc, count = zlib.crc32(raw), max(1, -(-len(raw) // CONFIG_PART))
    return [_PART.pack(b"HCFG", crc, i, count) + raw[i * CONFIG_PART : (i + 1) * CONFIG_PART] for i in range(count)]


def parse_config(raw: bytes, where: str) -> dict[str, Any]:
    try:
        config = json.loads(raw)
    except ValueError as exc:
        raise ProtocolError(f"{where}: configuration is not JSON: {exc}") from None
    if not isinstance(config, dict) or config.get("schema") != SCHEMA:
        raise ProtocolError(f"{where}: configuration schema {config.get('schema') if isinstance(config, dict) else '?'}"
                            f", this process speaks {SCHEMA}")
    return config


def fetch_config(session: zenoh.Session, key: str, timeout: float = 5.0) -> dict[str, Any]:
    """Ask the supervisor's queryable for a configuration (reliable request/response).

    The configuration comes in :func:`config_parts`; parts are grouped by the checksum of the
    whole, so replies from two answering queryables cannot be mixed into one.
    """
    groups: dict[int, dict[int, bytes]] = {}
    for reply in session.get(key, timeout=timeout, consolidation=zenoh.ConsolidationMode.NONE):
        if reply.ok is None:
            raise ProtocolError(f"{key}: supervisor answered with an error: {reply.err.payload.to_string()}")
        data = reply.ok.payload.to_bytes()
        if len(data) < _PART.size or data[:4] != b"HCFG":
            raise ProtocolError(f"{key}: a configuration reply without its part header")
        _, crc, index, count = _PART.unpack_from(data)
        parts = groups.setdefault(crc, {})
        if index < count:
            parts[index] = data[_PART.size :]
        if len(parts) == count:
            raw = b"".join(parts[i] for i in range(count))
            if zlib.crc32(raw) == crc:
                return parse_config(raw, key)
    raise ProtocolError(f"{key}: no configuration from the supervisor within {timeout:g} s")


def declare_publisher(session: zenoh.Session, key: str, block: bool) -> zenoh.Publisher:
    """An express publisher on ``key``: congestion blocks it (``block``, lockstep: lose nothing) or drops
    the sample (realtime: a late sample is worthless)."""
    cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
    return session.declare_publisher(key, congestion_control=cc, express=True)


class Outbox:
    """A publisher of wire messages for one vehicle and kind, numbering them (thread-safe).

    ``only_if_matched``: skip encoding and sending while no subscriber matches the key (zenoh
    tells the publisher when that changes), e.g. a rig's ``z`` that only monitors read.
    """

    def __init__(self, session: zenoh.Session, key: str, kind: Kind, vehicle: int = FLEET_WIDE,
                 vehicle_id: str = "", block: bool = True, only_if_matched: bool = False):
        self.kind = kind
        self.vehicle = vehicle
        self.hash = vehicle_hash(vehicle_id) if vehicle_id else 0
        self._pub = declare_publisher(session, key, block)
        self._seq = 0
        self._lock = threading.Lock()
        self._matched, self._listener = True, None
        if only_if_matched:
            self._listener = self._pub.declare_matching_listener(
                zenoh.handlers.Callback(self._on_matching, indirect=False))
            self._matched = self._pub.matching_status.matching

    def _on_matching(self, status: zenoh.MatchingStatus) -> None:
        self._matched = status.matching

    def send(self, payload, tick: int = 0, t_sim: float = 0.0, t_wall_ns: int | None = None) -> int:
        """Publish; returns the wall-clock send time stamped into the message (ns), 0 if skipped."""
        if not self._matched:
            return 0
        with self._lock:
            self._seq += 1
            t_wall = time.time_ns() if t_wall_ns is None else t_wall_ns
            self._pub.put(encode_fields(self.kind, np.asarray(payload, dtype=float), self.vehicle, self.hash,
                                        self._seq, tick, t_sim, t_wall))
            return t_wall

    def close(self) -> None:
        if self._listener is not None:
            self._listener.undeclare()
        self._pub.undeclare()


class BundleOutbox:
    """The publisher of one host key (:func:`fleet.bus.keys.host_key`): one bundle per call, one
    message per vehicle in it, each numbered on its own (thread-safe).

    ``vehicles``: ``{fleet index: vehicle id}`` of the vehicles it may carry.
    """

    def __init__(self, session: zenoh.Session, key: str, kind: Kind, vehicles: dict[int, str], block: bool = True):
        self.kind = kind
        self.hash = {i: vehicle_hash(vid) for i, vid in vehicles.items()}
        self._seq = dict.fromkeys(vehicles, 0)
        self._pub = declare_publisher(session, key, block)
        self._lock = threading.Lock()

    def send(self, payloads: dict[int, np.ndarray], tick: int = 0, t_sim: float = 0.0,
             t_wall_ns: int | None = None) -> None:
        """Publish ``{fleet index: payload}`` as one bundle (nothing if empty), every message stamped
        with the wall-clock send time ``t_wall_ns`` (ns; default now)."""
        if not payloads:
            return
        with self._lock:
            t_wall = time.time_ns() if t_wall_ns is None else t_wall_ns
            parts = []
            for i, payload in payloads.items():
                self._seq[i] += 1
                parts.append(encode_fields(self.kind, np.asarray(payload, dtype=float), i, self.hash[i], self._seq[i],
                                           tick, t_sim, t_wall))
            self._pub.put(b"".join(parts))

    def close(self) -> None:
        self._pub.undeclare()
