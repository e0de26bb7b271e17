"""A rig's resolved safety settings: the vehicle type's defaults with a rig configuration's ``safety``
section merged onto them key by key, checked against the vehicle (:class:`SafetyConfig`).

Used by the rigs' safety supervisor (:mod:`fleet.bus.safety`) and, before anything runs, by the
experiment loader for ``backend.safety``. Values are in display units (deg, deg/s, m, the inputs'
own units), absolute.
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
        return cfg

    def descent_bound(self, vtype) -> float:
        """Longest descent (s): the ramp from the far end of the first output's envelope (or
        from 0 without one) to ``landing`` at ``descent_rate``, plus ``settle``."""
        first = vtype.outputs[0].name
        ends = self.envelope.get(first, [0.0, 0.0])
        return max(abs(e - self.landing) for e in ends) / self.descent_rate + self.settle

    def periods(self, Ts: float) -> int:
        """The watchdog in control periods of length Ts."""
        return self.watchdog_periods or max(1, math.ceil(self.watchdog_time / Ts - 1e-9))
