"""Run protocol of the bus: control and status codes, run configurations, publishers.

Timing model (one control tick k of period Ts, at every rig):

1. the rig reads its sensors and publishes ``state`` (measured state, tick k) and ``z``;
2. every agent that has the states it needs for tick k runs the controller and publishes
   ``cmd`` (tick k: input, command tracked, integral state);
3. ``lockstep``: the rig waits for ``cmd`` of tick k (no deadline, a stall timeout), then
   advances one period; ``realtime``: the rig waits until its next tick time at most; a
   command that has not arrived by then is a deadline miss and the previous input is held;
4. the rig publishes ``truth`` for tick k: true state (simulated rigs; the measurement for
   real ones), the input actually applied, and timing (latency state->cmd, jitter, miss).

Control (``helilab/<fleet>/control``, kind CONTROL, payload ``[code, run number]``): ARM asks
every rig and agent to fetch its configuration from the supervisor's ``config`` queryable;
START begins ticking; STOP ends the run; ABORT ends it at once (safe state).
Status (``<vehicle>/status``, kind STATUS, payload ``[code, tick, role]``) answers each step.
"""

from __future__ import annotations

import json
import threading
import time
from enum import IntEnum
from typing import Any

import numpy as np
import zenoh

from .wire import FLEET_WIDE, Kind, encode_fields, vehicle_hash

SCHEMA = 1
STALL_TIMEOUT = 10.0  # s without progress in lockstep before a process gives up


class Control(IntEnum):
    ARM = 1
    START = 2
    STOP = 3
    ABORT = 4


class Status(IntEnum):
    IDLE = 0
    ARMED = 1
    RUNNING = 2
    DONE = 3
    REFUSED = 4
    ABORTED = 5
    ERROR = 6


class Role(IntEnum):
    RIG = 1
    AGENT = 2


class ProtocolError(RuntimeError):
    """A run configuration or protocol step that cannot be honoured; the text says why."""


def config_bytes(config: dict[str, Any]) -> bytes:
    return json.dumps({"schema": SCHEMA, **config}, allow_nan=False).encode()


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
    """Ask the supervisor's queryable for a configuration (reliable request/response)."""
    for reply in session.get(key, timeout=timeout):
        if reply.ok is not None:
            return parse_config(reply.ok.payload.to_bytes(), key)
        raise ProtocolError(f"{key}: supervisor answered with an error: {reply.err.payload.to_string()}")
    raise ProtocolError(f"{key}: no configuration from the supervisor within {timeout:g} s")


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
        cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        self._pub = session.declare_publisher(key, congestion_control=cc, express=True)
        self._seq = 0
        self._lock = threading.Lock()
        self._matched, self._listener = True, None
        if only_if_matched:
            self._listener = self._pub.declare_matching_listener(
                zenoh.handlers.Callback(self._on_matching, indirect=False))
            self._matched = self._pub.matching_status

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
