"""The dashboard's tap on the bus: subscriptions, decoding (:mod:`fleet.wire`), decimation,
link health, safety state, rigs present, and the emergency stop.

Data: the rigs' ``truth`` messages, which the recorder reads anyway: about 100 per second per
rig, each a batch of per-tick rows ``[x (n), u applied (m), c (p), xi (p), latency, jitter, miss]``
(:class:`fleet.bus.rig.RigRun`), published a period after their ticks. They carry every signal the
page draws: outputs ``z = x[outputs] - x0`` (x0: the trim of the vehicle's design parameters, as
the recorder computes z; the true state of simulated rigs, the last measurement of real ones), the
input applied, the command tracked, and the link health (latency state -> command, misses, lost).
The tap does not subscribe to the per-tick topics (``state``, ``z``, ``cmd``): rigs publish ``z``
only while someone subscribes, and receiving 1000 samples/s per rig costs a zenoh-python process
about 4 % of a core per rig even before Python sees them (measured), on the rigs' own CPUs when
the dashboard runs beside them. ``truth`` goes into a zenoh ring channel drained by one tap thread
``rate`` times per second; each interval becomes one *frame* per vehicle with the minimum,
maximum and last value of every signal (so no spike disappears between frames).

Emergency stop (:meth:`BusTap.stop`): ABORT (:func:`fleet.dashboard.abort.send_abort`) on
``helilab/<fleet>/abort`` (the key monitors may publish on, which carries ABORT and nothing else) of
every fleet known, with the run number last seen there, each fleet
on its own: a fleet that fails is reported and does not keep the others from being stopped.

Everything the bus says is untrusted: fleet names are checked as key chunks when they are learnt
(at most :data:`MAX_FLEETS` fleets and :data:`MAX_VEHICLES` vehicles are kept), numbers must be
finite integers, log text valid UTF-8 and is cut to :data:`LOG_CHARS` characters; anything else is
dropped and counted (``drops`` of the state).

Replays (``fleet replay``) publish in their own key space (:data:`fleet.bus.keys.REPLAY`,
``helilab/@replay/<fleet>/...``) that no wildcard reaches: the tap subscribes there by name as
well (truth, status, log, event; rigs listed and configurations asked there too) and shows such a
fleet as ``@replay/<fleet>`` (its *label*; a live fleet's label is its name), marked ``replay``.
The stop skips replays: they fly nothing and their keys are not a live fleet's.

Each fleet's ``phase``: ``flying`` (truth rows within :data:`FRESH` s), ``finished`` (rows came,
none for :data:`FRESH` s) or ``waiting`` (no row yet); the page shows finished fleets collapsed
below the live ones.

Live tracking metrics per vehicle (``metrics`` of the state), computed from the truth rows the
tap received, with the functions of :mod:`fleet.report` themselves (:func:`fleet.report.l2`,
:func:`fleet.report.step_metrics`) on the error ``e = c - z`` in display units (deg, m): the
same definitions as the run's ``report.json``, over the rows this dashboard saw (from ``since``
s; at most :data:`HISTORY` rows per vehicle, the oldest dropped), the step counted from the first
change of the fleet's commands.

Run progress: the run's length comes from the supervisor's ``config`` queryable, which only the
controllers' and rigs' identities may read on a secured bus; every identity sees the ticks and
seconds flown (``flown`` per fleet), from the ``truth`` rows.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import zenoh

import vehicles
from ..bus.events import EventError, decode_event
from ..bus.keys import REPLAY, ROOT, KeyNameError, check_name, fleet_key, parse_vehicle_key, vehicle_key
from ..bus.presence import list_rigs
from ..bus.protocol import Control, ProtocolError, Role, Status, fetch_config
from ..truth import truth_width
from ..wire import DropCounter, Kind
from ..report import l2, step_metrics
from ..units import display_factor
from .abort import send_abort
from .log_lines import tidy

log = logging.getLogger(__name__)

RING = 4096  # truth samples queued between two drains (about 40 s of a rig; 4 s of 10 rigs)
LINK_WINDOW = 5.0  # s of ticks the link health is computed over
STATE_PERIOD = 0.25  # s between two state messages (status, link health, progress, rigs)
RIGS_PERIOD = 3.0  # s between two listings of the rigs present
LOG_LINES = 30  # log lines kept per fleet
LOG_CHARS = 500  # characters kept of one log line (the rest is cut, its length said)
MAX_FLEETS = 64  # fleets kept; beyond, the least recently heard one without data goes
MAX_VEHICLES = 256  # vehicles kept over all fleets
HISTORY = 2**17  # rows kept per vehicle for its live metrics (131 s at 1 kHz)
PENDING = 512  # truth messages kept per vehicle until its metadata is known (about 5 s of a rig)
PENDING_TOTAL = 2048  # ... and over all vehicles (messages are at most 33 KiB: 66 MiB at worst)
METRICS_PERIOD = 1.0  # s between two computations of the live metrics
FRESH = 2.0  # s without truth rows after which a fleet that flew counts as finished
REPLAY_LABEL = "@replay/"  # a replay's fleet is shown as @replay/<fleet>
MAX_RUN = 2**53  # run numbers and ticks are integers a float64 holds exactly


@dataclass
class VehicleInfo:
    """What a vehicle's type and its rig's metadata say: labels, units, limits, truth row layout, trim."""

    type: str
    outputs: list[str]
    output_units: list[str]
    inputs: list[str]
    input_units: list[str]
    states: list[str]
    state_units: list[str]
    lower: list[float] | None
    upper: list[float] | None
    n: int
    m: int
    p: int
    rate_hz: float
    output_states: list[int]
    x0: np.ndarray  # trim state of the rig's parameters (the design's, from the run configuration, wins)

    @classmethod
    def from_meta(cls, meta: dict[str, Any]) -> VehicleInfo:
        vtype = vehicles.get_type(meta["type"])
        lower, upper = input_limits(meta["type"], meta.get("parameters", {})) or (None, None)  # None: unknown
        return cls(vtype.name, [s.name for s in vtype.outputs], [s.unit for s in vtype.outputs],
                   [s.name for s in vtype.inputs], [s.unit for s in vtype.inputs],
                   [s.name for s in vtype.states], [s.unit for s in vtype.states], lower, upper,
                   vtype.n, vtype.m, vtype.p, float(meta.get("rate_hz") or 0.0), list(vtype.output_states),
                   trim_state(meta["type"], meta.get("parameters", {})))

    def describe(self) -> dict[str, Any]:
        return {"type": self.type, "outputs": self.outputs, "output_units": self.output_units,
                "inputs": self.inputs, "input_units": self.input_units, "states": self.states,
                "state_units": self.state_units, "lower": self.lower, "upper": self.upper}


def resolve_params(vtype, spec):
    """The parameters (one instance) an experiment's ``params`` give: a shipped set's or file's name,
    ``{set: NAME, name: value, ...}``, or the values themselves; None if they do not make a model."""
    try:
        if isinstance(spec, str):
            return vehicles.instance_params(vtype, [vehicles.load_param_set(spec, vtype)])
        if isinstance(spec, dict) and isinstance(spec.get("set"), str):
            extra = {k: v for k, v in spec.items() if k != "set"}
            return vehicles.instance_params(vtype, [vehicles.load_param_set(spec["set"], vtype)], [extra])
        return vtype.make_params([spec])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def trim_state(vehicle_type: str, parameters) -> np.ndarray:
    """Trim state x0 of one vehicle (zeros if the parameters do not make a model)."""
    vtype = vehicles.get_type(vehicle_type)
    params = resolve_params(vtype, parameters)
    try:
        return vtype.trim(params)[0][0] if params is not None else np.zeros(vtype.n)
    except (ValueError, KeyError, TypeError):
        return np.zeros(vtype.n)


def input_limits(vehicle_type: str, parameters) -> tuple[list[float], list[float]] | None:
    """(lower, upper) input limits of one vehicle, None if the parameters do not make a model."""
    vtype = vehicles.get_type(vehicle_type)
    params = resolve_params(vtype, parameters)
    try:
        lo, hi = vtype.input_limits(params) if params is not None else (None, None)
    except (ValueError, KeyError, TypeError):
        return None
    return (lo[0].tolist(), hi[0].tolist()) if lo is not None else None


class Bins:
    """The rows of one signal group (blocks of rows of equal width) since the last frame."""

    def __init__(self) -> None:
        self.blocks: list[np.ndarray] = []

    def add(self, block: np.ndarray) -> None:
        self.blocks.append(block)

    def take(self) -> dict[str, list[float]] | None:
        """min / max / last of every column over the interval (None if nothing came)."""
        if not self.blocks:
            return None
        block = np.concatenate(self.blocks)
        self.blocks = []
        return {"min": block.min(axis=0).tolist(), "max": block.max(axis=0).tolist(), "last": block[-1].tolist()}


class History:
    """The last :data:`HISTORY` rows ``(t, z, c)`` of one vehicle (s, SI deviations), for its live
    metrics; rows of an earlier time than the last one start a new history (a new run)."""

    def __init__(self) -> None:
        self.t = np.empty(0)
        self.z = self.c = np.empty((0, 0))
        self.n = 0
        self.added = 0  # rows added so far (a new value: metrics to compute again)
        self.moved: float | None = None  # t (s) of the first row whose command differs from the first row's

    def add(self, t: np.ndarray, z: np.ndarray, c: np.ndarray) -> None:
        if self.n and t[0] < self.t[self.n - 1] - 1e-9 or self.z.shape[1] != z.shape[1]:
            self.n, self.moved = 0, None
            self.t, self.z, self.c = np.empty(HISTORY), np.empty((HISTORY, z.shape[1])), np.empty((HISTORY, c.shape[1]))
        first = self.c[0] if self.n else c[0]
        if self.moved is None:
            changed = np.nonzero(np.any(np.abs(c - first) > 1e-9, axis=1))[0]
            self.moved = float(t[changed[0]]) if changed.size else None
        self.added += t.shape[0]
        k = min(t.shape[0], HISTORY)
        if self.n + k > HISTORY:  # drop the oldest half (one copy per HISTORY / 2 rows)
            keep = min(self.n, HISTORY // 2, HISTORY - k)
            for a in (self.t, self.z, self.c):
                a[:keep] = a[self.n - keep : self.n]
            self.n = keep
        for a, v in ((self.t, t), (self.z, z), (self.c, c)):
            a[self.n : self.n + k] = v[-k:]
        self.n += k

    def snapshot(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A copy of the rows kept: (t, z, c)."""
        return self.t[: self.n].copy(), self.z[: self.n].copy(), self.c[: self.n].copy()

    def metrics(self, info: VehicleInfo, t_ref: float | None) -> dict | None:
        """:func:`tracking_metrics` of the rows kept."""
        return tracking_metrics(info, *self.snapshot(), t_ref)


def tracking_metrics(info: VehicleInfo, t: np.ndarray, z: np.ndarray, c: np.ndarray, t_ref: float | None) -> dict | None:
    """Per output of rows ``t`` (s), ``z``, ``c`` (SI): L2 error, final error and step response from
    ``t_ref`` (:mod:`fleet.report`'s functions, display units); None for fewer than two rows."""
    if t.shape[0] < 2:
        return None
    out = {}
    for j, (name, unit) in enumerate(zip(info.outputs, info.output_units)):
        f, shown = display_factor(unit)
        zj, cj = f * z[:, j], f * c[:, j]
        out[name] = {"unit": shown, "l2": l2(cj - zj, t), "final_error": float(cj[-1] - zj[-1]),
                     "step_response": step_metrics(t, zj, cj, t_ref)}
    return {"since": float(t[0]), "until": float(t[-1]), "outputs": out}


@dataclass
class Vehicle:
    """Everything the tap knows about one vehicle of one fleet (``fleet``: its label, see the module)."""

    fleet: str
    id: str
    space: str = ROOT
    index: int | None = None
    info: VehicleInfo | None = None
    meta: dict | None = None
    z: Bins = field(default_factory=Bins)
    c: Bins = field(default_factory=Bins)
    u: Bins = field(default_factory=Bins)
    x: Bins = field(default_factory=Bins)  # states (SI, absolute, as the rig reports them)
    t: list[float] = field(default_factory=list)  # t_sim of the first and last rows in the interval
    x0: np.ndarray | None = None  # trim of the design parameters, from the run configuration
    period: float = 0.0  # control period s (from the run configuration, else from two truth messages)
    last_msg: tuple[int, float] | None = None  # (tick, t_sim) of the previous truth message
    last_t: float = 0.0  # t_sim of the last row received (s)
    tick: int = -1
    samples: int = 0  # rows received
    sent: int = 0  # rows in the frames made so far
    status: dict[str, tuple[str, int, float]] = field(default_factory=dict)  # role -> (status name, tick, wall s)
    data_wall: dict[str, float] = field(default_factory=dict)  # role -> wall time of its last rows / command
    safe: dict | None = None  # the rig's safe_state event (trigger, landing) once it is safe
    reason: str = ""  # last refusal / abort / error text
    link: deque = field(default_factory=lambda: deque(maxlen=2000))  # per truth message: (latency s/inf, miss) rows
    history: History = field(default_factory=History)
    pending: deque = field(default_factory=deque)  # truth messages before the metadata (at most PENDING)
    metrics: dict | None = None  # the last live metrics (tracking_metrics)
    metrics_at: int = 0  # history.added when they were computed

    @property
    def key(self) -> str:
        return f"{self.fleet}/{self.id}"


@dataclass
class FleetRun:
    """Run state of one fleet: the last control code and run number seen, the run's length."""

    run: int = 0
    control: str = ""
    mode: str = ""
    ticks: int = 0  # 0: unknown (no configuration answered yet)
    duration: float = 0.0
    rate_hz: float = 0.0  # control rate of the run (rigs announce 0 until a run configures them)
    config_for: int = -1  # run number the configuration was fetched for
    log: deque = field(default_factory=lambda: deque(maxlen=LOG_LINES))  # (wall s, text)
    strategy: str = ""  # from the run configuration
    heard: float = 0.0  # monotonic s of the last sample naming the fleet
    name: str = ""  # the fleet's name on the bus
    space: str = ROOT  # its key space: ROOT, or REPLAY for a replay


def fleet_label(name: str, space: str) -> str:
    """How the dashboard names fleet ``name`` of key space ``space``: ``@replay/<name>`` for a replay."""
    return name if space == ROOT else REPLAY_LABEL + name


class BusTap:
    """Subscribes to the fleet(s) on ``session`` and produces frames and state for the page.

    ``fleet``: a fleet name or ``"*"`` (every fleet). :meth:`start` runs the tap thread,
    :meth:`since` returns the frames after a sequence number, :attr:`state` the latest state.
    """

    def __init__(self, session: zenoh.Session, fleet: str = "*", rate: float = 30.0):
        self.session, self.fleet, self.rate = session, fleet, rate
        self.drops = DropCounter("dashboard")
        self.lock = threading.Lock()
        self.vehicles: dict[tuple[str, str], Vehicle] = {}
        self.fleets: dict[str, FleetRun] = {} if fleet == "*" else {check_name(fleet, "fleet name"): FleetRun(name=fleet)}
        self.rigs: list[dict] = []
        self.frames: deque[tuple[int, dict]] = deque(maxlen=int(rate * 10))  # 10 s for slow pages
        self.seq = 0
        self.state: dict = {"seq": 0}
        self.last_stop: dict | None = None  # what the last emergency stop sent and what failed
        self._stop = threading.Event()
        self._pending = 0  # truth messages held for vehicles without metadata
        self._wake = threading.Event()  # a vehicle without metadata sent rows: list the rigs now
        self._truth = [session.declare_subscriber(vehicle_key(fleet, "*", "truth", space), zenoh.handlers.RingChannel(RING))
                       for space in (ROOT, REPLAY)]
        self._subs = [session.declare_subscriber(vehicle_key(fleet, "*", topic, space), callback)
                      for space in (ROOT, REPLAY)
                      for topic, callback in (("status", self._on_status), ("log", self._on_log),
                                              ("event", self._on_event))]
        self._subs.append(session.declare_subscriber(fleet_key(fleet, "control"), self._on_control))  # replays send none
        self._threads = [threading.Thread(target=self._frames_loop, name="dashboard-tap", daemon=True),
                         threading.Thread(target=self._rigs_loop, name="dashboard-rigs", daemon=True)]

    # ------------------------------------------------------------- lifecycle
    def start(self) -> None:
        for thread in self._threads:
            thread.start()

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        for thread in self._threads:
            if thread.is_alive():
                thread.join(timeout=5)
        for sub in [*self._truth, *self._subs]:
            sub.undeclare()

    # ------------------------------------------------------------ emergency
    def stop(self) -> dict[str, list[dict]]:
        """Publish ABORT on the control key of every fleet known (the one given, or all seen), each
        in its own try: one that fails is reported and the others are still sent.

        Replays are skipped (they fly nothing; ``skipped`` lists them).

        Returns ``{"sent": [{"fleet", "run"}], "failed": [{"fleet", "run", "error"}], "skipped": [label]}``
        (sent and failed both empty: no live fleet known yet).
        """
        with self.lock:
            targets = [(name, run.run) for name, run in self.fleets.items() if run.space == ROOT]
            skipped = sorted(name for name, run in self.fleets.items() if run.space != ROOT)
        sent, failed = [], []
        for name, run in targets:
            try:
                send_abort(self.session, name, run)
            except Exception as exc:  # noqa: BLE001 - one fleet's failure must not keep the others flying
                failed.append({"fleet": name, "run": run, "error": f"{type(exc).__name__}: {exc}"[:LOG_CHARS]})
            else:
                sent.append({"fleet": name, "run": run})
        with self.lock:
            self.last_stop = {"sent": sent, "failed": failed, "skipped": skipped, "wall": time.time()}
            for item in sent:
                if item["fleet"] in self.fleets:
                    self.fleets[item["fleet"]].log.append((time.time(), f"dashboard: emergency stop sent (ABORT, run {item['run']})"))
            for item in failed:
                if item["fleet"] in self.fleets:
                    self.fleets[item["fleet"]].log.append((time.time(), f"dashboard: EMERGENCY STOP FAILED: {item['error']}"))
        return {"sent": sent, "failed": failed, "skipped": skipped}

    # -------------------------------------------------------- slow callbacks
    def _fleet(self, name: str, space: str = ROOT) -> FleetRun | None:
        """The run state of fleet ``name`` of key space ``space`` (created on first sight), None if the
        name is not a key chunk or no room is left (counted); call with the lock held."""
        label = fleet_label(name, space)
        run = self.fleets.get(label)
        if run is None:
            try:
                check_name(name, "fleet name")
            except KeyNameError as exc:
                self.drops.drop("fleet name", str(exc)[:LOG_CHARS])
                return None
            if len(self.fleets) >= MAX_FLEETS and not self._evict_fleet():
                self.drops.drop("fleets", f"more than {MAX_FLEETS} fleets: {label!r} not kept")
                return None
            run = self.fleets[label] = FleetRun(name=name, space=space)
        run.heard = time.monotonic()
        return run

    def _evict_fleet(self) -> bool:
        """Forget the least recently heard fleet that has neither data nor rigs (lock held)."""
        busy = {v.fleet for v in self.vehicles.values() if v.samples or v.info} | {self.fleet}
        idle = [(run.heard, name) for name, run in self.fleets.items() if name not in busy]
        if not idle:
            return False
        _, name = min(idle)
        del self.fleets[name]
        for key in [k for k in self.vehicles if k[0] == name]:
            self._pending -= len(self.vehicles.pop(key).pending)
        return True

    def _add_vehicle(self, fleet: str, vid: str, space: str = ROOT) -> Vehicle | None:
        """The vehicle ``vid`` of ``fleet`` in ``space`` (created on first sight, at most
        :data:`MAX_VEHICLES`; names already checked); call with the lock held."""
        if self._fleet(fleet, space) is None:
            return None
        label = fleet_label(fleet, space)
        vehicle = self.vehicles.get((label, vid))
        if vehicle is None:
            if len(self.vehicles) >= MAX_VEHICLES:
                self.drops.drop("vehicles", f"more than {MAX_VEHICLES} vehicles: {label}/{vid} not kept")
                return None
            vehicle = self.vehicles[(label, vid)] = Vehicle(label, vid, space)
        return vehicle

    def _vehicle(self, key_expr: object) -> Vehicle | None:
        """The vehicle a sample's key names (created on first sight); call with the lock held."""
        key = str(key_expr)
        space = REPLAY if key.startswith(REPLAY + "/") else ROOT
        try:
            fleet, vid, _ = parse_vehicle_key(key, space)
        except KeyNameError as exc:
            self.drops.drop("key", str(exc)[:LOG_CHARS])
            return None
        return self._add_vehicle(fleet, vid, space)

    def _on_status(self, sample: zenoh.Sample) -> None:
        msg = self.drops.decode(sample.payload.to_bytes())
        if msg is None or msg.kind != Kind.STATUS or msg.payload.size < 3:
            return
        code, tick, role = (whole(v) for v in msg.payload[:3])
        if code is None or tick is None or role is None:
            self.drops.drop("nonfinite", f"status {msg.payload[:3].tolist()}: not integers")
            return
        try:
            code, role = Status(code), Role(role)
        except ValueError:
            self.drops.drop("range", "status code or role")
            return
        with self.lock:
            vehicle = self._vehicle(sample.key_expr)
            if vehicle is not None:
                vehicle.status[role.name.lower()] = (code.name, tick, time.time())

    def _on_log(self, sample: zenoh.Sample) -> None:
        try:
            text = sample.payload.to_bytes().decode("utf-8")
        except UnicodeDecodeError:
            self.drops.drop("utf8", f"log on {sample.key_expr}: not UTF-8")
            return
        line = cut(text)
        with self.lock:
            vehicle = self._vehicle(sample.key_expr)
            if vehicle is None:
                return
            self.fleets[vehicle.fleet].log.append((time.time(), line))
            if not text.startswith("info: "):
                vehicle.reason = line

    def _on_event(self, sample: zenoh.Sample) -> None:
        """A rig's typed safety event (:mod:`fleet.bus.events`): the vehicle is safe once it is down."""
        msg = self.drops.decode(sample.payload.to_bytes())
        with self.lock:
            vehicle = self._vehicle(sample.key_expr)
            if vehicle is None:
                return
            try:
                event = decode_event(msg, vehicle.id, vehicle.index)
            except EventError as exc:
                self.drops.drop(exc.reason, str(exc))
                return
            if event.kind == "safe_state":
                vehicle.safe = event.model_dump(exclude_none=True)

    def _on_control(self, sample: zenoh.Sample) -> None:
        msg = self.drops.decode(sample.payload.to_bytes())
        if msg is None or msg.kind != Kind.CONTROL or msg.payload.size < 2:
            return
        parts = str(sample.key_expr).split("/")
        code, number = whole(msg.payload[0]), whole(msg.payload[1])
        if number is None or code is None:
            self.drops.drop("nonfinite", f"control {msg.payload[:2].tolist()}: not integers")
            return
        try:
            code = Control(code)
        except ValueError:
            self.drops.drop("range", f"unknown control code {code}")
            return
        with self.lock:
            run = self._fleet(parts[1]) if len(parts) == 3 else None
            if run is not None:
                run.run, run.control = number, code.name

    # ------------------------------------------------------------- the tap
    def _drain(self) -> None:
        """Move every queued truth sample into its vehicle's bins (tap thread)."""
        batch = []
        for channel in self._truth:
            while len(batch) < 2 * RING:
                sample = channel.try_recv()
                if sample is None:
                    break
                batch.append(sample)
        if not batch:
            return
        with self.lock:
            for sample in batch:
                msg = self.drops.decode(sample.payload.to_bytes())
                vehicle = self._vehicle(sample.key_expr) if msg is not None else None
                if vehicle is not None and vehicle.info is not None:  # rows are split by the vehicle type
                    self._file(vehicle, msg)
                elif vehicle is not None:  # kept until its metadata comes (asked for at once)
                    if len(vehicle.pending) < PENDING and self._pending < PENDING_TOTAL:
                        vehicle.pending.append(msg)
                        self._pending += 1
                    else:
                        self.drops.drop("pending", f"truth of {vehicle.key} before its metadata: not kept")
                    self._wake.set()

    def _file(self, vehicle: Vehicle, msg) -> None:
        """One truth message: z, u, c, link health of its rows (see :class:`fleet.bus.rig.RigRun`)."""
        info = vehicle.info
        n, m, p = info.n, info.m, info.p
        width = truth_width(n, m, p)
        if msg.kind != Kind.STATE or msg.payload.size == 0 or msg.payload.size % width:
            self.drops.drop("length", f"truth of {vehicle.key}: {msg.payload.size} values, rows of {width}")
            return
        rows = msg.payload.reshape(-1, width)
        vehicle.index = msg.vehicle
        if vehicle.last_msg is not None and not vehicle.period and msg.tick > vehicle.last_msg[0]:
            vehicle.period = (msg.t_sim - vehicle.last_msg[1]) / (msg.tick - vehicle.last_msg[0])
        vehicle.last_msg = (msg.tick, msg.t_sim)
        out = info.output_states
        x0 = vehicle.x0 if vehicle.x0 is not None else info.x0
        z, c = rows[:, out] - x0[out], rows[:, n + m : n + m + p]
        vehicle.z.add(z)
        vehicle.u.add(rows[:, n : n + m])
        vehicle.x.add(rows[:, :n])
        vehicle.c.add(c)
        t_last = msg.t_sim + (rows.shape[0] - 1) * vehicle.period
        period = vehicle.period or (1.0 / info.rate_hz if info.rate_hz > 0 else 0.0)
        vehicle.history.add(msg.t_sim + np.arange(rows.shape[0]) * period, z, c)
        vehicle.t = [vehicle.t[0] if vehicle.t else msg.t_sim, t_last]
        vehicle.last_t = max(vehicle.last_t, t_last)
        vehicle.tick = max(vehicle.tick, msg.tick + rows.shape[0] - 1)
        vehicle.samples += rows.shape[0]
        now = time.time()
        vehicle.data_wall["rig"] = now
        latency = rows[:, -3]
        if np.any(latency != -1.0):  # a command arrived for some of these ticks: the agent is flying
            vehicle.data_wall["agent"] = now
        vehicle.link.append(np.stack([np.where(latency == -1.0, np.inf, latency), rows[:, -1]], axis=1))

    def _frame(self) -> dict:
        """One interval: per vehicle that sent something, min/max/last of z, c, u (call with the lock)."""
        out = {}
        for vehicle in self.vehicles.values():
            z, c, u, x = vehicle.z.take(), vehicle.c.take(), vehicle.u.take(), vehicle.x.take()
            if vehicle.t:
                out[vehicle.key] = {"t": vehicle.t[-1], "t0": vehicle.t[0], "tick": vehicle.tick,
                                    "n": vehicle.samples - vehicle.sent, "z": z, "c": c, "u": u, "x": x}
                vehicle.t, vehicle.sent = [], vehicle.samples
        return out

    def _state(self) -> dict:
        """Status, safety, link health, progress per vehicle; runs per fleet; rigs (call with the lock)."""
        vehicles_out = {}
        for vehicle in sorted(self.vehicles.values(), key=lambda v: (v.fleet, v.index if v.index is not None else 1e9, v.id)):
            run = self.fleets.get(vehicle.fleet)
            vehicles_out[vehicle.key] = {
                "fleet": vehicle.fleet, "id": vehicle.id, "index": vehicle.index,
                "info": vehicle.info.describe() if vehicle.info else None,
                "status": statuses(vehicle),
                "safe": vehicle.safe, "reason": vehicle.reason, "samples": vehicle.samples, "tick": vehicle.tick,
                "progress": (vehicle.tick + 1) / run.ticks if run and run.ticks and vehicle.tick >= 0 else None,
                "link": link_health(vehicle.link, (vehicle.info.rate_hz if vehicle.info else 0.0)
                                    or (run.rate_hz if run else 0.0)),
                "replay": vehicle.space == REPLAY, "metrics": vehicle.metrics,
                "rate_hz": (1.0 / vehicle.period if vehicle.period > 0 else None) or (run.rate_hz if run else None)
                or (vehicle.info.rate_hz if vehicle.info else None) or None,
            }
        fleets = {name: {"name": r.name, "replay": r.space == REPLAY, "phase": self._phase(name),
                         "run": r.run, "control": r.control, "mode": r.mode, "ticks": r.ticks,
                         "duration": r.duration, "strategy": r.strategy, "flown": self._flown(name),
                         "log": [tidy(text, wall) for wall, text in r.log]}
                  for name, r in self.fleets.items()}
        return {"vehicles": vehicles_out, "fleets": fleets, "rigs": list(self.rigs), "stop": self.last_stop,
                "drops": self.drops.counts, "wall": time.time()}

    def _phase(self, fleet: str) -> str:
        """``flying``, ``finished`` or ``waiting`` (see the module docstring); call with the lock held."""
        walls = [v.data_wall.get("rig", 0.0) for v in self.vehicles.values() if v.fleet == fleet and v.samples]
        if not walls:
            return "waiting"
        return "flying" if time.time() - max(walls) < FRESH else "finished"

    def _update_metrics(self) -> None:
        """The live metrics of every vehicle with new rows (call WITHOUT the lock: it is taken per
        vehicle for the copy of its rows only, so the stop never waits for the arithmetic)."""
        with self.lock:
            moved: dict[str, float] = {}
            for vehicle in self.vehicles.values():
                if vehicle.history.moved is not None:
                    moved[vehicle.fleet] = min(vehicle.history.moved, moved.get(vehicle.fleet, math.inf))
            todo = [v for v in self.vehicles.values() if v.info is not None and v.history.added != v.metrics_at]
        for vehicle in todo:
            with self.lock:
                rows, info, vehicle.metrics_at = vehicle.history.snapshot(), vehicle.info, vehicle.history.added
            metrics = finite(tracking_metrics(info, *rows, moved.get(vehicle.fleet)))
            with self.lock:
                vehicle.metrics = metrics

    def _flown(self, fleet: str) -> dict | None:
        """Ticks and seconds (t_sim) flown by ``fleet``'s furthest vehicle, from its truth rows (what
        every identity may read; None before the first); call with the lock held."""
        flying = [v for v in self.vehicles.values() if v.fleet == fleet and v.tick >= 0]
        if not flying:
            return None
        lead = max(flying, key=lambda v: v.tick)
        return {"ticks": lead.tick + 1, "t": lead.last_t}

    def _frames_loop(self) -> None:
        period, next_state, next_metrics = 1.0 / self.rate, 0.0, 0.0
        while not self._stop.wait(period):
            try:
                self._drain()
                if time.monotonic() >= next_metrics:
                    next_metrics = time.monotonic() + METRICS_PERIOD
                    self._update_metrics()
                with self.lock:
                    frame = self._frame()
                    state = self._state() if time.monotonic() >= next_state else None
                    if frame:
                        self.seq += 1
                        self.frames.append((self.seq, frame))
                    if state is not None:
                        next_state = time.monotonic() + STATE_PERIOD
                        self.state = {"seq": self.state["seq"] + 1, **finite(state)}  # limits may be inf
            except Exception:  # noqa: BLE001 - the tap must outlive any one bad sample
                log.exception("dashboard tap")

    def since(self, seq: int, until: int | None = None) -> tuple[list[dict], int]:
        """Frames after ``seq`` (the oldest ones may have been dropped), up to ``until`` (default:
        the newest), and the seq of the last one returned."""
        with self.lock:
            until = self.seq if until is None else min(until, self.seq)
            return [f for s, f in self.frames if seq < s <= until], until

    # -------------------------------------------------------- rigs, configs
    def _rigs_loop(self) -> None:
        while not self._stop.is_set():
            try:
                self._file_rigs({space: list_rigs(self.session, self.fleet, timeout=1.0, space=space)
                                 for space in (ROOT, REPLAY)})
                self._fetch_configs()
            except Exception:  # noqa: BLE001 - listing again later is the remedy
                log.exception("dashboard: listing rigs")
            self._wake.wait(RIGS_PERIOD)
            self._wake.clear()

    def _file_rigs(self, found: dict[str, list]) -> None:
        """The rigs (and replays' vehicles) listed, by key space."""
        rows = []
        with self.lock:
            for space, rig in ((space, rig) for space, rigs in found.items() for rig in rigs):
                meta = dict(rig.meta or {})
                rows.append({"fleet": fleet_label(rig.fleet, space), "id": rig.vehicle, "type": meta.get("type"),
                             "driver": meta.get("driver"), "rate_hz": meta.get("rate_hz"),
                             "software": meta.get("software"), "parameters": meta.get("parameters"),
                             "replay": space == REPLAY})
                vehicle = self._add_vehicle(rig.fleet, rig.vehicle, space)
                if vehicle is None:
                    continue
                if rig.meta and vehicle.meta != rig.meta:
                    try:
                        vehicle.info, vehicle.meta = VehicleInfo.from_meta(rig.meta), rig.meta
                        while vehicle.pending:  # the rows that came before the metadata
                            self._pending -= 1
                            self._file(vehicle, vehicle.pending.popleft())
                    except (KeyError, ValueError, TypeError) as exc:
                        vehicle.reason = cut(f"metadata not understood: {exc}")
            self.rigs = rows

    def _file_design(self, fleet: str, doc: dict, period: float) -> None:
        """From a run configuration: each vehicle's index, control period and design trim (lock held)."""
        for index, item in enumerate(doc.get("fleet") or []):
            vehicle = self.vehicles.get((fleet, str(item.get("id"))))
            if vehicle is None:
                continue
            vehicle.index, vehicle.period = index, period
            if vehicle.info is not None:
                vehicle.x0 = trim_state(vehicle.info.type, _design_parameters(item))
                if vehicle.info.lower is None:  # a replay announces no parameters: the experiment's
                    limits = input_limits(vehicle.info.type, item.get("params"))
                    vehicle.info.lower, vehicle.info.upper = limits or (None, None)

    def _fetch_configs(self) -> None:
        """The length of each fleet's current run, from the supervisor's configuration queryable
        (asked of the fleets with a rig listed)."""
        with self.lock:
            wanted = [(name, run.name, run.space, run.run,
                       next((v.id for v in self.vehicles.values() if v.fleet == name and v.info), None))
                      for name, run in self.fleets.items() if run.config_for != run.run or not run.ticks]
        for name, bus_name, space, number, vid in wanted:
            if vid is None:
                continue
            try:
                config = fetch_config(self.session, vehicle_key(bus_name, vid, "config", space) + "?role=rig", timeout=1.0)
                run_doc = config["experiment"]["run"]
                ticks = int(round(float(run_doc["duration"]) * float(run_doc["control_rate"]))) + 1
            except (ProtocolError, KeyError, TypeError, ValueError, OverflowError):
                continue  # no run armed yet, or this identity may not read it (monitors):: asked again next time
            with self.lock:
                run = self.fleets.get(name)
                if run is None:  # forgotten meanwhile
                    continue
                run.ticks, run.duration, run.mode = ticks, float(run_doc["duration"]), str(config.get("mode", ""))
                run.rate_hz = float(run_doc["control_rate"])
                run.strategy = cut(str(config.get("strategy") or ""), 64)
                self._file_design(name, config["experiment"], 1.0 / run.rate_hz)
                run.config_for = number if number else int(config.get("run", 0))
                if not run.run:
                    run.run = int(config.get("run", 0))


def _design_parameters(item: dict):
    """The parameters the vehicle's gains were designed on (its ``design_params``, else ``params``)."""
    return item.get("design_params") or item.get("params") or {}


def statuses(vehicle: Vehicle, fresh: float = 1.0) -> dict[str, dict]:
    """Status per role: the last one published, or RUNNING (``inferred``) while a role's data flows
    and its last status is older (statuses are sent on changes only: a dashboard started during
    a run has not seen them)."""
    now = time.time()
    out = {role: {"code": code, "tick": tick} for role, (code, tick, _) in vehicle.status.items()}
    for role, last in vehicle.data_wall.items():
        seen = vehicle.status.get(role)
        if now - last < fresh and (seen is None or (seen[0] != "RUNNING" and seen[2] < last - 0.5)):
            out[role] = {"code": "RUNNING", "tick": vehicle.tick, "inferred": True}
    return out


def whole(value: float) -> int | None:
    """``value`` as an int if it is a finite integer of magnitude at most :data:`MAX_RUN`, else None."""
    value = float(value)
    return int(value) if math.isfinite(value) and value == int(value) and abs(value) <= MAX_RUN else None


def cut(text: str, limit: int = LOG_CHARS) -> str:
    """``text`` with at most ``limit`` characters, saying how long it was if it was cut."""
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters, cut)"


def bounded(event: dict, limit: int = LOG_CHARS) -> dict:
    """A safe-state event with at most 32 entries, its text values and keys cut to ``limit``."""
    out = {}
    for key, value in list(event.items())[:32]:
        if isinstance(value, str):
            value = cut(value, limit)
        elif not isinstance(value, (int, float, bool)) and value is not None:
            value = cut(json.dumps(value, allow_nan=True)[: limit + 1], limit)
        out[cut(str(key), 64)] = value
    return out


def finite(obj):
    """``obj`` with every non-finite float replaced by None (JSON has no NaN)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite(v) for v in obj]
    return obj


def link_health(blocks, rate_hz: float) -> dict | None:
    """Latency p50/p99 (us; None = falls on a lost command), misses and lost commands over the
    last :data:`LINK_WINDOW` s (``rate_hz`` 0: all) of ``blocks`` of rows (latency s, inf = lost; miss 0/1)."""
    if len(blocks) == 0:
        return None
    values = np.concatenate(list(blocks))
    if rate_hz > 0:
        values = values[-int(LINK_WINDOW * rate_hz):]
    latency, miss = values[:, 0], values[:, 1]
    q = lambda p: float(np.percentile(latency, p, method="inverted_cdf")) * 1e6  # noqa: E731  inf-safe
    p50, p99 = q(50), q(99)
    return {"ticks": int(values.shape[0]), "p50_us": p50 if np.isfinite(p50) else None,
            "p99_us": p99 if np.isfinite(p99) else None, "misses": int(miss.sum()),
            "lost": int(np.sum(~np.isfinite(latency))), "window_s": LINK_WINDOW}
