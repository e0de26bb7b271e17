"""Rig drivers: one interface for simulated and real helicopters (Ledin et al.: one controller,
swappable I/O). A rig process calls, per control tick: ``read_sensors`` -> (publish, wait for
the command) -> ``write_actuators`` -> ``step``.

* :class:`SimDriver` integrates the nonlinear truth plant with the very kernels the in-process
  simulator uses (:mod:`fleet.sim.kernels`), so a lockstep bus run reproduces it exactly.
* :class:`QuanserDriver` talks to a Quanser HIL board through Quanser's Python HIL API
  (``quanser.hardware.HIL``), imported only when this driver is chosen.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config.errors import UserError
from ..experiment import Experiment
from ..sim.build import build_sensing
from ..sim.dispatch import plant_kernels
from ..sim.tick import NoiseStream
from .simgroup import SimGroup, sub_fleet


class DriverError(UserError, RuntimeError):
    """A driver that cannot open or run; the text names the driver and the cause."""


class Driver(ABC):
    """Sensors and actuators of one vehicle, in the vehicle model's SI units."""

    name: str = "driver"
    simulated: bool = False  # a simulated plant must be read every tick (its delay line and noise advance)

    @abstractmethod
    def open(self) -> None:
        """Acquire the hardware (or build the simulated plant)."""

    @abstractmethod
    def read_sensors(self) -> np.ndarray:
        """Measured state y of the vehicle (shape (n,), SI units, absolute)."""

    @abstractmethod
    def write_actuators(self, u: np.ndarray) -> None:
        """Apply input u (shape (m,), the vehicle's input units) until the next write."""

    def step(self) -> None:
        """Let one control period pass: simulated drivers integrate; hardware needs nothing."""

    def warm_up(self) -> None:
        """Do any one-off work (loading compiled kernels) before the first tick is due."""

    def truth(self) -> np.ndarray:
        """True state when known (simulation); otherwise the last measurement (no new read)."""
        return self.read_sensors()

    def resync(self) -> None:
        """The next read follows a gap of several periods (the host stalled the rig)."""

    def enable(self) -> None:
        """Energise the actuators."""

    def disable(self) -> None:
        """De-energise the actuators."""

    def safe_state(self) -> None:
        """Put the vehicle in its safe state (default: zero actuator output)."""
        self.disable()

    def close(self) -> None:
        """Release the hardware."""


class SimDriver(Driver):
    """Vehicle ``index`` of an experiment's truth plant, integrated alone or in its rig host's
    :class:`fleet.bus.simgroup.SimGroup` (``group``: all of a host's simulated vehicles in one
    compiled call per advance).

    Composed of the tick's pieces that the in-process simulator runs (:mod:`fleet.sim.tick`):
    ``read_sensors`` is the sense step (the vehicle's own noise stream ``default_rng([seed, index])``,
    quantisation, differenced rates, the delay ring), ``step`` actuates and integrates
    (``plant_advance``, through the group) and shifts the sensor, so a lockstep bus run reproduces
    the simulation exactly. Inside the group's ``together`` block, ``truth`` is the state before
    the period: the advance comes at the end of the block.
    """

    name = "sim"
    simulated = True

    def __init__(self, exp: Experiment, index: int, linear_model, group: SimGroup | None = None):
        self.exp, self.index = exp, index
        self.x0_design = linear_model.x0.copy()  # the simulator's divergence check is relative to it
        self.group = SimGroup(exp, [index], [linear_model]) if group is None else group
        self.sensing = build_sensing(sub_fleet(exp, [index]))
        self.n = exp.vehicles[index].vtype.n
        kernels = plant_kernels()
        self.sense, self.shift = kernels.sense, kernels.sensor_shift
        self.x, self.ua, self.u = self.group.views(index)  # true state, actuator states, input: views
        self.x_trim, self.u0 = self.group.trims(index)

    def open(self) -> None:
        self.x[:] = self.x_trim + self.exp.vehicles[self.index].initial
        self.ua[:] = self.u0
        self.u[:] = self.u0
        self.sensor = self.sensing.sensor(self.x, self.exp.control_period)
        self.noise = NoiseStream(self.exp.plant_seed, self.index, self.sensing.sigma)
        self.noise_row = self.noise.next_row()  # this tick's noise (the stream runs on past the run: a descent)

    def read_sensors(self) -> np.ndarray:
        with self.group.lock:
            return self.sense(self.sensor, self.x, self.noise_row).copy()

    def write_actuators(self, u: np.ndarray) -> None:
        with self.group.lock:
            self.u[:] = u

    def step(self) -> None:
        self.group.step(self.index)
        self.shift(self.sensor)
        self.noise_row = self.noise.next_row()

    def truth(self) -> np.ndarray:
        with self.group.lock:
            return self.x.copy()

    @property
    def ybuf(self) -> np.ndarray:
        """The sensor's delay ring, (delay + 1, n) measurements (a test may set it to start elsewhere)."""
        return self.sensor.ybuf

    def warm_up(self) -> None:
        self.group.warm_up()
        self.sense(self.sensing.sensor(self.x.copy(), self.exp.control_period), self.x.copy(), self.noise_row)


# ---------------------------------------------------------------------------------- Quanser
@dataclass
class QuanserConfig:
    """A validated Quanser rig configuration (:class:`fleet.config.rig.QuanserSpec`, whose docstring
    gives every key and unit) at the control period ``sample_period`` (s)."""

    board_type: str
    board_id: str
    encoder_channels: list[int]
    counts_per_rev: list[float]
    encoder_sign: list[float]
    encoder_offset: list[float]
    analog_channels: list[int]
    amplifier_gain: float
    dac_limits: tuple[float, float]
    rate_filter: float
    sample_period: float
    clock: int = 0
    task_buffer: float = 0.05
    watchdog: float = 0.1

    @classmethod
    def load(cls, path: str | Path, sample_period: float) -> "QuanserConfig":
        """Read the hardware keys of a rig configuration file; :class:`DriverError` names file and key."""
        from ..config import ConfigError, load, validate
        from ..config.rig import QuanserSpec, RigConfigFile

        try:
            rig, _ = load(RigConfigFile, path, "rig configuration")
            spec = validate(QuanserSpec, rig.hardware(), f"{path} (driver quanser)")
        except ConfigError as exc:
            raise DriverError(f"quanser rig configuration {exc}") from None
        return cls(spec.board_type, spec.board_id, list(spec.encoder_channels), list(spec.counts_per_rev),
                   [float(x) for x in spec.encoder_sign], list(spec.encoder_offset), list(spec.analog_channels),
                   spec.amplifier_gain, tuple(spec.dac_limits), spec.rate_filter, sample_period, spec.clock,
                   spec.task_buffer, spec.watchdog)


class QuanserDriver(Driver):
    """Quanser 3-DOF helicopter on a HIL board (``tandem3dof`` state and input conventions).

    Angles from encoder counts (``2 pi counts / counts_per_rev * sign + offset``), rates by
    first-order differences at the sample period (optionally low-pass filtered), motor volts
    divided by the amplifier gain and clipped to the DAC limits.

    Paced by the board, as QUARC's "HIL Read Encoder Timebase" block: the encoders are read by a
    hardware-timed task (``task_create_encoder_reader`` + ``task_start`` on ``clock`` at the control
    rate), and every read blocks until the board's next sample, so the board's clock, not the OS
    timer, paces the rig. A rig that falls more than ``task_buffer`` seconds behind gets the board's
    buffer overflow; the driver restarts the task and the rig treats the gap as a resync. The board's
    own watchdog is armed with the analog outputs' expiration state at 0 V (``watchdog`` s) and
    reloaded at every read, so a rig process that dies or stalls drops the amplifiers to 0 V without
    any software.
    """

    name = "quanser"

    def __init__(self, config: QuanserConfig):
        self.cfg = config
        self.hil = None

    @staticmethod
    def check_sdk():
        """Quanser's HIL class, or :class:`DriverError` saying the SDK is missing."""
        try:
            from quanser.hardware import HIL  # Quanser's HIL SDK, installed with QUARC / Quanser SDK
        except ImportError:
            raise DriverError("driver 'quanser' needs Quanser's Python HIL API (module quanser.hardware, from the "
                              "Quanser SDK or QUARC); it is not installed here. Use --driver sim to simulate.") from None
        return HIL

    def open(self) -> None:
        HIL = self.check_sdk()
        self.hil = HIL(self.cfg.board_type, self.cfg.board_id)
        self._enc = np.array(self.cfg.encoder_channels, dtype=np.uint32)
        self._counts = np.zeros(3, dtype=np.int32)
        self._dac = np.array(self.cfg.analog_channels, dtype=np.uint32)
        self._prev = None
        self._rates = np.zeros(3)
        self.safe_state()
        self._infinite = getattr(HIL, "INFINITE", -1)
        buffer = max(2, math.ceil(self.cfg.task_buffer / self.cfg.sample_period))
        self.task = self.hil.task_create_encoder_reader(buffer, self._enc, len(self._enc))
        self.hil.watchdog_set_analog_expiration_state(self._dac, len(self._dac), np.zeros(len(self._dac)))
        self.running = False
        self.overflows = 0

    def warm_up(self) -> None:
        """One immediate read before the first tick (the board-timed task and the watchdog start at the first
        tick's read, so nothing slow may come between them)."""
        self.hil.read_encoder(self._enc, len(self._enc), self._counts)

    def _start(self) -> None:
        """Start the board-timed task and arm the board's watchdog (at the first read: not while the rig waits
        to be armed)."""
        self.hil.task_start(self.task, self.cfg.clock, 1.0 / self.cfg.sample_period, self._infinite)
        if not self.running:
            self.hil.watchdog_start(self.cfg.watchdog)
        self.running = True

    def _read_counts(self) -> None:
        if not self.running:
            self._start()
        try:
            self.hil.task_read_encoder(self.task, 1, self._counts)  # blocks until the board's next sample
        except Exception as exc:  # noqa: BLE001 - the SDK's HILError: a buffer overflow after a stall
            self.overflows += 1
            self.hil.task_stop(self.task)
            self.hil.task_start(self.task, self.cfg.clock, 1.0 / self.cfg.sample_period, self._infinite)
            self._prev = None  # no rate over the gap
            try:
                self.hil.task_read_encoder(self.task, 1, self._counts)
            except Exception as again:  # noqa: BLE001
                raise DriverError(f"quanser: encoder task failed twice ({exc}; {again})") from None
        if not self.hil.watchdog_reload():
            raise DriverError(f"quanser: the board's watchdog expired (no reload for {self.cfg.watchdog:g} s): "
                              "the amplifiers are at 0 V")

    def angles(self, counts: np.ndarray) -> np.ndarray:
        cfg = self.cfg
        return 2 * math.pi * counts / np.asarray(cfg.counts_per_rev) * np.asarray(cfg.encoder_sign) \
            + np.asarray(cfg.encoder_offset)

    def read_sensors(self) -> np.ndarray:
        self._read_counts()
        q = self.angles(self._counts.astype(float))
        if self._prev is not None:
            raw = (q - self._prev) / self.cfg.sample_period
            tf = self.cfg.rate_filter
            a = self.cfg.sample_period / (tf + self.cfg.sample_period) if tf > 0 else 1.0
            self._rates = self._rates + a * (raw - self._rates)
        self._prev = q
        return np.concatenate([q, self._rates])

    def truth(self) -> np.ndarray:
        """The last measurement: reading again would feed the rate differences at uneven times."""
        return self.read_sensors() if self._prev is None else np.concatenate([self._prev, self._rates])

    def resync(self) -> None:
        self._prev = None  # no rate from a difference over a gap: the rates hold one sample

    def dac_volts(self, u: np.ndarray) -> np.ndarray:
        lo, hi = self.cfg.dac_limits
        return np.clip(np.asarray(u, dtype=float) / self.cfg.amplifier_gain, lo, hi)

    def write_actuators(self, u: np.ndarray) -> None:
        self.hil.write_analog(self._dac, len(self._dac), self.dac_volts(u))

    def disable(self) -> None:
        if self.hil is not None:
            try:
                self.hil.write_analog(self._dac, len(self._dac), np.zeros(len(self._dac)))
            except Exception:  # noqa: BLE001 - an expired watchdog protects the outputs: they are at 0 V already
                if self.running and self.hil.watchdog_reload():
                    raise

    def close(self) -> None:
        if self.hil is not None:
            self.safe_state()
            if self.running:
                self.hil.watchdog_stop()
                self.hil.task_stop(self.task)
            self.hil.task_delete(self.task)
            self.hil.close()
            self.hil = None
