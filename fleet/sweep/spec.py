"""Sweep files: what varies in a sweep, validated with pydantic (errors name file and YAML path).

Example (``experiments/sweeps/liu2006_heavier_rigs.yaml``)::

    mode: random            # grid: the cartesian product of every parameter's values
    samples: 200            # random only: number of scenarios
    seed: 0                 # random only: numpy seed of the draws
    strategies: [serial, decentralized, centralized]   # default: the experiment's
    parameters:
      heli2_mass:                     # column name in the result table
        target: params.m_h            # truth-plant parameter (the design model stays as it is)
        vehicles: [heli2]             # default: every vehicle (one fleet-wide value)
        distribution: normal          # uniform (low, high) | normal (mean, std) | log_uniform (low, high)
        mean: 1.0
        std: 0.05
        relative: true                # value multiplies the experiment's own value
      delay:
        target: plant.delay           # s; fleet-wide
        values: [0.0, 0.005, 0.01]    # grid: these values; random: a uniform choice among them

Targets: ``params.NAME`` (truth plant), ``design_params.NAME`` (design model),
``plant.KEY`` with KEY one of delay, motor_lag, seed, encoder_counts, input_resolution,
``friction.static|coulomb|viscous`` or ``noise.STATE`` (per vehicle where the experiment allows
it; ``seed`` and ``delay`` are fleet-wide), or any numeric entry of the experiment document by
its YAML path, e.g. ``reference.elevation[0].step.magnitude``, ``design.Q[2]``, ``design.R[0]``.
Grid values come from ``values`` or from ``low``, ``high``, ``steps`` (``log: true`` for
geometric spacing).

Bounds (refused when the file is read, before a scenario is drawn or allocated; see
``docs/input-limits.md``): the file is read by the bounded YAML reader of every configuration
file (:mod:`fleet.config.yamlfile`: size, alias expansion, nesting), a sweep has at most
:data:`MAX_SCENARIOS` scenarios (a grid: the product of its parameters' value counts) and
:data:`MAX_PARAMETERS` parameters, a parameter at most :data:`MAX_VALUES` values or steps.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ..config import ConfigError, read_yaml, yaml_path
from ..config.errors import first_error, unknown_key_hint

#: plant options a sweep can set (SI units as in experiment files)
PLANT_KEYS = ("delay", "motor_lag", "seed", "encoder_counts", "input_resolution")
FLEET_WIDE_PLANT_KEYS = ("delay", "seed")
FRICTION_KEYS = ("static", "coulomb", "viscous")
#: scenarios of one sweep (each is validated as an experiment and run once per strategy)
MAX_SCENARIOS = 100_000
#: values (or grid steps) of one parameter
MAX_VALUES = 10_000
#: swept parameters of one sweep file
MAX_PARAMETERS = 100


class SweepError(ConfigError):
    """A sweep file that cannot be run; the message starts with file and YAML path."""


class Parameter(BaseModel):
    """One swept quantity; see the module docstring."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    target: str = Field(min_length=1, max_length=200)
    vehicles: list[str] | None = Field(default=None, min_length=1, max_length=1000)
    values: list[float] | None = Field(default=None, min_length=1, max_length=MAX_VALUES)
    low: float | None = None
    high: float | None = None
    steps: int | None = Field(default=None, ge=1, le=MAX_VALUES)
    log: bool = False
    distribution: Literal["uniform", "normal", "log_uniform"] | None = None
    mean: float | None = None
    std: float | None = Field(default=None, gt=0)
    relative: bool = False

    @model_validator(mode="after")
    def _consistent(self) -> Parameter:
        if self.low is not None and self.high is not None and not self.low < self.high:
            raise ValueError(f"empty range: low ({self.low:g}) must be below high ({self.high:g})")
        if (self.log or self.distribution == "log_uniform") and self.low is not None and self.low <= 0:
            raise ValueError("a logarithmic range needs low > 0")
        if self.distribution == "normal" and (self.mean is None or self.std is None):
            raise ValueError("distribution normal needs mean and std")
        if self.distribution in ("uniform", "log_uniform") and (self.low is None or self.high is None):
            raise ValueError(f"distribution {self.distribution} needs low and high")
        if self.distribution and self.values:
            raise ValueError("give either values or a distribution, not both")
        return self

    @property
    def count(self) -> int:
        """Values of a grid sweep (0: the parameter has none), known without computing them."""
        return len(self.values) if self.values is not None else self.steps or 0

    def grid(self) -> list[float]:
        """The values of a grid sweep."""
        if self.values is not None:
            return list(self.values)
        if self.low is None or self.high is None or self.steps is None:
            raise ValueError("a grid sweep needs values, or low, high and steps")
        space = np.geomspace if self.log else np.linspace
        return [float(v) for v in space(self.low, self.high, self.steps)]


class SweepSpec(BaseModel):
    """A whole sweep file."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    mode: Literal["grid", "random"] = "grid"
    samples: int | None = Field(default=None, ge=1, le=MAX_SCENARIOS)
    seed: int = Field(default=0, ge=0, lt=2**63)
    strategies: list[Literal["serial", "decentralized", "centralized"]] | None = Field(default=None, min_length=1,
                                                                                       max_length=3)
    parameters: dict[str, Parameter] = Field(min_length=1, max_length=MAX_PARAMETERS)

    @model_validator(mode="after")
    def _mode(self) -> SweepSpec:
        if self.mode == "random" and self.samples is None:
            raise ValueError("mode random needs samples (the number of scenarios)")
        if self.mode == "grid" and self.samples is not None:
            raise ValueError("samples is for mode random; a grid has one scenario per combination")
        return self

    @property
    def scenarios(self) -> int:
        """Number of scenarios (a grid: the product of the value counts), computed without drawing them."""
        return self.samples if self.mode == "random" else math.prod(p.count for p in self.parameters.values())


def _message(err: dict) -> str:
    if err["type"] == "extra_forbidden":
        return "unknown key"
    text = err["msg"].removeprefix("Value error, ")
    if err["type"].startswith(("less_than", "greater_than")):
        text += f", got {err['input']!r}"
    return text


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a sweep file; raises :class:`SweepError` naming file and YAML path."""
    path = Path(path)
    try:
        doc = read_yaml(path, "sweep file")
    except ConfigError as exc:
        raise SweepError(str(exc)) from None
    if not isinstance(doc, dict):
        raise SweepError(f"{path}: (top level): expected a mapping with 'parameters' (see README, 'Sweeps')")
    try:
        spec = SweepSpec.model_validate(doc)
    except ValidationError as exc:
        err = first_error(exc)
        loc = [part for part in err["loc"] if part not in ("function-after",)]
        raise SweepError(f"{path}: {yaml_path(loc)}: {_message(err)}{unknown_key_hint(err, SweepSpec)}") from None
    if spec.mode == "grid":
        for name, par in spec.parameters.items():
            try:
                par.grid()  # at most MAX_VALUES values each
            except ValueError as exc:
                raise SweepError(f"{path}: parameters.{name}: {exc}") from None
        if spec.scenarios > MAX_SCENARIOS:
            sizes = " x ".join(f"{p.count:,}" for p in spec.parameters.values())
            raise SweepError(f"{path}: parameters: this grid would have {spec.scenarios:,} scenarios ({sizes}); "
                             f"the limit is {MAX_SCENARIOS:,}: fewer values or steps, or mode random with samples")
    else:
        for name, par in spec.parameters.items():
            if par.distribution is None and par.values is None:
                raise SweepError(f"{path}: parameters.{name}: a random sweep needs a distribution or values")
    return spec

