"""Compact, versioned binary message format: the helilab bus speaks it, and the recorder's
crash-safe ``truth.chunks`` (:mod:`fleet.chunks`) store its messages, so it is part of the core
(no transport here: the bus, :mod:`fleet.bus`, carries these bytes over Zenoh).

One message is a fixed 48-byte header followed by ``n`` float64 values. All fields are
little-endian; the payload starts at offset 48, so it is 8-byte aligned and decoded
without copying (:func:`numpy.frombuffer`).

======  ====  =======  ==============================================================
offset  size  type     meaning
======  ====  =======  ==============================================================
0       4     bytes    magic ``b"HELI"``
4       1     u8       schema version (:data:`VERSION`)
5       1     u8       message kind (:class:`Kind`)
6       2     u16      payload length ``n`` in float64 values (at most :data:`MAX_PAYLOAD`)
8       4     u32      vehicle index in the fleet; :data:`FLEET_WIDE` for fleet messages
12      4     u32      vehicle id hash: CRC-32 of the UTF-8 id (:func:`vehicle_hash`), 0 if none
16      8     u64      sequence number (per publisher, +1 per message)
24      8     u64      tick index of the simulation/control step
32      8     f64      t_sim: simulated time in seconds (always finite)
40      8     i64      t_wall_send: sender's wall clock, ns since the Unix epoch
48      8n    f64[n]   payload
======  ====  =======  ==============================================================

A buffer is valid only if its length is exactly ``48 + 8 n``. The payload must be finite
except for the kinds in :data:`NONFINITE_OK` (status and meta may carry NaN for "unknown"; an
EVENT's payload is not numbers but a UTF-8 JSON document in whole 8-byte words, see
:mod:`fleet.bus.events`).
:func:`decode` raises :class:`WireError` (and nothing else) for any bad buffer; receivers
use a :class:`DropCounter` so that a bad sample is dropped and counted, never fatal.

A *bundle* (one sample on a host key, :func:`fleet.bus.keys.host_key`) is 1 to
:data:`MAX_BUNDLE` such messages back to back, each complete with its own header; it is valid
only if every message in it is (:func:`decode_bundle`). A host sends one bundle per tick instead
of one sample per vehicle.
"""

from __future__ import annotations

import logging
import math
import struct
import threading
import time
import zlib
from collections import Counter
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

MAGIC = b"HELI"
VERSION = 1
HEADER = struct.Struct("<4sBBHIIQQdq")
HEADER_SIZE = HEADER.size
MAX_PAYLOAD = 4096
MAX_MESSAGE = HEADER_SIZE + 8 * MAX_PAYLOAD
FLEET_WIDE = 0xFFFFFFFF
MAX_BUNDLE = 256  # messages in one bundle

_U32 = 0xFFFFFFFF
_U64 = 0xFFFFFFFFFFFFFFFF
_I64 = 1 << 63
_F64 = np.dtype("<f8")

log = logging.getLogger(__name__)


class Kind(IntEnum):
    """What a message carries."""

    STATE = 1
    CMD = 2
    Z = 3
    REF = 4
    CONTROL = 5
    STATUS = 6
    META = 7
    EVENT = 8


NONFINITE_OK = frozenset({Kind.STATUS, Kind.META, Kind.EVENT})


class WireError(ValueError):
    """A buffer or message that is not valid on the wire; ``reason`` is a short tag."""

    REASONS = ("type", "truncated", "oversized", "length", "magic", "version", "kind", "nonfinite", "range",
               "duplicate")

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


_KINDS = {int(k): k for k in Kind}


def _kind(value: object) -> Kind:
    kind = _KINDS.get(value) if isinstance(value, int) else None
    if kind is None:
        raise WireError("kind", f"unknown kind {value!r}")
    return kind


def vehicle_hash(vehicle_id: str) -> int:
    """CRC-32 of a vehicle id, as carried in the header."""
    return zlib.crc32(vehicle_id.encode())


@dataclass(frozen=True, eq=False, slots=True)
class Message:
    """One bus message. ``payload`` is stored as a read-only float64 array (1-D to be
    encodable); ``t_wall_ns`` defaults to the creation time."""

    kind: Kind
    payload: np.ndarray
    vehicle: int = FLEET_WIDE
    vehicle_hash: int = 0
    seq: int = 0
    tick: int = 0
    t_sim: float = 0.0
    t_wall_ns: int = field(default_factory=time.time_ns)

    def __post_init__(self) -> None:
        payload = np.asarray(self.payload, dtype=np.float64)
        if payload.flags.writeable:
            payload = payload.copy()
            payload.flags.writeable = False
        object.__setattr__(self, "payload", payload)


def encode(msg: Message) -> bytes:
    """Serialise ``msg``; raises :class:`WireError` if it cannot be represented validly."""
    return encode_fields(msg.kind, msg.payload, msg.vehicle, msg.vehicle_hash, msg.seq, msg.tick, msg.t_sim,
                         msg.t_wall_ns)


def encode_fields(kind: int, payload: np.ndarray, vehicle: int, vhash: int, seq: int, tick: int, t_sim: float,
                  t_wall_ns: int) -> bytes:
    """:func:`encode` without building a :class:`Message` (the publishers' per-tick path)."""
    kind = _kind(kind)
    if payload.ndim != 1:
        raise WireError("range", f"payload must be 1-D, got shape {payload.shape}")
    if payload.size > MAX_PAYLOAD:
        raise WireError("oversized", f"payload has {payload.size} values, at most {MAX_PAYLOAD}")
    if not math.isfinite(t_sim):
        raise WireError("nonfinite", f"t_sim is {t_sim}")
    if kind not in NONFINITE_OK and not np.isfinite(payload).all():
        raise WireError("nonfinite", f"{kind.name} payload has non-finite values")
    if not (0 <= vehicle <= _U32 and 0 <= vhash <= _U32 and 0 <= seq <= _U64 and 0 <= tick <= _U64
            and -_I64 <= t_wall_ns < _I64):
        for name, value, lo, hi in (("vehicle", vehicle, 0, _U32), ("vehicle_hash", vhash, 0, _U32),
                                    ("seq", seq, 0, _U64), ("tick", tick, 0, _U64),
                                    ("t_wall_ns", t_wall_ns, -_I64, _I64 - 1)):
            if not lo <= value <= hi:
                raise WireError("range", f"{name}={value} outside [{lo}, {hi}]")
    try:
        header = HEADER.pack(MAGIC, VERSION, kind, payload.size, vehicle, vhash, seq, tick, t_sim, t_wall_ns)
    except struct.error as exc:
        raise WireError("range", str(exc)) from None
    return header + payload.astype(_F64, copy=False).tobytes()


def decode(buf: bytes | bytearray | memoryview) -> Message:
    """Parse one message; raises :class:`WireError` (only) for any invalid buffer."""
    if type(buf) is not bytes:
        if not isinstance(buf, (bytes, bytearray, memoryview)):
            raise WireError("type", f"expected a bytes-like buffer, got {type(buf).__name__}")
        buf = bytes(buf)
    size = len(buf)
    if size < HEADER_SIZE:
        raise WireError("truncated", f"{size} bytes, header needs {HEADER_SIZE}")
    if size > MAX_MESSAGE:
        raise WireError("oversized", f"{size} bytes, at most {MAX_MESSAGE}")
    magic, version, kind, n, vehicle, vhash, seq, tick, t_sim, t_wall = HEADER.unpack_from(buf)
    if magic != MAGIC:
        raise WireError("magic", f"bad magic {magic!r}")
    if version != VERSION:
        raise WireError("version", f"schema version {version}, this reader speaks {VERSION}")
    kind = _kind(kind)
    if n > MAX_PAYLOAD:
        raise WireError("oversized", f"declares {n} values, at most {MAX_PAYLOAD}")
    expected = HEADER_SIZE + 8 * n
    if size < expected:
        raise WireError("truncated", f"{size} bytes, {n} values need {expected}")
    if size > expected:
        raise WireError("length", f"{size} bytes, {n} values need exactly {expected}")
    if not math.isfinite(t_sim):
        raise WireError("nonfinite", f"t_sim is {t_sim}")
    payload = np.frombuffer(buf, dtype=_F64, count=n, offset=HEADER_SIZE)  # read-only: no copy in Message
    if kind not in NONFINITE_OK and not np.isfinite(payload).all():
        raise WireError("nonfinite", f"{kind.name} payload has non-finite values")
    return Message(kind, payload, vehicle, vhash, seq, tick, t_sim, t_wall)


def decode_bundle(buf: bytes | bytearray | memoryview, max_messages: int = MAX_BUNDLE) -> list[Message]:
    """Parse a bundle (messages back to back, each for another vehicle, at most ``max_messages``);
    raises :class:`WireError` (only) if any part of it is invalid: a bundle is taken whole or not at all."""
    if not isinstance(buf, (bytes, bytearray, memoryview)):
        raise WireError("type", f"expected a bytes-like buffer, got {type(buf).__name__}")
    max_messages = min(max_messages, MAX_BUNDLE)
    size, offset, messages = len(buf), 0, []
    if size > max_messages * MAX_MESSAGE:
        raise WireError("oversized", f"bundle of {size} bytes, at most {max_messages * MAX_MESSAGE}")
    buf = bytes(buf) if type(buf) is not bytes else buf
    while offset < size:
        if len(messages) == max_messages:
            raise WireError("oversized", f"bundle of more than {max_messages} messages")
        if size - offset < HEADER_SIZE:
            raise WireError("truncated", f"bundle message {len(messages)}: {size - offset} bytes, header needs "
                                         f"{HEADER_SIZE}")
        n = HEADER.unpack_from(buf, offset)[3]
        end = offset + HEADER_SIZE + 8 * min(n, MAX_PAYLOAD + 1)
        messages.append(decode(buf[offset:end]))
        offset = end
    if not messages:
        raise WireError("truncated", "empty bundle")
    if len({m.vehicle for m in messages}) < len(messages):
        raise WireError("duplicate", "a bundle names one vehicle twice")
    return messages


class DropCounter:
    """Decodes samples and counts the ones it drops, by reason; thread-safe.

    The first drop of each reason is logged at WARNING, later ones at DEBUG. Callers may
    also count their own drops (stale sequence number, wrong vehicle...) with :meth:`drop`.
    """

    def __init__(self, name: str = "bus") -> None:
        self.name = name
        self._counts: Counter[str] = Counter()
        self._lock = threading.Lock()

    def decode(self, buf: bytes | bytearray | memoryview) -> Message | None:
        """The decoded message, or None (counted) if ``buf`` is invalid."""
        try:
            return decode(buf)
        except WireError as exc:
            self.drop(exc.reason, str(exc))
            return None

    def decode_bundle(self, buf: bytes | bytearray | memoryview, max_messages: int = MAX_BUNDLE) -> list[Message]:
        """The bundle's messages, or [] (counted once) if any part of it is invalid."""
        try:
            return decode_bundle(buf, max_messages)
        except WireError as exc:
            self.drop(exc.reason, f"bundle: {exc}")
            return []

    def drop(self, reason: str, detail: str = "") -> None:
        """Count one dropped sample."""
        with self._lock:
            self._counts[reason] += 1
            first = self._counts[reason] == 1
        log.log(logging.WARNING if first else logging.DEBUG, "%s: dropped sample (%s)", self.name, detail or reason)

    @property
    def counts(self) -> dict[str, int]:
        """Drops so far, by reason."""
        with self._lock:
            return dict(self._counts)

    @property
    def total(self) -> int:
        with self._lock:
            return sum(self._counts.values())
