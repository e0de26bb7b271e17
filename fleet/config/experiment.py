"""The experiment file, typed: every section, its defaults and its limits (one place for all of them).

Units: seconds, hertz and the *display unit* of every signal (degrees for angles and deg/s for
angular rates, metres for lengths, the inputs' own units). Reference and initial values are
deviations from each vehicle's trim. Semantic checks that need the vehicle models (state names,
parameter values, topology) happen in :mod:`fleet.experiment`; everything here is structure, types
and ranges. ``fleet schema experiment`` prints the JSON schema generated from these models.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Union

import math

from pydantic import (AfterValidator, BeforeValidator, Discriminator, Field, GetCoreSchemaHandler,
                      GetJsonSchemaHandler, Tag, TypeAdapter, ValidationInfo, create_model, field_validator,
                      model_validator)
from pydantic_core import core_schema

from ..excitation import SEGMENTS as EXCITATION_SEGMENTS
from ..laws import LAWS, check_entry, laws, tag_of
from .base import Matrix, Name, NonNegative, Positive, Spec, Vector
from .rig import SafetyOverrides

STRATEGY_NAMES = ("serial", "decentralized", "centralized")
StrategyName = Literal["serial", "decentralized", "centralized"]
MaskName = Literal["block_diagonal", "own_plus_predecessor_outputs"]

#: documented limits (docs/experiment-files.md "Limits"): a run is refused before anything is allocated beyond them
MAX_VEHICLES = 200
MAX_SUBSTEPS = 10_000  # RK4 steps per control period
MAX_RATE = 100_000.0  # Hz


def _finite_weight(value: Any) -> Any:
    """A weight is a vector (diagonal), a square matrix, or a mapping vehicle-id / type -> one of those."""
    def numbers(row, where=""):
        if not isinstance(row, list) or not row:
            raise ValueError(f"expected a non-empty list of numbers{where}, got {type(row).__name__}")
        for x in row:
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                raise ValueError(f"weights must be finite numbers{where}, got {x!r}")

    def one(w, where=""):
        if isinstance(w, (int, float)) and not isinstance(w, bool):
            raise ValueError(f"expected a list of diagonal weights or a matrix{where}, got the number {w!r}")
        if isinstance(w, list) and w and all(isinstance(r, list) for r in w):
            for r in w:
                numbers(r, where)
        else:
            numbers(w, where)

    if isinstance(value, dict):
        if not value:
            raise ValueError("must not be empty")
        for key, w in value.items():
            one(w, f" (at {key})")
    else:
        one(value)
    return value


Weight = Annotated[Any, AfterValidator(_finite_weight)]
X0Spec = Union[Literal["identity", "step"], Matrix]


class FrictionSpec(Spec):
    """Karnopp stick-slip friction on the travel axis: N m, N m, N m s/rad."""

    static: NonNegative = 0.0
    coulomb: NonNegative = 0.0
    viscous: NonNegative = 0.0


RatesMode = Literal["measured", "difference"]
RATES_DOC = ("measured: rate sensors (truth + plant.noise); difference: the rates are the backward differences "
             "of the measured (noisy, quantised, delayed) angles at the control period, as an encoder-only rig "
             "gives them (the vehicle type's rate_of)")


class PlantSpec(Spec):
    """The truth plant flown in simulation (the design model stays the clean linearisation)."""

    model: Literal["nonlinear", "linear"] = "nonlinear"
    saturation: bool = Field(True, description="the actuators' own limits (the controller always clamps)")
    motor_lag: Annotated[float, Field(ge=0, le=10.0)] = Field(0.0, description="s, first-order lag on every input")
    friction: FrictionSpec | None = None
    encoder_counts: Annotated[int, Field(ge=1, le=2**31)] | None = Field(None, description="counts per revolution")
    noise: dict[str, NonNegative] = Field(default_factory=dict, description="Gaussian sigma per state, display units")
    delay: NonNegative = Field(0.0, description="s, measurement transport delay, rounded to control ticks")
    input_resolution: NonNegative = Field(0.0, description="command resolution in input units; 0 = continuous")
    rates: RatesMode = Field("measured", description=RATES_DOC)


class PlantOverrides(Spec):
    """Per-vehicle truth-plant options; what is not given comes from the experiment's ``plant``."""

    model: Literal["nonlinear", "linear"] | None = None
    saturation: bool | None = None
    motor_lag: Annotated[float, Field(ge=0, le=10.0)] | None = None
    friction: FrictionSpec | None = None
    encoder_counts: Annotated[int, Field(ge=1, le=2**31)] | None = None
    noise: dict[str, NonNegative] | None = None
    delay: NonNegative | None = None
    input_resolution: NonNegative | None = None
    rates: RatesMode | None = Field(None, description=RATES_DOC)


class FleetPlantSpec(PlantSpec):
    seed: Annotated[int, Field(ge=0, lt=2**63)] = Field(0, description="vehicle i draws noise from default_rng([seed, i])")


class ParamsInline(Spec):
    """A parameter set updated with per-instance values: ``{set: NAME_OR_FILE, m_h: 1.6, ...}``."""

    model_config = {**Spec.model_config, "extra": "allow"}
    set: str | None = None

    @model_validator(mode="after")
    def _numbers(self):
        for key, value in (self.model_extra or {}).items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"{key}: expected a finite number, got {value!r}")
        return self

    def overrides(self) -> dict[str, float]:
        """The per-instance values, by parameter name."""
        return {key: float(value) for key, value in (self.model_extra or {}).items()}


def _params_tag(value: Any) -> str | None:
    return "params:name" if isinstance(value, str) else "params:inline" if isinstance(value, dict) else None


ParamsSpec = Annotated[Union[Annotated[str, Tag("params:name")], Annotated[ParamsInline, Tag("params:inline")]],
                       Discriminator(_params_tag, custom_error_type="params",
                                     custom_error_message="expected a parameter-set name or file, or a mapping "
                                                          "{set: ..., parameter: value}")]


def _controller_union():
    """The registered laws' models as one union, chosen by ``type`` (and the law's variant key)."""
    tags = {model: f"law:{tag}" for law in laws().values() for tag, model in law.specs.items()}

    def tag(value: Any) -> str | None:
        return f"law:{tag_of(value)}" if isinstance(value, dict) else tags.get(type(value))

    return Annotated[Union[tuple(Annotated[model, Tag(t)] for model, t in tags.items())], Discriminator(tag)]


_controller_adapter: tuple[int, TypeAdapter] | None = None  # (law registry generation, adapter of the union)


def controller_adapter() -> TypeAdapter:
    """The validator of a controller section for the laws registered now (rebuilt after a registration)."""
    global _controller_adapter
    laws()  # every law's module imported: their registrations count
    if _controller_adapter is None or _controller_adapter[0] != LAWS.generation:
        _controller_adapter = (LAWS.generation, TypeAdapter(_controller_union()))
    return _controller_adapter[1]


class ControllerSpec:
    """``fleet[i].controller``: one of the laws registered when the file is validated (:mod:`fleet.laws`).

    Validated through :func:`controller_adapter` at validation time, not frozen into the schema when
    this module is imported, so a law registered later (a plug-in, any import order) is accepted.
    """

    @classmethod
    def __get_pydantic_core_schema__(cls, source: Any, handler: GetCoreSchemaHandler) -> core_schema.CoreSchema:
        return core_schema.no_info_plain_validator_function(
            lambda value: controller_adapter().validate_python(check_entry(value)))

    @classmethod
    def __get_pydantic_json_schema__(cls, schema: core_schema.CoreSchema, handler: GetJsonSchemaHandler):
        return handler(controller_adapter().core_schema)


class EstimatorSpec(Spec):
    """A steady-state Kalman filter in the vehicle's controller (:mod:`fleet.estimator`).

    Designed on the vehicle's design model, discrete at the control rate; the controller feeds back
    its estimate instead of the measured state, so the rates come from the model. Sigmas in display
    units (``state_noise`` per sqrt(s)), ``input_noise`` in the inputs' own units.
    """

    type: Literal["kalman"]
    measured: Annotated[list[str], Field(min_length=1)] | None = Field(
        None, description="measured states (default: the vehicle type's encoder angles)")
    measurement_noise: dict[str, NonNegative] = Field(
        default_factory=dict, description="sigma per measured state (default: the plant's noise); encoder "
                                          "quantisation (plant.encoder_counts) is added")
    input_noise: dict[str, NonNegative] = Field(
        default_factory=dict, description="sigma of an input disturbance per input (process noise)")
    state_noise: dict[str, NonNegative] = Field(
        default_factory=dict, description="process-noise intensity per state, display units per sqrt(s)")


def _initial(value: Any) -> Any:
    if value is None or value == "rest" or isinstance(value, dict):
        return value
    raise ValueError(f"expected rest or a mapping of initial deviations (state: value), got {value!r}")


class VehicleEntry(Spec):
    """One vehicle of ``fleet``."""

    id: Name
    type: str
    params: ParamsSpec | None = Field(None, description="shipped set, YAML file relative to the experiment, or inline")
    design_params: ParamsSpec | None = Field(None, description="the model the gains are designed on (default: params)")
    initial: Annotated[dict[str, float] | Literal["rest"] | None, BeforeValidator(_initial)] = Field(
        None, description="initial deviation from trim, display units; or rest: resting (on the table, at the "
        "bottom stop), the run starts with the take-off to trim (the experiment's clock starts once airborne)")
    plant: PlantOverrides = Field(default_factory=PlantOverrides)
    controller: ControllerSpec = Field(default_factory=lambda: laws()["tracker"].specs["tracker"]())
    estimator: EstimatorSpec | None = Field(None, description="state estimator in the controller (none: the "
                                                             "measured state is fed back)")


class Edge(Spec):
    """``follower`` tracks ``weight * scale * z_source`` (source: a vehicle id or ``reference``)."""

    follower: Name
    source: Name
    weight: float = 1.0
    scale: float | Vector = 1.0


class TopologyGraph(Spec):
    edges: Annotated[list[Edge], Field(min_length=1)]


def _topology_tag(value: Any) -> str | None:
    return "topology:name" if isinstance(value, str) else "topology:graph" if isinstance(value, dict) else None


TopologySpec = Annotated[Union[Annotated[Literal["serial", "leader_follower"], Tag("topology:name")],
                               Annotated[TopologyGraph, Tag("topology:graph")]],
                         Discriminator(_topology_tag, custom_error_type="topology",
                                       custom_error_message="expected serial, leader_follower or {edges: [...]}")]


class StrategyOptions(Spec):
    """Per-strategy weights and options (override the design's)."""

    Q: Weight | None = None
    R: Weight | None = None
    X0: X0Spec | None = None
    mask: MaskName | None = None


def _strategies_tag(value: Any) -> str | None:
    return "strategies:list" if isinstance(value, list) else "strategies:map" if isinstance(value, dict) else None


def _known_strategies(value: Any) -> Any:
    names = value if isinstance(value, list) else list(value) if isinstance(value, dict) else []
    for name in names:
        if name not in STRATEGY_NAMES:
            raise ValueError(f"unknown strategy {name!r}; known: {', '.join(STRATEGY_NAMES)}")
    return value


StrategiesSpec = Annotated[
    Annotated[Union[Annotated[Annotated[list[StrategyName], Field(min_length=1)], Tag("strategies:list")],
                    Annotated[dict[StrategyName, StrategyOptions | None], Tag("strategies:map")]],
              Discriminator(_strategies_tag, custom_error_type="strategies",
                            custom_error_message="expected a list of strategies or a mapping strategy -> options")],
    BeforeValidator(_known_strategies)]


ModelSetEntry = dict[str, Union[float, str, dict[str, float]]]


class ModelsSpec(Spec):
    """``design.models``: the plant models a robust design averages over (:mod:`fleet.robust_models`)."""

    objective: Literal["average", "worst_case"] = "average"
    include_nominal: bool = True
    sets: Annotated[list[ModelSetEntry], Field(min_length=1)] | None = None
    spread: dict[str, NonNegative] | None = None
    samples: Annotated[int, Field(ge=1, le=10_000)] | None = None
    seed: Annotated[int, Field(ge=0, lt=2**63)] | None = None


class DesignSpec(Spec):
    """LQ weights and strategies of the coordinated tracker (SI units; Q per vehicle: states then integrals)."""

    strategies: StrategiesSpec = Field(default_factory=lambda: list(STRATEGY_NAMES))
    Q: Weight
    R: Weight
    X0: X0Spec = "identity"
    sample_period: Positive | None = Field(None, description="null: continuous design; 1/control_rate: discrete")
    mask: MaskName = "block_diagonal"
    time_limit: Positive = Field(600.0, description="s, bound on a decentralized optimisation")
    models: ModelsSpec | None = Field(None, description="robust design over several plant models")
    start: Literal["serial", "lmi"] = Field("serial", description="start gain of the decentralized optimisation: "
                                            "the serial gain, or a certified LMI gain (needs helilab[lmi])")

    @field_validator("strategies")
    @classmethod
    def _unique(cls, v):
        if isinstance(v, list) and len(set(v)) != len(v):
            raise ValueError("each strategy at most once")
        if isinstance(v, dict) and not v:
            raise ValueError("must not be empty")
        return v


class StepSpec(Spec):
    time: NonNegative = Field(description="s")
    magnitude: float = Field(description="display units")


class SineSpec(Spec):
    amplitude: float
    frequency: Positive = Field(description="Hz")
    phase: float = Field(0.0, description="deg")
    offset: float = 0.0
    start: NonNegative = 0.0
    stop: NonNegative | None = None


class WaypointsSpec(Spec):
    points: Annotated[list[Annotated[list[float], Field(min_length=2, max_length=2)]], Field(min_length=1)] | None = None
    csv: str | None = None
    smoothing: NonNegative = Field(0.0, description="s, standard deviation of the Gaussian smoothing")

    @field_validator("smoothing")
    @classmethod
    def _one_source(cls, v, info: ValidationInfo):
        if (info.data.get("points") is None) == (info.data.get("csv") is None):
            raise ValueError("waypoints need exactly one of points and csv")
        return v


#: reference segment kinds: key -> model (a segment is a mapping with exactly one of these keys);
#: the excitation signals of identification flights come from :mod:`fleet.excitation`
SEGMENTS: dict[str, type[Spec]] = {"step": StepSpec, "sine": SineSpec, "waypoints": WaypointsSpec,
                                   **EXCITATION_SEGMENTS}


def _segment_union():
    """One model per segment kind ({step: {...}}), chosen by the segment's key."""
    members = [Annotated[create_model(f"{kind.title()}Segment", __base__=Spec, **{kind: (model, ...)}),
                         Tag(f"segment:{kind}")] for kind, model in SEGMENTS.items()]

    def tag(value: Any) -> str | None:
        if isinstance(value, dict) and len(value) == 1 and next(iter(value)) in SEGMENTS:
            return f"segment:{next(iter(value))}"
        return None

    return Annotated[Union[tuple(members)], Discriminator(
        tag, custom_error_type="segment",
        custom_error_message=f"a reference segment is a mapping with one key: {', '.join(SEGMENTS)}")]


Segment = _segment_union()


class RunSpec(Spec):
    """Timing of a run: the controller at ``control_rate`` (ZOH), RK4 at ``integration_step``."""

    control_rate: Annotated[float, Field(gt=0, le=MAX_RATE)] = Field(1000.0, description="Hz")
    duration: Positive = Field(description="s")
    integration_step: Positive | None = Field(None, description="s; must divide the control period; null = the period")
    divergence_limit: Positive = Field(1000.0, description="abort when |x - x0| exceeds this (SI units)")

    @field_validator("duration")
    @classmethod
    def _at_least_one_period(cls, v, info: ValidationInfo):
        rate = info.data.get("control_rate")
        if rate and v < 1.0 / rate:
            raise ValueError(f"must be at least one control period ({1.0 / rate:g} s), got {v:g}")
        return v

    @field_validator("integration_step")
    @classmethod
    def _divides_period(cls, v, info: ValidationInfo):
        rate = info.data.get("control_rate")
        if v is None or not rate:
            return None if not rate else 1.0 / rate
        Ts = 1.0 / rate
        sub = Ts / v
        if sub > MAX_SUBSTEPS:
            raise ValueError(f"at most {MAX_SUBSTEPS} RK4 steps per control period ({Ts / MAX_SUBSTEPS:g} s), got {v:g}")
        if abs(sub - round(sub)) > 1e-9 or round(sub) < 1:
            raise ValueError(f"must divide the control period {Ts:g} s, got {v:g}")
        return Ts / round(sub)

    @property
    def period(self) -> float:
        """Control period, s."""
        return 1.0 / self.control_rate

    @property
    def substeps(self) -> int:
        """RK4 steps per control period."""
        return int(round(self.period / self.integration_step))

    @property
    def ticks(self) -> int:
        """Control ticks of the run, tick 0 at t = 0 and the last at t = duration."""
        return int(round(self.duration * self.control_rate)) + 1


class HostTuningSpec(Spec):
    """Real-time host settings of a realtime bus run's processes (fleet.bus.hosttuning); a key left
    out keeps what ``host_tuning: true`` means."""

    wake_latency: bool | None = Field(None, description="hold a 0 us PM QoS CPU wake-up latency request")
    fifo: bool | Annotated[int, Field(ge=0, le=99)] | None = Field(
        None, description="SCHED_FIFO priority of every thread (true: 20, 0 or false: off)")
    mlockall: bool | None = Field(None, description="mlockall(MCL_CURRENT | MCL_FUTURE)")
    affinity: Literal["off", "auto"] | Annotated[list[Annotated[int, Field(ge=0)]], Field(min_length=1)] | None = Field(
        None, description="pin each process to one CPU (auto) or to these CPUs")


HostTuningName = Literal["wake_latency", "fifo", "mlockall", "affinity"]


def _known_backend(name: str) -> str:
    """A backend of the registry (:mod:`fleet.backend`), read when the file is validated."""
    from ..backend import backend_names

    if name not in backend_names():
        raise ValueError(f"unknown backend {name!r}; known: {', '.join(sorted(backend_names()))}")
    return name


class BackendSpec(Spec):
    """Where the run flies: ``sim`` (in process), ``bus`` (Zenoh; see docs/bus.md) or a registered
    backend (:mod:`fleet.backend`); the other keys are the bus's."""

    type: Annotated[str, AfterValidator(_known_backend)] = Field(
        "sim", description="a registered backend: sim, bus or one a package adds (entry points helilab.backends)")
    mode: Literal["lockstep", "realtime"] = "lockstep"
    connect: list[str] = Field(default_factory=list, description="routers to join; empty: host one on loopback")
    remote_rigs: list[Name] = Field(default_factory=list, description="rigs that join from elsewhere")
    remote_agents: list[Name] = Field(default_factory=list, description="controllers that join from elsewhere")
    rig_timeout: Annotated[float, Field(gt=0, le=3600)] = Field(30.0, description="s to wait for the remote rigs")
    security: str | None = Field(None, description="lab security file, relative to the experiment")
    safety: SafetyOverrides | None = Field(None, description="safety section of the simulated rigs started here")
    host_tuning: bool | list[HostTuningName] | HostTuningSpec = Field(
        True, description="realtime: host settings (true: the measured defaults, false: none, a list of "
        "settings, or a mapping); see docs/bus.md, 'Real-time host settings'")
    lowlatency: bool = Field(True, description="zenoh's lowlatency transport where both ends ask")
    recorder_sync: Annotated[float, Field(gt=0, le=10)] = Field(
        0.1, description="s between the recorder's fsyncs of DIR/bus/truth.chunks: the most a crash can lose")
    layout: Literal["hosts", "per-vehicle"] = Field(
        "hosts", description="processes fleet run starts: one rig host and one controller host for every vehicle it "
        "simulates (hosts), or one rig and one agent process per vehicle (per-vehicle)")
    direct: bool = Field(
        True, description="hosts layout on fleet run's own loopback router without a security file: the rig host and "
        "the controller host link directly as zenoh peers (states and commands skip the router hop; the recorder "
        "still gets its samples through the router)")

    @field_validator("remote_rigs", "remote_agents")
    @classmethod
    def _unique(cls, v):
        if len(set(v)) != len(v):
            raise ValueError("each vehicle at most once")
        return v


def _backend(value: Any) -> Any:
    return {"type": value} if isinstance(value, str) else value


class OutputsSpec(Spec):
    figures: bool = True
    log_every: Annotated[int, Field(ge=1, le=10**9)] = Field(1, description="log every k-th control tick")
    log_compression: Literal["none", "zlib", "zstd"] = Field(
        "none", description="log.npz members: none (stored, written at disk speed), zlib (deflated, as "
        "numpy.savez_compressed) or zstd (fleet's readers only); numpy.load reads none and zlib")


class ExperimentFile(Spec):
    """An experiment file (see docs/experiment-files.md for a complete example)."""

    name: Name
    description: str = ""
    fleet: Annotated[list[VehicleEntry], Field(min_length=1, max_length=MAX_VEHICLES)]
    initial: Literal["trim", "rest"] = Field(
        "trim", description="fleet-wide start: at trim (plus each vehicle's initial deviation), or rest: every "
        "vehicle without an initial of its own takes off from rest first")
    topology: TopologySpec = "serial"
    design: DesignSpec | None = None
    reference: Annotated[dict[str, list[Segment]], Field(min_length=1)]
    plant: FleetPlantSpec = Field(default_factory=FleetPlantSpec)
    run: RunSpec
    backend: Annotated[BackendSpec, BeforeValidator(_backend)] = Field(default_factory=BackendSpec)
    provenance: dict[str, Any] | None = None
    outputs: OutputsSpec = Field(default_factory=OutputsSpec)
