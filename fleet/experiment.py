"""Experiment files: load, validate (with YAML paths in every message) and resolve.

An experiment names a fleet, a tracking topology, a design, a reference, a plant, a run,
a backend and outputs; see README.md ("Experiment files") for a complete example and
:mod:`fleet.schema` for the structure. Validation happens before anything runs.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import yaml

import vehicles
from vehicles import ModelError, ParamArray, VehicleType

from .excitation import check_excitation, envelope_problem, is_excitation
from .schema import EXPERIMENT, STRATEGY_NAMES
from .units import display_factor

#: strategy name of fleets whose vehicles fly their own controllers (no coordinated design)
OWN = "own"

DEFAULT_RUN = {"control_rate": 1000.0, "integration_step": None, "divergence_limit": 1000.0}
DEFAULT_PLANT = {"model": "nonlinear", "saturation": True, "motor_lag": 0.0, "friction": None,
                 "encoder_counts": None, "noise": {}, "delay": 0.0, "input_resolution": 0.0}


#: Dzul, Lozano & Castillo section IV values (alpha1, alpha2: altitude pole placement; k7, k8: yaw;
#: gamma: adaptation rate; theta0 +- delta: the known interval of the hover collective k2/k1;
#: c1, c2: weights of the gradient rule theta' = -gamma (c1 (z - z_d) + c2 z_dot), paper eq 53,
#: i.e. 2 x'P b with P = [[., 1], [1, 2]]). The extraction prints alpha1 = 0.01; with it the
#: paper's own Lyapunov condition (A'P + PA < 0 needs k1 alpha1 > 1/2) fails and the adaptive
#: loop oscillates with growing amplitude, so helilab uses alpha1 = 0.1 (a lost digit; damping 0.44).
DZUL_DEFAULTS = {"theta0": 1.6, "delta": 0.22, "gamma": 0.01, "c1": 2.0, "c2": 4.0, "alpha1": 0.1,
                 "alpha2": 0.08, "k7": 0.1, "k8": 0.1}


class ExperimentError(ValueError):
    """An experiment file that cannot be run; the message starts with file and YAML path."""


def yaml_path(parts) -> str:
    """['fleet', 2, 'params', 'm_h'] -> 'fleet[2].params.m_h'."""
    out = ""
    for part in parts:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(top level)"


@dataclass
class VehicleSpec:
    """One vehicle of the fleet, resolved."""

    id: str
    vtype: VehicleType
    params: dict[str, float]  # truth-plant parameters
    design_params: dict[str, float]  # parameters of the design model (default: the truth's)
    initial: np.ndarray  # deviation from trim, SI units, shape (n,)
    plant: dict[str, Any]  # truth-plant options (experiment-wide merged with per-vehicle)
    controller: dict[str, Any] = field(default_factory=lambda: {"type": "tracker"})


@dataclass
class Edge:
    """Vehicle ``follower`` tracks ``weight * scale * z_source`` (source None = the reference)."""

    follower: int
    source: int | None
    weight: float
    scale: np.ndarray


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
    run: dict[str, float]
    backend: dict[str, Any]
    outputs: dict[str, Any]
    document: dict[str, Any] = field(repr=False)  # the validated YAML document

    @property
    def N(self) -> int:
        return len(self.vehicles)

    @property
    def control_period(self) -> float:
        return 1.0 / self.run["control_rate"]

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


def load_experiment(path: str | Path) -> Experiment:
    """Read and validate an experiment file; raises :class:`ExperimentError` naming file and YAML path."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ExperimentError(f"{path}: cannot read experiment file: {exc.strerror}") from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ExperimentError(f"{path}: not valid YAML: {exc}") from None
    return resolve_experiment(doc, path)


def resolve_experiment(doc: Any, path: Path) -> Experiment:
    """Validate a parsed experiment document and resolve it."""
    validator = jsonschema.Draft202012Validator(EXPERIMENT)
    errors = sorted(validator.iter_errors(doc), key=lambda e: (len(e.absolute_path), list(map(str, e.absolute_path))))
    if errors:
        err = jsonschema.exceptions.best_match(errors)
        raise ExperimentError(f"{path}: {yaml_path(err.absolute_path)}: {_schema_message(err)}")
    try:
        return _Resolver(doc, path).experiment()
    except ModelError as exc:
        raise ExperimentError(f"{path}: {exc}") from None


def _schema_message(err: jsonschema.ValidationError) -> str:
    if err.validator == "additionalProperties":
        return err.message.replace("Additional properties are not allowed", "unknown key")
    if err.validator == "oneOf" and err.context:
        inner = jsonschema.exceptions.best_match(err.context)
        where = yaml_path(inner.relative_path)
        return f"{inner.message}" + (f" (at {where})" if inner.relative_path else "")
    return err.message


class _Resolver:
    def __init__(self, doc: dict, path: Path):
        self.doc = doc
        self.path = path
        self.base = path.parent

    def fail(self, where: str, message: str) -> None:
        raise ExperimentError(f"{self.path}: {where}: {message}")

    def experiment(self) -> Experiment:
        doc = self.doc
        plant = {**DEFAULT_PLANT, **{k: v for k, v in doc.get("plant", {}).items() if k != "seed"}}
        fleet = [self.vehicle(i, item, plant) for i, item in enumerate(doc["fleet"])]
        ids = [v.id for v in fleet]
        dup = {i for i in ids if ids.count(i) > 1}
        if dup:
            first = sorted(dup)[0]
            self.fail(f"fleet[{ids.index(first, ids.index(first) + 1)}].id", f"duplicate vehicle id {first!r}")
        p_values = {v.vtype.p for v in fleet}
        if len(p_values) > 1:
            self.fail("fleet", "vehicles must have the same number of performance outputs to track each other: "
                      + ", ".join(f"{v.id} ({v.vtype.name}) has {v.vtype.p}" for v in fleet))
        edges, topo_name = self.topology(fleet)
        channels = tuple(s.name for s in fleet[0].vtype.outputs)
        run = {**DEFAULT_RUN, **doc["run"]}
        run = self.run(run)
        trackers = [v for v in fleet if v.controller["type"] == "tracker"]
        if trackers and len(trackers) != len(fleet):
            self.fail("fleet", "either every vehicle flies the coordinated tracker (controller: tracker, the "
                      "default) or every vehicle has its own controller; mixed: "
                      + ", ".join(f"{v.id}={v.controller['type']}" for v in fleet))
        if trackers and "design" not in doc:
            self.fail("design", "required: the fleet flies the coordinated tracker (Q and R at least)")
        if not trackers and "design" in doc:
            self.fail("design", "not used: every vehicle has its own controller (remove this section)")
        design = doc.get("design", {"Q": [], "R": [], "strategies": []})
        sample_period = design.get("sample_period")
        if sample_period is not None and abs(sample_period * run["control_rate"] - 1.0) > 1e-9:
            self.fail("design.sample_period", f"a discrete design must use the control period "
                      f"1/run.control_rate = {1.0 / run['control_rate']:g} s, got {sample_period:g}")
        strategies = self.strategies(design, fleet)
        reference = self.reference(doc["reference"], fleet[0], run)
        backend = doc.get("backend", "sim")
        backend = {"type": backend} if isinstance(backend, str) else dict(backend)
        for key in ("remote_rigs", "remote_agents"):
            for k, vid in enumerate(backend.get(key, [])):
                if vid not in ids:
                    self.fail(f"backend.{key}[{k}]", f"no vehicle {vid!r} in the fleet")
        outputs = {"figures": True, "log_every": 1, **doc.get("outputs", {})}
        return Experiment(self.path, doc["name"], doc.get("description", ""), fleet, edges, topo_name, strategies,
                          sample_period, reference, channels, int(doc.get("plant", {}).get("seed", 0)), run,
                          backend, outputs, copy.deepcopy(doc))

    # ---------------------------------------------------------------- fleet
    def vehicle(self, i: int, item: dict, plant: dict) -> VehicleSpec:
        where = f"fleet[{i}]"
        try:
            vtype = vehicles.get_type(item["type"])
        except ModelError as exc:
            self.fail(f"{where}.type", str(exc))
        params = self.params(item.get("params", vtype.default_param_set), vtype, f"{where}.params")
        design_params = self.params(item["design_params"], vtype, f"{where}.design_params") \
            if "design_params" in item else params
        initial = np.zeros(vtype.n)
        names = [s.name for s in vtype.states]
        for key, value in item.get("initial", {}).items():
            if key not in names:
                self.fail(f"{where}.initial.{key}", f"unknown state of {vtype.name}; known: {', '.join(names)}")
            k = names.index(key)
            initial[k] = value / display_factor(vtype.states[k].unit)[0]
        merged = {**plant, **item.get("plant", {})}
        if merged["friction"] and vtype.friction_axis is None:
            self.fail(f"{where}.plant.friction", f"{vtype.name} has no friction axis")
        for key in merged["noise"]:
            if key not in names:
                self.fail(f"plant.noise.{key}", f"unknown state of {vtype.name} (vehicle {item['id']}); "
                          f"known: {', '.join(names)}")
        controller = dict(item.get("controller", {"type": "tracker"}))
        if controller["type"] == "dzul" and vtype.name != "vstand_yaw":
            self.fail(f"{where}.controller", f"the Dzul et al. law is for vstand_yaw, not {vtype.name}")
        if controller["type"] == "dzul":
            controller = {**DZUL_DEFAULTS, **controller}
        return VehicleSpec(item["id"], vtype, params, design_params, initial, merged, controller)

    def params(self, spec: str | dict, vtype: VehicleType, where: str) -> dict[str, float]:
        """A shipped set or file (relative to the experiment) updated with inline values."""
        if isinstance(spec, str):
            set_name, overrides = spec, {}
        else:
            overrides = {k: v for k, v in spec.items() if k != "set"}
            set_name = spec.get("set", vtype.default_param_set)
        candidate = self.base / set_name
        source = str(candidate) if candidate.is_file() else set_name
        try:
            base = vehicles.load_param_set(source, vtype)
        except ModelError as exc:
            self.fail(where, str(exc))
        return vehicles.instance_params(vtype, [base], [overrides], [where]).row(0)

    def topology(self, fleet: list[VehicleSpec]) -> tuple[list[Edge], str]:
        spec = self.doc.get("topology", "serial")
        N, p = len(fleet), fleet[0].vtype.p
        ones = np.ones(p)
        if spec == "serial":
            return [Edge(0, None, 1.0, ones)] + [Edge(i, i - 1, 1.0, ones) for i in range(1, N)], "serial"
        if spec == "leader_follower":
            return [Edge(0, None, 1.0, ones)] + [Edge(i, 0, 1.0, ones) for i in range(1, N)], "leader_follower"
        ids = [v.id for v in fleet]
        edges = []
        for k, e in enumerate(spec["edges"]):
            where = f"topology.edges[{k}]"
            if e["follower"] not in ids:
                self.fail(f"{where}.follower", f"no vehicle {e['follower']!r} in the fleet")
            if e["source"] != "reference" and e["source"] not in ids:
                self.fail(f"{where}.source", f"no vehicle {e['source']!r} in the fleet (or 'reference')")
            scale = np.broadcast_to(np.asarray(e.get("scale", 1.0), dtype=float), (p,)).copy() \
                if np.ndim(e.get("scale", 1.0)) == 0 or len(e["scale"]) == p else None
            if scale is None:
                self.fail(f"{where}.scale", f"expected one number or {p} numbers (one per output)")
            source = None if e["source"] == "reference" else ids.index(e["source"])
            edges.append(Edge(ids.index(e["follower"]), source, float(e.get("weight", 1.0)), scale))
        return edges, "graph"

    def run(self, run: dict) -> dict:
        Ts = 1.0 / run["control_rate"]
        step = run["integration_step"] or Ts
        sub = Ts / step
        if abs(sub - round(sub)) > 1e-9 or round(sub) < 1:
            self.fail("run.integration_step", f"must divide the control period {Ts:g} s, got {step:g}")
        if run["duration"] < Ts:
            self.fail("run.duration", f"must be at least one control period ({Ts:g} s)")
        return {**run, "integration_step": Ts / round(sub), "substeps": int(round(sub))}

    # --------------------------------------------------------------- design
    def strategies(self, design: dict, fleet: list[VehicleSpec]) -> list[StrategySpec]:
        if not design["Q"]:  # own controllers: one pseudo-strategy
            return [StrategySpec(OWN, [], [], "identity", "block_diagonal")]
        chosen = design.get("strategies", STRATEGY_NAMES)
        if isinstance(chosen, list):
            chosen = {name: None for name in chosen}
        order = [s for s in STRATEGY_NAMES if s in chosen]
        out = []
        for name in order:
            opts = chosen[name] or {}
            Q_spec = opts.get("Q", design["Q"])
            R_spec = opts.get("R", design["R"])
            qwhere = f"design.strategies.{name}.Q" if "Q" in opts else "design.Q"
            rwhere = f"design.strategies.{name}.R" if "R" in opts else "design.R"
            Q = [self.weight(Q_spec, v, v.vtype.n + v.vtype.p, qwhere,
                             f"{v.vtype.n} states + {v.vtype.p} integrals") for v in fleet]
            R = [self.weight(R_spec, v, v.vtype.m, rwhere, f"{v.vtype.m} inputs") for v in fleet]
            X0 = opts.get("X0", design.get("X0", "identity"))
            if not isinstance(X0, str):
                X0 = np.asarray(X0, dtype=float)
            out.append(StrategySpec(name, Q, R, X0, opts.get("mask", design.get("mask", "block_diagonal"))))
        return out

    def weight(self, spec: Any, v: VehicleSpec, size: int, where: str, what: str) -> np.ndarray:
        if isinstance(spec, dict):
            key = v.id if v.id in spec else v.vtype.name if v.vtype.name in spec else None
            if key is None:
                self.fail(where, f"no entry for vehicle {v.id!r} or its type {v.vtype.name!r}")
            spec, where = spec[key], f"{where}.{key}"
        M = np.asarray(spec, dtype=float)
        if M.ndim == 1:
            if M.shape[0] != size:
                self.fail(where, f"expected {size} diagonal weights ({what}) for {v.vtype.name}, got {M.shape[0]}")
            return np.diag(M)
        if M.shape != (size, size):
            self.fail(where, f"expected a {size}x{size} matrix ({what}) for {v.vtype.name}, got {M.shape}")
        return M

    # ------------------------------------------------------------ reference
    def reference(self, ref: dict, leader: VehicleSpec, run: dict) -> dict[str, list[dict]]:
        names = [s.name for s in leader.vtype.outputs]
        out = {}
        for channel, segments in ref.items():
            if channel not in names:
                self.fail(f"reference.{channel}", f"not a performance output of {leader.vtype.name}; "
                          f"known: {', '.join(names)}")
            resolved = []
            for k, seg in enumerate(segments):
                seg = copy.deepcopy(seg)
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
                    problem = check_excitation(seg, f"reference.{channel}[{k}]", run["control_rate"])
                    if problem:
                        self.fail(*problem)
                resolved.append(seg)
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
        path = self.base / name
        try:
            data = np.loadtxt(path, delimiter=",", ndmin=2, comments="#")
        except OSError:
            self.fail(where, f"cannot read {path}")
        except ValueError as exc:
            self.fail(where, f"{path}: expected two numeric columns (time s, value): {exc}")
        if data.shape[1] != 2 or data.shape[0] < 1:
            self.fail(where, f"{path}: expected two columns (time s, value), got {data.shape[1]}")
        return data.tolist()
