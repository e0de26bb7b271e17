"""A rig's configuration: its ``safety`` section and its hardware (Quanser HIL board) settings.

The same file is given to ``fleet rig --rig-config FILE``; the ``safety`` section may also appear
as ``backend.safety`` of an experiment (for the simulated rigs ``fleet run`` starts). Safety values
are in display units (deg, deg/s, m, the inputs' own units), absolute, and are merged key by key
onto the vehicle type's defaults (:func:`fleet.bus.safety.SafetyConfig.for_vehicle`): an envelope
that names only ``elevation`` keeps the default limits of every other state.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, field_validator, model_validator

from .base import NonNegative, Positive, Spec

Interval = Annotated[list[float], Field(min_length=2, max_length=2)]


def _ordered(intervals: dict[str, list[float]] | None) -> dict[str, list[float]] | None:
    for name, (lo, hi) in (intervals or {}).items():
        if not lo < hi:
            raise ValueError(f"{name}: the lower limit must be below the upper one, got [{lo:g}, {hi:g}]")
    return intervals


class SafetyOverrides(Spec):
    """What a rig configuration may change of its vehicle type's safety defaults (all optional)."""

    watchdog_time: Annotated[float, Field(gt=0, le=60)] | None = Field(None, description="s without a fresh command")
    watchdog_periods: Annotated[int, Field(ge=1, le=10**6)] | None = Field(None, description="or: control periods")
    lockstep_timeout: Annotated[float, Field(gt=0, le=3600)] | None = Field(None, description="s (lockstep runs)")
    envelope: dict[str, Interval] | None = Field(None, description="state limits, display units, per state")
    inputs: dict[str, Interval] | None = Field(None, description="commanded-input limits, per input")
    landing: float | None = Field(None, description="where the descent takes the first output, display units")
    descent_rate: Annotated[float, Field(gt=0, le=1e3)] | None = Field(None, description="display units per s")
    off_inputs: list[float] | None = Field(None, description="inputs with the motors off")
    descent_weights: list | None = Field(None, description="[Q, R] of the descent regulator")
    settle: Annotated[float, Field(gt=0, le=600)] | None = Field(None, description="s after the ramp, at most")
    startup_grace: Annotated[float, Field(gt=0, le=600)] | None = Field(None, description="s to the first command")
    rest: float | None = Field(None, description="resting value of the first output (display units, absolute)")
    rest_tolerance: Annotated[float, Field(gt=0, le=1e3)] | None = Field(
        None, description="|first output - rest| allowed at arming (drivers with absolute angles)")
    rest_rate: Annotated[float, Field(gt=0, le=1e3)] | None = Field(
        None, description="|rate| allowed at arming and once airborne, display units")
    rest_window: Annotated[float, Field(gt=0, le=10)] | None = Field(None, description="s of readings checked at arming")
    ascent_rate: Annotated[float, Field(gt=0, le=1e3)] | None = Field(
        None, description="display units per s of the take-off ramp (default: descent_rate)")
    airborne_tolerance: Annotated[float, Field(gt=0, le=1e3)] | None = Field(
        None, description="|first output - trim| that counts as airborne")
    hold_timeout: Annotated[float, Field(gt=0, le=3600)] | None = Field(
        None, description="s an airborne rig hovers waiting for START before it lands")

    _check_envelope = field_validator("envelope", "inputs")(classmethod(lambda cls, v: _ordered(v)))


Channels = Annotated[list[Annotated[int, Field(ge=0)]], Field(min_length=1, max_length=16)]
PerChannel = Annotated[list[float], Field(min_length=1, max_length=16)]


class QuanserSpec(Spec):
    """A vehicle on a Quanser HIL board.

    ``encoder_channels`` in the order of the vehicle type's angle states (``tandem3dof``: elevation,
    pitch, travel; one per angle state), ``counts_per_rev``, ``encoder_sign`` and ``encoder_offset``
    (rad, the angle that zero counts read; the counters are set at arm time so that the helicopter
    resting on the table reads the rig's ``safety.rest``) per encoder channel, ``analog_channels`` in the order of the inputs (``tandem3dof``: front, back motor),
    ``amplifier_gain`` (input units per DAC volt), ``dac_limits`` (V at the DAC), ``rate_filter``
    (time constant of the first-order filter on the finite-difference rates, s; 0 = raw differences).
    """

    board_type: str
    board_id: str = "0"
    encoder_channels: Channels
    counts_per_rev: Annotated[list[Positive], Field(min_length=1, max_length=16)]
    encoder_sign: Annotated[list[Literal[-1, 1]], Field(min_length=1, max_length=16)] | None = None
    encoder_offset: PerChannel | None = None
    analog_channels: Channels
    amplifier_gain: Positive
    dac_limits: Interval = [-5.0, 5.0]
    rate_filter: NonNegative = 0.0
    clock: int = Field(0, description="the board clock that paces the encoder reads (Quanser Clock: 0 = "
                       "HARDWARE_CLOCK_0, negative = system clocks)")
    task_buffer: Annotated[float, Field(gt=0, le=10)] = Field(
        0.05, description="s of samples the board buffers; a rig further behind restarts its task (buffer overflow)")
    watchdog: Annotated[float, Field(gt=0, le=10)] = Field(
        0.1, description="s: the board's own watchdog drops the amplifiers to 0 V when the rig stops reloading it")

    @model_validator(mode="after")
    def _per_channel(self):
        n = len(self.encoder_channels)
        self.encoder_sign = self.encoder_sign or [1] * n
        self.encoder_offset = self.encoder_offset or [0.0] * n
        for key in ("counts_per_rev", "encoder_sign", "encoder_offset"):
            if len(getattr(self, key)) != n:
                raise ValueError(f"{key}: one value per encoder channel ({n}), got {len(getattr(self, key))}")
        return self

    @field_validator("board_id", mode="before")
    @classmethod
    def _text(cls, v):
        return str(v) if isinstance(v, int) and not isinstance(v, bool) else v

    @field_validator("dac_limits")
    @classmethod
    def _check_dac(cls, v):
        if not v[0] < v[1]:
            raise ValueError(f"the lower limit must be below the upper one, got [{v[0]:g}, {v[1]:g}]")
        return v


class RigConfigFile(Spec):
    """The file of ``fleet rig --rig-config``: a ``safety`` section and, for real drivers, the hardware."""

    safety: SafetyOverrides | None = None
    board_type: str | None = None
    board_id: str | int | None = None
    encoder_channels: list | None = None
    counts_per_rev: list | None = None
    encoder_sign: list | None = None
    encoder_offset: list | None = None
    analog_channels: list | None = None
    amplifier_gain: float | None = None
    dac_limits: list | None = None
    rate_filter: float | None = None
    clock: int | None = None
    task_buffer: float | None = None
    watchdog: float | None = None

    def hardware(self) -> dict:
        """The hardware keys given (validated as :class:`QuanserSpec` by the driver that needs them)."""
        return self.model_dump(exclude={"safety"}, exclude_none=True)
