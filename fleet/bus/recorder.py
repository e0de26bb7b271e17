"""The recorder: subscribes to every rig's ``truth`` (true state, applied input, the command
and integral state the agent sent with it, timing) and typed events, and builds the run log
(:class:`fleet.runlog.RunLog`, through the core's :class:`fleet.truth.TruthTable`), so reports come
from the same code as the simulator's.

Crash safety: every ``truth`` sample and every typed event is also appended, as received (after its
checks), to ``truth.chunks`` in the core's record format (:mod:`fleet.chunks`: unsynced window,
torn last record, disk full); :func:`rebuild` reads it back for ``fleet report DIR``, checking
every record again like a sample from the bus.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np
import zenoh

from ..chunks import SYNC_PERIOD, ChunkWriter
from ..experiment import Experiment
from ..ramp import ascent_from_outcomes
from ..runlog import RunLog
from ..truth import TruthTable, read_truth
from ..wire import Kind, Message
from .events import AirborneEvent, EventError, SafetyEvent, decode_event, read_event
from .keys import vehicle_key
from .origin import Origins

#: typed events recorded per vehicle (a run has three: airborne, landing, safe_state); later ones are
#: dropped and counted (``events``), so a rig cannot fill the disk or the report with them
MAX_EVENTS = 16


class EventTable(TruthTable):
    """A :class:`TruthTable` that also keeps each vehicle's last typed event of each kind (checked
    before they come here): the safety events, which its log carries as ``meta["safety_events"]``
    (``{vehicle: {"landing": {...}, "safe_state": {...}}}``), and the ``airborne`` ones in
    :attr:`take_offs` (``{vehicle: {...}}``, from which :meth:`log_take_off` logs the take-off)."""

    def __init__(self, exp: Experiment, x0_design: list[np.ndarray]):
        super().__init__(exp, x0_design)
        self.events: dict[str, dict[str, dict]] = {}
        self.take_offs: dict[str, dict] = {}
        self.filed: Counter[str] = Counter()

    def file_event(self, event: SafetyEvent | AirborneEvent) -> bool:
        """Keep one checked event; False (counted as ``events``) beyond :data:`MAX_EVENTS` of its vehicle."""
        with self.lock:
            full = self.filed[event.vehicle] >= MAX_EVENTS
            if not full:
                self.filed[event.vehicle] += 1
                document = event.model_dump(exclude_none=True)
                if event.kind == "airborne":
                    self.take_offs[event.vehicle] = document
                else:
                    self.events.setdefault(event.vehicle, {})[event.kind] = document
        if full:
            self.drops.drop("events", f"more than {MAX_EVENTS} events of {event.vehicle}")
        return not full

    def log(self, status: str, message: str, mode: str) -> RunLog:
        log = super().log(status, message, mode)
        with self.lock:
            log.meta["safety_events"] = {vid: dict(kinds) for vid, kinds in self.events.items()}
        return log

    def log_take_off(self, log: RunLog, ascent: dict | None) -> None:
        """Each rig's take-off into ``log`` (vehicles at rest): its duration ``ascent`` (``{vehicle:
        {"ascent_s": s, "airborne": True}}``, from the rigs' AIRBORNE statuses, ``meta["ascent"]``) and the
        trajectory its typed ``airborne`` event told (:attr:`take_offs`; ``log.ascent``)."""
        if not ascent:
            return
        with self.lock:
            told = {vid: event for vid, event in self.take_offs.items() if event["airborne"]}
        log.meta["ascent"] = ascent
        told = {vid: {**told.get(vid, {}), **a} for vid, a in ascent.items()}  # the status's duration wins
        log.ascent = ascent_from_outcomes(self.exp, told)

    def told_ascent(self) -> dict | None:
        """The ``ascent`` of :meth:`log_take_off` as the ``airborne`` events tell it (their periods, the
        AIRBORNE statuses' number), when every vehicle told one and got airborne; None otherwise."""
        with self.lock:
            told = dict(self.take_offs)
        if set(told) != {v.id for v in self.exp.vehicles} or not all(e["airborne"] for e in told.values()):
            return None
        Ts = self.exp.control_period
        return {v.id: {"ascent_s": round(told[v.id]["tick"] * Ts, 9), "airborne": True} for v in self.exp.vehicles}


class Recorder(EventTable):
    """An :class:`EventTable` fed by the bus (``truth`` and the typed events, :mod:`fleet.bus.events`,
    each checked for origin), mirrored into ``workdir/truth.chunks``."""

    def __init__(self, session: zenoh.Session, fleet: str, exp: Experiment, x0_design: list[np.ndarray],
                 workdir: Path, run_info: dict, sync_period: float = SYNC_PERIOD):
        super().__init__(exp, x0_design)
        workdir.mkdir(parents=True, exist_ok=True)
        (workdir / "run.json").write_text(json.dumps(run_info, indent=2))
        self.chunks = ChunkWriter(workdir / "truth.chunks", sync_period)
        self.origins = Origins(fleet, [v.id for v in exp.vehicles], "truth")
        self.event_origins = Origins(fleet, [v.id for v in exp.vehicles], "event")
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
        key, raw = str(sample.key_expr), sample.payload.to_bytes()
        try:
            event = read_event(key, self.drops.decode(raw), self.event_origins)
        except EventError as exc:
            self.drops.drop(exc.reason, str(exc))
            return
        if self.file_event(event):
            self.chunks.append(raw)

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()
        self.chunks.close()


def rebuild(workdir: Path, exp: Experiment, x0_design: list[np.ndarray]) -> tuple[EventTable, dict, int]:
    """A run's table rebuilt from ``workdir/truth.chunks`` (``fleet report DIR``): (table with the
    recorded events, run info of ``run.json``, bytes of a torn last record). Every record is checked
    again as on receipt: ``truth`` by :meth:`TruthTable.ingest`, an event by its header (a vehicle of
    ``exp``, its CRC) and schema (:func:`fleet.bus.events.decode_event`) and :data:`MAX_EVENTS`; a bad
    one is dropped and counted in ``table.drops``."""
    info = json.loads((workdir / "run.json").read_text())
    table = EventTable(exp, x0_design)
    others, torn = read_truth(workdir / "truth.chunks", table)
    for msg in others:
        event = _recorded_event(table, msg)
        if event is not None:
            table.file_event(event)
    return table, info, torn


def _recorded_event(table: EventTable, msg: Message) -> SafetyEvent | AirborneEvent | None:
    """The event a record of the chunk file holds, checked like one from the bus; None (counted) if not one."""
    ids = [v.id for v in table.exp.vehicles]
    if msg.kind != Kind.EVENT or msg.vehicle >= len(ids):
        table.drops.drop("kind", f"{msg.kind.name} of vehicle {msg.vehicle} in the chunk file")
        return None
    try:
        return decode_event(msg, ids[msg.vehicle], msg.vehicle)
    except EventError as exc:
        table.drops.drop(exc.reason, str(exc))
        return None
