"""Typed events of a rig, on the vehicle's own key ``helilab/<fleet>/<vehicle>/event``.

Three kinds (``kind``):

* ``airborne`` (:class:`AirborneEvent`): the vehicle's take-off from rest (``initial: rest``,
  :mod:`fleet.bus.takeoff`) is over: ``airborne`` true, or false with the ``failure`` (the
  envelope, not airborne in time, the take-off aborted); ``ascent_s``, ``tick`` (the periods it
  took), the resting and trim values and its ``trajectory``, at most :data:`MAX_ROWS` rows
  ``[t s, first output, inputs...]`` (display units, :func:`fleet.ramp.told_outcome`);
* ``landing`` (:class:`SafetyEvent`): the vehicle's controlled descent began; ``reason`` why (``run
  completed``, the abort reason: a fault, an ABORT, the supervisor gone), ``status`` (DONE,
  ABORTED, ERROR), the tick and exit code;
* ``safe_state`` (:class:`SafetyEvent`): the vehicle is down, motors off: the same fields plus the
  descent's outcome (``landed``, ``descent_s``, the output at the end, the landing height, the
  input before switching off, or ``driver``: why no descent could be flown).

Wire: one message of the bus format (:mod:`fleet.wire`) of kind EVENT with the header of a
state: the vehicle's fleet index and vehicle-id CRC (a receiver checks key, index and CRC with
:class:`fleet.bus.origin.Origins`, like a state; rig1 cannot speak for heli2), the event's tick;
its payload is the event document, UTF-8 JSON of at most :data:`MAX_EVENT` bytes (an ``airborne``
event, which carries its trajectory: :data:`MAX_AIRBORNE`), zero-padded to whole 8-byte words.
Times are wall-clock seconds since the Unix epoch. Nobody parses events out of log text: the
recorder (``report.json``: ``safety_events``; the supervisor's take-off log from the ``airborne``
ones) and the dashboard read them here.
"""

from __future__ import annotations

import json
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, TypeAdapter

from ..config.base import Spec
from ..ramp import TOLD_ROWS
from .origin import Origins
from ..wire import Kind, Message, vehicle_hash

MAX_EVENT = 4096  # bytes of one landing or safe_state document
#: bytes of one airborne document: every document its schema admits fits (the largest, about 17 KB: 30 rows
#: of 18 numbers of 24 characters, 500 escaped characters of failure); a real take-off's is about 1.2 KB
MAX_AIRBORNE = 20480
MAX_TEXT = 500  # characters of a reason or driver message
MAX_INPUTS = 16  # inputs of one vehicle an event may carry
MAX_ROWS = TOLD_ROWS  # rows of an airborne event's trajectory
Text = Annotated[str, Field(max_length=MAX_TEXT)]
Seconds = Annotated[float, Field(ge=0)]
VehicleId = Annotated[str, Field(min_length=1, max_length=64)]


class SafetyEvent(Spec):
    """One safety event of one vehicle (see the module docstring; SI units, wall times in s)."""

    kind: Literal["landing", "safe_state"]
    vehicle: VehicleId
    reason: Text
    status: Literal["DONE", "ABORTED", "ERROR"]
    tick: Annotated[int, Field(ge=0)]
    code: Annotated[int, Field(ge=0, le=255)]  # the rig's exit code for this vehicle (0: completed)
    t_trigger: Seconds  # when the landing began
    t_safe: Seconds | None = None  # safe_state: when the motors went off
    landed: bool | None = None  # safe_state: the descent reached the landing height
    descent_s: Annotated[float, Field(ge=0)] | None = None
    output: float | None = None  # the landing output at the end (display units of the vehicle type)
    landing: float | None = None  # the landing height it descended to (same units)
    u_before_off: Annotated[list[float], Field(max_length=MAX_INPUTS)] | None = None  # input before the motors went off
    driver: Text | None = None  # safe_state without a descent: what the driver said


#: one row of a take-off's trajectory: [t s into the take-off, first output, inputs...] (display units)
TrajectoryRow = Annotated[list[float], Field(min_length=3, max_length=2 + MAX_INPUTS)]


class AirborneEvent(Spec):
    """One vehicle's take-off from rest, over (see the module docstring; display units, durations in s)."""

    kind: Literal["airborne"]
    vehicle: VehicleId
    airborne: bool  # false: the take-off failed (``failure`` says why) and the vehicle lands
    failure: Text | None = None
    tick: Annotated[int, Field(ge=0, le=10**9)]  # control periods the take-off took (airborne), or flew (failed)
    ascent_s: Seconds
    rest: float  # the first output at rest, where the take-off began
    trim: float  # the first output at trim, its target
    trajectory: Annotated[list[TrajectoryRow], Field(max_length=MAX_ROWS)]


Event = Annotated[SafetyEvent | AirborneEvent, Field(discriminator="kind")]
EVENT = TypeAdapter(Event)
BOUND = {"landing": MAX_EVENT, "safe_state": MAX_EVENT, "airborne": MAX_AIRBORNE}  # bytes, by kind


class EventError(ValueError):
    """A sample on an event key that is not a valid event of its vehicle; ``reason`` is a drop tag."""

    def __init__(self, reason: str, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


def event_payload(event: SafetyEvent | AirborneEvent) -> np.ndarray:
    """The wire payload of ``event``: its JSON, zero-padded to 8-byte words, as float64 words."""
    raw = event.model_dump_json(exclude_none=True).encode()
    if len(raw) > BOUND[event.kind]:
        raise EventError("oversized", f"{event.kind} event of {len(raw)} bytes, at most {BOUND[event.kind]}")
    return np.frombuffer(raw + bytes(-len(raw) % 8), dtype="<f8")


def read_event(key: str, msg: Message | None, origins: Origins) -> SafetyEvent | AirborneEvent:
    """The event that ``msg`` (decoded from a sample on ``key``) carries; :class:`EventError` unless
    key, header and document all name the same vehicle of the fleet and the document fits the schema."""
    if msg is None:
        raise EventError("decode", f"undecodable sample on {key}")
    forged = origins.check(key, msg)
    if forged:
        raise EventError(*forged)
    return decode_event(msg, origins.by_key[key][1])


def decode_event(msg: Message | None, vehicle: str, index: int | None = None) -> SafetyEvent | AirborneEvent:
    """The event of ``msg``, received on ``vehicle``'s event key (``index``: its fleet index, if known);
    :class:`EventError` unless header (kind, CRC, index) and document all speak for ``vehicle``."""
    if msg is None:
        raise EventError("decode", f"undecodable sample on {vehicle}'s event key")
    if msg.kind != Kind.EVENT:
        raise EventError("kind", f"{msg.kind.name} on {vehicle}'s event key")
    if msg.vehicle_hash != vehicle_hash(vehicle) or (index is not None and msg.vehicle != index):
        raise EventError("header-crc" if msg.vehicle_hash != vehicle_hash(vehicle) else "header-index",
                         f"on {vehicle}'s event key, a header that speaks for another vehicle")
    raw = msg.payload.tobytes().rstrip(b"\0")
    if len(raw) > MAX_AIRBORNE:  # the largest kind's bound, before parsing
        raise EventError("oversized", f"event of {len(raw)} bytes, at most {MAX_AIRBORNE}")
    try:
        event = EVENT.validate_python(json.loads(raw.decode()))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:  # (ValidationError is a ValueError)
        raise EventError("schema", f"event of {vehicle}: {str(exc).splitlines()[0]}") from None
    if len(raw) > BOUND[event.kind]:
        raise EventError("oversized", f"{event.kind} event of {len(raw)} bytes, at most {BOUND[event.kind]}")
    if event.vehicle != vehicle:
        raise EventError("header-vehicle", f"on {vehicle}'s key, an event for {event.vehicle!r}")
    return event
