"""A rig's resolved safety settings: the vehicle type's defaults with a rig configuration's ``safety``
section merged onto them key by key, checked against the vehicle (:class:`SafetyConfig`).

Used by the rigs' safety supervisor (:mod:`fleet.bus.safety`), by the take-off from rest of rigs and
of the in-process simulator (:mod:`fleet.ramp`) and, before anything runs, by the experiment loader
for ``backend.safety``. Values are in display units (deg, deg/s, m, the inputs' own units), absolute.

An input the ``inputs`` section does not name is limited to the actuator limits of the vehicle's
parameter set (:meth:`SafetyConfig.input_envelope`): the commanded-input envelope of a rig is never
wider or narrower than its own actuators unless the rig configuration says so.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from . import ConfigError

if TYPE_CHECKING:
    from .rig import SafetyOverrides


class SafetyConfigError(ConfigError):
    """A rig configuration's safety section that cannot be used; names file and key."""


@dataclass
class SafetyConfig:
    watchdog_time: float = 0.25  # s without a fresh command (realtime), unless watchdog_periods is set
    watchdog_periods: int | None = None
    lockstep_timeout: float = 5.0
    envelope: dict[str, list[float]] = field(default_factory=dict)
    inputs: dict[str, list[float]] = field(default_factory=dict)
    landing: float = 0.0
    descent_rate: float = 1.0
    off_inputs: list[float] = field(default_factory=list)
    descent_weights: list = field(default_factory=lambda: [1.0, 1.0])
    settle: float = 2.0  # s after the ramp before the motors go off anyway
    startup_grace: float = 5.0  # s a realtime rig waits for its first command (processes starting up)
    # take-off from rest (fleet.ramp.Ascent): where the first output rests, how still it must be at arming,
    # how fast it climbs to trim and when it counts as airborne
    rest: float | None = None  # resting value of the first output (tandem3dof: elevation on the table)
    rest_tolerance: float = 3.0  # |first output - rest| at arming (drivers with absolute angles)
    rest_rate: float = 2.0  # |every rate state| at arming and once airborne, display units
    rest_window: float = 0.2  # s of readings the at-rest check looks at
    ascent_rate: float | None = None  # display units per s (default: descent_rate)
    airborne_tolerance: float = 1.0  # |first output - trim| that counts as airborne, display units
    hold_timeout: float = 30.0  # s an airborne rig hovers waiting for the experiment's START

    @classmethod
    def for_vehicle(cls, vehicle_type: str, rig_config: str | Path | None = None) -> "SafetyConfig":
        """The vehicle type's defaults with a rig configuration's ``safety`` section merged onto them."""
        import vehicles

        from . import load
        from .rig import RigConfigFile

        vtype = vehicles.get_type(vehicle_type)
        if rig_config is None:
            return cls.resolve(vtype, None, f"safety limits of {vehicle_type}")
        try:
            doc, _ = load(RigConfigFile, rig_config, "rig configuration")
        except ConfigError as exc:
            raise SafetyConfigError(str(exc)) from None
        return cls.resolve(vtype, doc.safety, f"{rig_config}: safety")

    @classmethod
    def resolve(cls, vtype, overrides: "SafetyOverrides | None", where: str) -> "SafetyConfig":
        """Merge ``overrides`` key by key onto the type's defaults (an envelope naming one state keeps the
        others' default limits) and check the result against the vehicle: known state and input names,
        one off input per input, a landing inside the first output's envelope, finite positive rates."""
        values = copy.deepcopy(dict(vtype.safety_defaults))  # the vehicle type's own (vehicles/<type>.py)
        given = overrides.model_dump(exclude_none=True) if overrides is not None else {}
        states, inputs = [s.name for s in vtype.states], [s.name for s in vtype.inputs]
        for key, known in (("envelope", states), ("inputs", inputs)):
            for name in given.get(key, {}):
                if name not in known:
                    raise SafetyConfigError(f"{where}.{key}.{name}: unknown {'state' if key == 'envelope' else 'input'} "
                                            f"of {vtype.name}; known: {', '.join(known)}")
            values[key] = {**values.get(key, {}), **given.pop(key, {})}
        values.update(given)
        cfg = cls(**values)
        if len(cfg.off_inputs) != vtype.m:
            raise SafetyConfigError(f"{where}.off_inputs: expected {vtype.m} values ({', '.join(inputs)}), "
                                    f"got {len(cfg.off_inputs)}")
        first = vtype.outputs[0].name
        if first in cfg.envelope:
            lo, hi = cfg.envelope[first]
            if not lo <= cfg.landing <= hi:
                raise SafetyConfigError(f"{where}.landing: {cfg.landing:g} is outside the {first} envelope "
                                        f"[{lo:g}, {hi:g}]")
        for name, (lo, hi) in cfg.inputs.items():
            k = inputs.index(name)
            if not lo <= cfg.off_inputs[k] <= hi:
                raise SafetyConfigError(f"{where}.off_inputs: {name} = {cfg.off_inputs[k]:g} is outside its limits "
                                        f"[{lo:g}, {hi:g}]")
        if not (math.isfinite(cfg.descent_rate) and cfg.descent_rate > 0 and math.isfinite(cfg.landing)):
            raise SafetyConfigError(f"{where}: descent_rate must be a finite number > 0 and landing finite")
        if cfg.rest is not None and first in cfg.envelope:
            lo, hi = cfg.envelope[first]
            if not lo <= cfg.rest <= hi:
                raise SafetyConfigError(f"{where}.rest: {cfg.rest:g} is outside the {first} envelope [{lo:g}, {hi:g}] "
                                        f"(the rig would fault before taking off)")
        return cfg

    @property
    def climb_rate(self) -> float:
        """The ascent's rate (display units per s): ``ascent_rate``, or the descent's."""
        return self.ascent_rate if self.ascent_rate is not None else self.descent_rate

    def input_envelope(self, vtype, params: dict[str, float]) -> tuple[list[float], list[float]]:
        """(lo, hi) per input of ``vtype``: the ``inputs`` section where it names the input, else the actuator
        limits of the parameter set ``params`` (the inputs' own units)."""
        lo, hi = (a[0].astype(float) for a in vtype.input_limits(vtype.make_params([params])))
        for j, sig in enumerate(vtype.inputs):
            if sig.name in self.inputs:
                lo[j], hi[j] = self.inputs[sig.name]
        return [float(v) for v in lo], [float(v) for v in hi]

    def descent_bound(self, vtype) -> float:
        """Longest descent (s): the ramp from the far end of the first output's envelope (or
        from 0 without one) to ``landing`` at ``descent_rate``, plus ``settle``."""
        first = vtype.outputs[0].name
        ends = self.envelope.get(first, [0.0, 0.0])
        return max(abs(e - self.landing) for e in ends) / self.descent_rate + self.settle

    def periods(self, Ts: float) -> int:
        """The watchdog in control periods of length Ts."""
        return self.watchdog_periods or max(1, math.ceil(self.watchdog_time / Ts - 1e-9))
