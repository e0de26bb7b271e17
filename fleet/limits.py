"""One limits chain: every limit on a vehicle's inputs, checked against the others when an experiment or
a rig configuration loads, and the narrowest that applies given to the controller's anti-windup.

The links (per input, in the input's own units, e.g. motor volts):

========== =========================================================================================
vehicle    the parameter set's actuator limits (``fleet[i].params``: V_min/V_max, ...): what the
           actuators deliver; the truth plant saturates there (``plant.saturation: true``)
controller the design model's (``fleet[i].design_params``): where the controller believes it saturates
envelope   the rig's commanded-input envelope (``safety.inputs``; an input it does not name: the
           vehicle's limits): a command beyond it faults the rig
hardware   the DAC range times the amplifier gain (rig configuration ``dac_limits`` x ``amplifier_gain``):
           what the board and amplifier can put on the motors
========== =========================================================================================

Contradictions, refused naming both sides (file and YAML path):

* a link that leaves no input that hovers: it misses the trim input of the truth plant (or of the
  design model);
* a vehicle whose limits reach beyond the hardware's (the parameter set would simulate another rig);
* motors-off inputs (``safety.off_inputs``) outside the vehicle's or the hardware's limits;
* a controller that may command what the rig's own envelope or hardware does not take (the rig would
  fault on a legal command, or the DAC clip it while the integrators wind up).

The controller clamps its commands, and freezes the integrators of a vehicle it clamped, at the
narrowest of the controller, vehicle (when the truth saturates) and envelope links
(:func:`controller_limits`): the integrators never wind up against a limit narrower than its own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config.errors import ConfigError
from .vehicle_truth import vehicle_truth


class LimitsError(ConfigError):
    """Two limits of the chain contradict each other; the message names both (file and YAML path)."""


@dataclass(frozen=True)
class Link:
    """One limit of the chain for every input of a vehicle: ``what`` it is, ``where`` it is set."""

    what: str
    where: list[str]  # per input: file and YAML path
    lo: np.ndarray
    hi: np.ndarray

    def interval(self, j: int) -> str:
        return f"[{self.lo[j]:g}, {self.hi[j]:g}]"

    def side(self, j: int, unit: str) -> str:
        return f"{self.what} {self.interval(j)} {unit} ({self.where[j]})"


def vehicle_link(vtype, params: dict[str, float], where: str, sep: str = ".") -> Link:
    """The actuator limits of parameter set ``params`` (set at ``where``, its limit parameters after ``sep``)."""
    truth = vehicle_truth(vtype, params, f"{vtype.name}[0]")
    lo, hi = truth.lo.copy(), truth.hi.copy()
    names = _limit_names(vtype, params)
    return Link("the vehicle's actuator limits", [f"{where}{sep}{n}" for n in names], lo, hi)


def controller_link(vtype, design_params: dict[str, float], where: str) -> Link:
    """The limits the controller believes in: those of its design model's parameters."""
    link = vehicle_link(vtype, design_params, where)
    return Link("the controller's limits", link.where, link.lo, link.hi)


def envelope_link(vtype, cfg, params: dict[str, float], where: str, params_where: str, sep: str = ".") -> Link:
    """The commanded-input envelope of safety settings ``cfg`` (``where``: its section; an input it does not
    name is limited by the parameter set's limits, at ``params_where``)."""
    lo, hi = cfg.input_envelope(vtype, params)
    names = _limit_names(vtype, params)
    places = [f"{where}.inputs.{s.name}" if s.name in cfg.inputs else f"{params_where}{sep}{names[j]} (the "
              "envelope's default)" for j, s in enumerate(vtype.inputs)]
    return Link("the rig's input envelope", places, np.array(lo), np.array(hi))


def hardware_link(vtype, dac_limits, amplifier_gain: float, where: str) -> Link:
    """What a board's DAC range (V) times the amplifier's gain puts on every input (``where``: the rig file)."""
    lo, hi = sorted((dac_limits[0] * amplifier_gain, dac_limits[1] * amplifier_gain))
    return Link(f"the DAC range {list(dac_limits)} V x amplifier gain {amplifier_gain:g}",
                [f"{where}: dac_limits x amplifier_gain"] * vtype.m, np.full(vtype.m, lo), np.full(vtype.m, hi))


def _limit_names(vtype, params: dict[str, float]) -> list[str]:
    """The parameters that set each input's limits: ``<input>_min/<input>_max``, else every ``*_min/*_max``
    (tandem3dof: one ``V_min/V_max`` for both motors)."""
    shared = "/".join([k for k in params if k.endswith("_min")] + [k for k in params if k.endswith("_max")])
    return [f"{s.name}_min/{s.name}_max" if f"{s.name}_min" in params else shared or "input limits"
            for s in vtype.inputs]


def controller_limits(links: list[Link]) -> tuple[np.ndarray, np.ndarray]:
    """The narrowest of ``links`` per input (the controller's clamp and anti-windup)."""
    lo = np.max([link.lo for link in links], axis=0)
    hi = np.min([link.hi for link in links], axis=0)
    return lo, hi


def check_hover(vtype, links: list[Link], hovers: list[tuple[np.ndarray, str]]) -> None:
    """Every link contains the hover inputs ``hovers`` ((u0, whose)): otherwise the vehicle cannot hover
    within it. (Links that each contain a point also share it, so no pair needs a check of its own.)"""
    for j, sig in enumerate(vtype.inputs):
        for u0, whose in hovers:
            for link in links:
                if not link.lo[j] <= u0[j] <= link.hi[j]:
                    raise LimitsError(f"{sig.name}: {link.side(j, sig.unit)} does not contain the hover input "
                                      f"{u0[j]:.4g} {sig.unit} of {whose}: the vehicle cannot hover within it")


def check_within(vtype, inner: Link, outer: Link, consequence: str) -> None:
    """``inner`` must lie within ``outer`` for every input."""
    for j, sig in enumerate(vtype.inputs):
        if inner.lo[j] < outer.lo[j] - 1e-12 or inner.hi[j] > outer.hi[j] + 1e-12:
            raise LimitsError(f"{sig.name}: {inner.side(j, sig.unit)} reaches beyond {outer.side(j, sig.unit)}: "
                              f"{consequence}")


def check_off_inputs(vtype, off: list[float], where: str, links: list[Link]) -> None:
    """The motors-off inputs lie within every link of ``links``."""
    for j, sig in enumerate(vtype.inputs):
        for link in links:
            if not link.lo[j] <= off[j] <= link.hi[j]:
                raise LimitsError(f"{sig.name}: the motors-off input {off[j]:g} {sig.unit} ({where}) is outside "
                                  f"{link.side(j, sig.unit)}")


def experiment_links(exp_path, i: int, vehicle, has_design: bool, safety_cfg, safety_given: bool) -> list[Link]:
    """The links an experiment knows for vehicle ``i``: vehicle (when its truth saturates), controller and,
    with ``backend.safety`` (``safety_given``), the envelope of the rigs ``fleet run`` starts."""
    vt = vehicle.vtype
    params_where = f"{exp_path}: fleet[{i}].params"
    links = []
    if vehicle.plant.saturation:
        links.append(vehicle_link(vt, vehicle.params, params_where))
    links.append(controller_link(vt, vehicle.design_params,
                                 f"{exp_path}: fleet[{i}].design_params" if has_design else params_where))
    if safety_given:
        links.append(envelope_link(vt, safety_cfg, vehicle.params, f"{exp_path}: backend.safety", params_where))
    return links


def hover_inputs(vtype, params: dict[str, float]) -> np.ndarray:
    """The trim (hover) input of ``vtype`` with ``params``."""
    return vehicle_truth(vtype, params, f"{vtype.name}[0]").u0.copy()


def safety_of(exp, vtype):
    """The safety settings the experiment's rigs fly with (the type's defaults with ``backend.safety``)."""
    from .config.safety import SafetyConfig

    return SafetyConfig.resolve(vtype, exp.backend.safety, f"{exp.path}: backend.safety")


def input_limits(exp) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi), each (m_total,): every vehicle's controller clamp, the narrowest link its experiment knows."""
    lo, hi = [], []
    given = exp.backend.safety is not None
    for i, v in enumerate(exp.vehicles):
        cfg = safety_of(exp, v.vtype) if given else None
        l, h = controller_limits(experiment_links(exp.path, i, v, True, cfg, given))
        lo.append(l)
        hi.append(h)
    return np.concatenate(lo).astype(float), np.concatenate(hi).astype(float)


def check_experiment(exp, has_design: list[bool]) -> None:
    """The chain of every vehicle of ``exp`` (see the module text); :class:`LimitsError` names both sides."""
    given, bus = exp.backend.safety is not None, exp.backend.type == "bus"
    for i, v in enumerate(exp.vehicles):
        vt = v.vtype
        cfg = safety_of(exp, vt) if given or bus else None  # the type's defaults are only read for a bus run
        links = experiment_links(exp.path, i, v, has_design[i], cfg, given)
        truth = f"{exp.path}: fleet[{i}].params"
        hovers = [(hover_inputs(vt, v.params), truth)]
        if has_design[i]:
            hovers.append((hover_inputs(vt, v.design_params), f"{exp.path}: fleet[{i}].design_params"))
        try:
            check_hover(vt, links, hovers)
            if bus:  # the rigs fleet run starts switch their motors off at these inputs
                off = f"{exp.path}: backend.safety.off_inputs" if given and exp.backend.safety.off_inputs is not None \
                    else f"the {vt.name} safety defaults: off_inputs"
                check_off_inputs(vt, cfg.off_inputs, off, [vehicle_link(vt, v.params, truth)])
        except LimitsError as exc:
            raise LimitsError(f"fleet[{i}] ({v.id}): {exc}") from None


def rig_hardware(vtype, rig_config) -> Link | None:
    """The hardware link of a rig configuration that gives an ``amplifier_gain`` (``dac_limits`` default as
    :class:`fleet.config.rig.QuanserSpec`'s), else None."""
    from .config import load
    from .config.rig import QuanserSpec, RigConfigFile

    if rig_config is None:
        return None
    rig, _ = load(RigConfigFile, rig_config, "rig configuration")
    if rig.amplifier_gain is None:
        return None
    dac = rig.dac_limits if rig.dac_limits is not None else QuanserSpec.model_fields["dac_limits"].default
    return hardware_link(vtype, dac, rig.amplifier_gain, str(rig_config))


def check_rig(vtype, params: dict[str, float], cfg, rig_config, hardware: Link | None, exp=None,
              index: int | None = None) -> None:
    """A rig's chain when it arms: its parameters (``params``, the rig's ``--params``) and safety settings
    ``cfg`` (from ``rig_config``, or the type's defaults) against its ``hardware`` link (None for a
    simulated plant), and the experiment's controller clamp for vehicle ``index`` against both."""
    rig_where = f"{rig_config}: safety" if rig_config else f"the {vtype.name} safety defaults"
    mine = "the rig's parameters (--params)"
    vehicle = vehicle_link(vtype, params, mine, sep=": ")
    envelope = envelope_link(vtype, cfg, params, rig_where, mine, sep=": ")
    outer = [envelope] + ([hardware] if hardware is not None else [])
    if hardware is not None:
        check_within(vtype, vehicle, hardware, "the parameter set promises voltages the board and amplifier "
                     "cannot deliver (its simulation would be another rig)")
    check_off_inputs(vtype, cfg.off_inputs, f"{rig_where}.off_inputs", [vehicle] + outer[1:])
    check_hover(vtype, [vehicle, *outer], [(hover_inputs(vtype, params), mine)])
    if exp is not None:
        v = exp.vehicles[index]
        given = exp.backend.safety is not None
        has_design = isinstance(exp.document.get("fleet"), list) and index < len(exp.document["fleet"]) \
            and isinstance(exp.document["fleet"][index], dict) and "design_params" in exp.document["fleet"][index]
        links = experiment_links(exp.path, index, v, has_design, safety_of(exp, vtype) if given else None, given)
        lo, hi = controller_limits(links)
        which = [(links[int(np.argmax([ln.lo[j] for ln in links]))], links[int(np.argmin([ln.hi[j] for ln in links]))])
                 for j in range(vtype.m)]
        for link in outer:
            for j, sig in enumerate(vtype.inputs):
                for bound, source in ((lo[j], which[j][0]), (hi[j], which[j][1])):
                    if not link.lo[j] - 1e-12 <= bound <= link.hi[j] + 1e-12:
                        raise LimitsError(
                            f"{sig.name}: the experiment's controller may command {bound:g} {sig.unit} "
                            f"({source.what}, {source.where[j]}), outside {link.side(j, sig.unit)}: narrow "
                            f"{source.where[j].split(': ')[-1]} or backend.safety.inputs to fly this rig")
