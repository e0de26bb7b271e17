"""Experiment files: load, validate (with YAML paths in every message) and resolve.

An experiment names a fleet, a tracking topology, a design, a reference, a plant, a run,
a backend and outputs; see docs/experiment-files.md for a complete example. The structure,
types, defaults and ranges are the typed model :class:`fleet.config.experiment.ExperimentFile`;
this module adds the checks that need the vehicle models (state and parameter names, physical
parameter values, topology, the run's size) and resolves parameter sets and CSV waypoints.
Everything happens before anything runs.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

import vehicles
from designs.augment import Layout
from designs.topology import Edge
from vehicles import ModelError, ParamArray, VehicleType

from .config import ConfigError, read_yaml, validate
from .config.experiment import (STRATEGY_NAMES, BackendSpec, DesignSpec, ExperimentFile, OutputsSpec, PlantSpec,
                                RunSpec, VehicleEntry)
from .config.rig import SafetyOverrides
from .estimator import EstimatorConfigError, resolve_estimator
from .excitation import check_excitation, envelope_problem, is_excitation
from .limits import check_experiment
from .units import display_factor

#: strategy name of fleets whose vehicles fly their own controllers (no coordinated design)
OWN = "own"
#: documented limits (docs/experiment-files.md, "Limits"): memory a run may allocate for its log, reference and delay line,
#: and vehicle-ticks it may integrate (about a minute of compute for the shipped vehicle types)
MAX_RUN_BYTES = 1024**3
MAX_VEHICLE_TICKS = 50_000_000
#: RK4 integrates a first-order lag tau stably only for step / tau below about 2.78; helilab asks for 2.5
RK4_LAG_LIMIT = 2.5


class ExperimentError(ConfigError):
    """An experiment file that cannot be run; the message starts with file and YAML path."""


@dataclass
class VehicleSpec:
    """One vehicle of the fleet, resolved."""

    id: str
    vtype: VehicleType
    params: dict[str, float]  # truth-plant parameters
    design_params: dict[str, float]  # parameters of the design model (default: the truth's)
    initial: np.ndarray  # deviation from trim, SI units, shape (n,): where the plant starts (at_rest: the rest)
    plant: PlantSpec  # truth-plant options (experiment-wide merged with per-vehicle)
    controller: Any  # the configuration model of its control law (fleet.laws)
    estimator: Any = None  # fleet.estimator.EstimatorSettings, or None: the measured state is fed back
    at_rest: bool = False  # starts resting at ``initial`` and takes off to trim before tick 0 (fleet.ramp.Ascent)


@dataclass
class StrategySpec:
    name: str
    Q: list[np.ndarray]  # per vehicle, (n_i + p) square
    R: list[np.ndarray]  # per vehicle, m_i square
    X0: str | np.ndarray
    mask: str


@dataclass
class Experiment:
    path: Path
    name: str
    description: str
    vehicles: list[VehicleSpec]
    edges: list[Edge]
    topology_name: str
    strategies: list[StrategySpec]
    sample_period: float | None
    reference: dict[str, list[dict]]
    channels: tuple[str, ...]  # performance-output names of the reference (vehicle 1's outputs)
    plant_seed: int
    run: RunSpec
    backend: BackendSpec
    outputs: OutputsSpec
    design: DesignSpec | None = None
    document: dict[str, Any] = field(default_factory=dict, repr=False)  # the validated YAML document

    @property
    def N(self) -> int:
        return len(self.vehicles)

    @property
    def control_period(self) -> float:
        return self.run.period

    @cached_property
    def layout(self) -> Layout:
        """Where every vehicle's signals live in the flat fleet arrays (computed once per experiment)."""
        return Layout.of(self)

    def strategy(self, name: str) -> StrategySpec:
        for s in self.strategies:
            if s.name == name:
                return s
        raise ExperimentError(f"{self.path}: strategy {name!r} is not in design.strategies "
                              f"({', '.join(s.name for s in self.strategies)})")

    def param_array(self, indices: list[int]) -> ParamArray:
        """Validated parameters of the listed vehicles (all of one type)."""
        vtype = self.vehicles[indices[0]].vtype
        return vtype.make_params([self.vehicles[i].params for i in indices], [f"fleet[{i}].params" for i in indices])


def load_param_set(name_or_path: str | Path, vtype: VehicleType) -> dict[str, float]:
    """:func:`vehicles.load_param_set` with a user's file read by the bounded YAML reader of every
    configuration file (:func:`fleet.config.read_yaml`); raises ``ModelError`` or ``ConfigError``."""
    return vehicles.load_param_set(name_or_path, vtype, read=lambda path: read_yaml(path, "parameter-set file"))


def load_experiment(path: str | Path) -> Experiment:
    """Read and validate an experiment file; raises :class:`ExperimentError` naming file and YAML path."""
    path = Path(path)
    try:
        doc = read_yaml(path, "experiment file")
    except ConfigError as exc:
        raise ExperimentError(str(exc)) from None
    return resolve_experiment(doc, path)


def resolve_experiment(doc: Any, path: Path, owned: bool = False) -> Experiment:
    """Validate a parsed experiment document and resolve it. The experiment keeps a deep copy of ``doc``
    as its ``document``, or ``doc`` itself when ``owned`` (the caller made it for this experiment alone
    and changes it no more, as a sweep's scenario document)."""
    try:
        spec = validate(ExperimentFile, doc, str(path))
    except ConfigError as exc:
        raise ExperimentError(str(exc)) from None
    try:
        return _Resolver(spec, doc if owned else copy.deepcopy(doc), path).experiment()
    except ModelError as exc:
        raise ExperimentError(f"{path}: {exc}") from None


class _Resolver:
    def __init__(self, spec: ExperimentFile, doc: dict, path: Path):
        self.spec, self.doc, self.path, self.base = spec, doc, path, path.parent

    def fail(self, where: str, message: str) -> None:
        raise ExperimentError(f"{self.path}: {where}: {message}")

    def experiment(self) -> Experiment:
        spec = self.spec
        fleet = [self.vehicle(i, item) for i, item in enumerate(spec.fleet)]
        ids = [v.id for v in fleet]
        for k, vid in enumerate(ids):
            if vid in ids[:k]:
                self.fail(f"fleet[{k}].id", f"duplicate vehicle id {vid!r}")
        if len({v.vtype.p for v in fleet}) > 1:
            self.fail("fleet", "vehicles must have the same number of performance outputs to track each other: "
                      + ", ".join(f"{v.id} ({v.vtype.name}) has {v.vtype.p}" for v in fleet))
        edges, topo_name = self.topology(fleet)
        channels = tuple(s.name for s in fleet[0].vtype.outputs)
        trackers = [v for v in fleet if v.controller.type == "tracker"]
        if trackers and len(trackers) != len(fleet):
            self.fail("fleet", "either every vehicle flies the coordinated tracker (controller: tracker, the "
                      "default) or every vehicle has its own controller; mixed: "
                      + ", ".join(f"{v.id}={v.controller.type}" for v in fleet))
        if trackers and spec.design is None:
            self.fail("design", "required: the fleet flies the coordinated tracker (Q and R at least)")
        if not trackers and spec.design is not None:
            self.fail("design", "not used: every vehicle has its own controller (remove this section)")
        run = spec.run
        if spec.design is not None and spec.design.sample_period is not None \
                and abs(spec.design.sample_period * run.control_rate - 1.0) > 1e-9:
            self.fail("design.sample_period", f"a discrete design must use the control period "
                      f"1/run.control_rate = {run.period:g} s, got {spec.design.sample_period:g}")
        strategies = self.strategies(spec.design, fleet)
        reference = self.reference(fleet[0], run)
        for key in ("remote_rigs", "remote_agents"):
            for k, vid in enumerate(getattr(spec.backend, key)):
                if vid not in ids:
                    self.fail(f"backend.{key}[{k}]", f"no vehicle {vid!r} in the fleet")
        if spec.backend.safety is not None:
            self.safety(spec.backend.safety, fleet)
        self.budget(fleet, run, spec.outputs)
        exp = Experiment(self.path, spec.name, spec.description, fleet, edges, topo_name, strategies,
                         spec.design.sample_period if spec.design else None, reference, channels, spec.plant.seed,
                         run, spec.backend, spec.outputs, spec.design, self.doc)
        try:  # vehicle, controller and envelope limits against each other (fleet.limits)
            check_experiment(exp, [item.design_params is not None for item in spec.fleet])
        except ConfigError as exc:
            raise ExperimentError(f"{self.path}: {exc}") from None
        return exp

    # ---------------------------------------------------------------- fleet
    def vehicle(self, i: int, item: VehicleEntry) -> VehicleSpec:
        where = f"fleet[{i}]"
        try:
            vtype = vehicles.get_type(item.type)
        except ModelError as exc:
            self.fail(f"{where}.type", str(exc))
        params = self.params(item.params, vtype, f"{where}.params")
        design_params = self.params(item.design_params, vtype, f"{where}.design_params") \
            if item.design_params is not None else params
        initial = np.zeros(vtype.n)
        names = [s.name for s in vtype.states]
        at_rest = item.initial == "rest" or (item.initial is None and self.spec.initial == "rest")
        if at_rest:
            initial = self.rest_state(vtype, params, f"{where}.initial" if item.initial else "initial")
        for key, value in (item.initial if isinstance(item.initial, dict) else {}).items():
            if key not in names:
                self.fail(f"{where}.initial.{key}", f"unknown state of {vtype.name}; known: {', '.join(names)}")
            k = names.index(key)
            initial[k] = value / display_factor(vtype.states[k].unit)[0]
        fleet_plant = self.spec.plant.model_dump(exclude={"seed"})
        plant = PlantSpec(**{**fleet_plant, **item.plant.model_dump(exclude_unset=True)})
        step = self.spec.run.integration_step
        if 0 < plant.motor_lag < step / RK4_LAG_LIMIT:
            self.fail(f"{where}.plant.motor_lag" if item.plant.motor_lag is not None else "plant.motor_lag",
                      f"{plant.motor_lag:g} s is too short for RK4 at run.integration_step = {step:g} s "
                      f"(at least {step / RK4_LAG_LIMIT:.3g} s, or 0 for no lag)")
        if plant.friction is not None and vtype.friction_axis is None:
            self.fail(f"{where}.plant.friction", f"{vtype.name} has no friction axis")
        for key in plant.noise:
            if key not in names:
                self.fail(f"plant.noise.{key}", f"unknown state of {vtype.name} (vehicle {item.id}); "
                          f"known: {', '.join(names)}")
        if plant.rates == "difference":
            rates_at = f"{where}.plant.rates" if item.plant.rates is not None else "plant.rates"
            if not vtype.rate_of:
                self.fail(rates_at, f"difference needs to know which states are rates of which: {vtype.name} "
                          f"(vehicle {item.id}) declares no rate_of; use measured")
            for key in plant.noise:
                if names.index(key) in vtype.rate_of:
                    self.fail(f"plant.noise.{key}", f"with plant.rates: difference {key} is the difference of the "
                              f"measured {names[vtype.rate_of[names.index(key)]]}; its noise comes from that "
                              f"state's noise and quantisation (vehicle {item.id})")
        controller = item.controller
        from .laws import get_law

        law = get_law(controller.type)
        if law.vehicle_types is not None and vtype.name not in law.vehicle_types:
            self.fail(f"{where}.controller", f"the {law.title or law.name} law is for "
                      f"{', '.join(law.vehicle_types)}, not {vtype.name}")
        try:
            estimator = resolve_estimator(item.estimator, vtype, plant, f"{where}.estimator")
        except EstimatorConfigError as exc:
            self.fail(exc.where, exc.message)
        return VehicleSpec(item.id, vtype, params, design_params, initial, plant, controller, estimator, at_rest)

    def rest_state(self, vtype: VehicleType, params: dict[str, float], where: str) -> np.ndarray:
        """The resting state as a deviation from the truth trim: the first output at the safety settings'
        ``rest`` (the vehicle type's, or ``backend.safety``'s), every other state at trim."""
        from .config.safety import SafetyConfig

        try:
            cfg = SafetyConfig.resolve(vtype, self.spec.backend.safety, f"{self.path}: backend.safety")
        except ConfigError as exc:
            raise ExperimentError(str(exc)) from None
        if cfg.rest is None:
            self.fail(where, f"rest: {vtype.name} has no resting value (safety.rest in backend.safety)")
        k = vtype.output_states[0]
        x0 = vtype.trim(vtype.make_params([params]))[0][0]
        state = np.zeros(vtype.n)
        state[k] = cfg.rest / display_factor(vtype.states[k].unit)[0] - x0[k]
        return state

    def params(self, spec, vtype: VehicleType, where: str) -> dict[str, float]:
        """A shipped set or file (relative to the experiment) updated with inline values."""
        if spec is None or isinstance(spec, str):
            set_name, overrides = spec or vtype.default_param_set, {}
        else:
            overrides = spec.overrides()
            set_name = spec.set or vtype.default_param_set
        candidate = self.base / set_name
        source = str(candidate) if candidate.is_file() else set_name
        try:
            base = load_param_set(source, vtype)
        except (ModelError, ConfigError) as exc:
            self.fail(where, str(exc))
        return vehicles.instance_params(vtype, [base], [overrides], [where]).row(0)

    def topology(self, fleet: list[VehicleSpec]) -> tuple[list[Edge], str]:
        """The tracking graph as :class:`designs.topology.Edge` (follower, leader or None for r, weight, scale)."""
        spec = self.spec.topology
        N, p = len(fleet), fleet[0].vtype.p
        ones = (1.0,) * p
        if spec == "serial":
            return [Edge(0, None, 1.0, ones)] + [Edge(i, i - 1, 1.0, ones) for i in range(1, N)], "serial"
        if spec == "leader_follower":
            return [Edge(0, None, 1.0, ones)] + [Edge(i, 0, 1.0, ones) for i in range(1, N)], "leader_follower"
        ids = [v.id for v in fleet]
        edges = []
        for k, e in enumerate(spec.edges):
            where = f"topology.edges[{k}]"
            if e.follower not in ids:
                self.fail(f"{where}.follower", f"no vehicle {e.follower!r} in the fleet")
            if e.source != "reference" and e.source not in ids:
                self.fail(f"{where}.source", f"no vehicle {e.source!r} in the fleet (or 'reference')")
            if np.ndim(e.scale) == 0 or len(e.scale) == p:
                scale = tuple(float(x) for x in np.broadcast_to(np.asarray(e.scale, dtype=float), (p,)))
            else:
                self.fail(f"{where}.scale", f"expected one number or {p} numbers (one per output)")
            source = None if e.source == "reference" else ids.index(e.source)
            edges.append(Edge(ids.index(e.follower), source, float(e.weight), scale))
        return edges, "graph"

    def budget(self, fleet: list[VehicleSpec], run: RunSpec, outputs: OutputsSpec) -> None:
        """Refuse, before anything is allocated, a run whose log, reference and delay line exceed
        :data:`MAX_RUN_BYTES` (the estimate is in the message)."""
        n = sum(v.vtype.n for v in fleet)
        m = sum(v.vtype.m for v in fleet)
        p = fleet[0].vtype.p
        ticks = run.ticks
        rows = (ticks - 1) // outputs.log_every + 1
        delay = max(v.plant.delay for v in fleet)
        if not delay * run.control_rate < ticks - 0.5:  # as floats: 1e308 s has no tick count
            self.fail("plant.delay", f"{delay:g} s is not shorter than the run ({run.duration:g} s)")
        delay_ticks = int(round(delay * run.control_rate))
        if ticks * len(fleet) > MAX_VEHICLE_TICKS:
            self.fail("run", f"{ticks:,} ticks of {len(fleet)} vehicles are more than the limit of "
                      f"{MAX_VEHICLE_TICKS:,} vehicle-ticks per run: shorten run.duration or lower run.control_rate")
        estimate = 8 * (rows * (1 + p + n + m + 3 * len(fleet) * p) + ticks * p + (delay_ticks + 1) * n)
        if estimate > MAX_RUN_BYTES:
            self.fail("run", f"this run would need about {estimate / 1024**3:.1f} GiB for its log and reference "
                      f"({ticks:,} ticks of {len(fleet)} vehicles, {rows:,} logged); the limit is "
                      f"{MAX_RUN_BYTES / 1024**3:.0f} GiB: shorten run.duration, lower run.control_rate or raise "
                      "outputs.log_every")

    def safety(self, overrides: SafetyOverrides, fleet: list[VehicleSpec]) -> None:
        """backend.safety is checked against every vehicle type it will be applied to, before anything runs."""
        from .config.safety import SafetyConfig

        for vtype in {v.vtype.name: v.vtype for v in fleet}.values():
            try:
                SafetyConfig.resolve(vtype, overrides, f"{self.path}: backend.safety")
            except ConfigError as exc:
                raise ExperimentError(str(exc)) from None

    # --------------------------------------------------------------- design
    def strategies(self, design: DesignSpec | None, fleet: list[VehicleSpec]) -> list[StrategySpec]:
        if design is None:  # own controllers: one pseudo-strategy
            return [StrategySpec(OWN, [], [], "identity", "block_diagonal")]
        chosen = design.strategies
        if isinstance(chosen, list):
            chosen = {name: None for name in chosen}
        out = []
        for name in [s for s in STRATEGY_NAMES if s in chosen]:
            opts = chosen[name]
            own_q = opts is not None and opts.Q is not None
            own_r = opts is not None and opts.R is not None
            qwhere = f"design.strategies.{name}.Q" if own_q else "design.Q"
            rwhere = f"design.strategies.{name}.R" if own_r else "design.R"
            Q = [self.weight(opts.Q if own_q else design.Q, v, v.vtype.n + v.vtype.p, qwhere,
                             f"{v.vtype.n} states + {v.vtype.p} integrals") for v in fleet]
            R = [self.weight(opts.R if own_r else design.R, v, v.vtype.m, rwhere, f"{v.vtype.m} inputs") for v in fleet]
            X0 = opts.X0 if opts is not None and opts.X0 is not None else design.X0
            if not isinstance(X0, str):
                X0 = np.asarray(X0, dtype=float)
            mask = opts.mask if opts is not None and opts.mask is not None else design.mask
            out.append(StrategySpec(name, Q, R, X0, mask))
        return out

    def weight(self, spec: Any, v: VehicleSpec, size: int, where: str, what: str) -> np.ndarray:
        if isinstance(spec, dict):
            key = v.id if v.id in spec else v.vtype.name if v.vtype.name in spec else None
            if key is None:
                self.fail(where, f"no entry for vehicle {v.id!r} or its type {v.vtype.name!r}")
            spec, where = spec[key], f"{where}.{key}"
        try:
            M = np.asarray(spec, dtype=float)
        except ValueError:
            self.fail(where, f"the rows of a weight matrix must have equal lengths ({what} for {v.vtype.name})")
        if M.ndim == 1:
            if M.shape[0] != size:
                self.fail(where, f"expected {size} diagonal weights ({what}) for {v.vtype.name}, got {M.shape[0]}")
            return np.diag(M)
        if M.shape != (size, size):
            self.fail(where, f"expected a {size}x{size} matrix ({what}) for {v.vtype.name}, got {M.shape}")
        return M

    # ------------------------------------------------------------ reference
    def reference(self, leader: VehicleSpec, run: RunSpec) -> dict[str, list[dict]]:
        names = [s.name for s in leader.vtype.outputs]
        out = {}
        for channel, segments in self.spec.reference.items():
            if channel not in names:
                self.fail(f"reference.{channel}", f"not a performance output of {leader.vtype.name}; "
                          f"known: {', '.join(names)}")
            resolved = []
            for k, segment in enumerate(segments):
                seg = segment.model_dump(exclude_none=True)
                wp = seg.get("waypoints")
                if wp is not None and "csv" in wp:
                    wp["points"] = self.csv_points(wp.pop("csv"), f"reference.{channel}[{k}].waypoints.csv")
                if wp is not None:
                    times = [pt[0] for pt in wp["points"]]
                    if any(b <= a for a, b in zip(times, times[1:])):
                        self.fail(f"reference.{channel}[{k}].waypoints.points", "times must be strictly increasing")
                sine = seg.get("sine")
                if sine is not None and sine.get("stop") is not None and sine["stop"] <= sine.get("start", 0.0):
                    self.fail(f"reference.{channel}[{k}].sine.stop", "must be after start")
                if is_excitation(seg):
                    problem = check_excitation(seg, f"reference.{channel}[{k}]", run.control_rate)
                    if problem:
                        self.fail(*problem)
                resolved.append(seg)
            if any(is_excitation(seg) for seg in resolved):  # the trim is computed only for excitation flights
                problem = envelope_problem(channel, resolved, self.trim_display(leader, channel), leader.vtype.name)
                if problem:
                    self.fail(f"reference.{channel}", problem)
            out[channel] = resolved
        return out

    @staticmethod
    def trim_display(v: VehicleSpec, channel: str) -> float:
        """Trim value of one performance output of vehicle v, display units."""
        k = [s.name for s in v.vtype.outputs].index(channel)
        state = v.vtype.output_states[k]
        x0 = v.vtype.trim(v.vtype.make_params([v.params]))[0][0, state]
        return float(x0 * display_factor(v.vtype.states[state].unit)[0])

    def csv_points(self, name: str, where: str) -> list[list[float]]:
        """Two numeric columns (time s, value); a header row and '#' comments are skipped."""
        path = self.base / name
        try:
            lines = path.read_text().splitlines()
        except (OSError, UnicodeDecodeError) as exc:
            self.fail(where, f"cannot read {path}: {getattr(exc, 'strerror', None) or exc}")
        rows = []
        for number, line in enumerate(lines, 1):
            text = line.split("#", 1)[0].strip()
            if not text:
                continue
            cells = [c.strip() for c in text.split(",")]
            try:
                values = [float(c) for c in cells]
            except ValueError:
                if not rows and number == next(i for i, ln in enumerate(lines, 1) if ln.split("#", 1)[0].strip()):
                    continue  # a header row
                self.fail(where, f"{path}: line {number}: expected two numbers (time s, value), got {text!r}")
            if len(values) != 2 or not all(np.isfinite(values)):
                self.fail(where, f"{path}: line {number}: expected two finite numbers (time s, value), got {text!r}")
            rows.append(values)
        if not rows:
            self.fail(where, f"{path}: no waypoints (expected rows of time s, value)")
        return rows
