"""The Quanser driver: a vehicle on a Quanser HIL board through Quanser's Python HIL API
(``quanser.hardware.HIL``, a cffi binding; imported only when this driver opens).

Encoders measure the vehicle type's angle states (``angle_states``, in that order), rates come from
differences of consecutive board samples; the analog outputs drive the inputs through an amplifier.
Follows what QUARC's generated code for a Q8-USB helicopter model does:

* open -> ``watchdog_clear`` (a board left expired by an earlier session refuses I/O otherwise);
* the outputs' expiration states, 0 V on every analog output and, on Q8-series cards, tristate on
  every digital output (the analog state takes effect only together with it), then ``watchdog_start``;
* a hardware-timed encoder task on the board's clock ("HIL Read Encoder Timebase"): the board paces
  the rig (:meth:`QuanserDriver.next_sample`);
* counters set at arm time, with the vehicle resting (:meth:`QuanserDriver.zero_at_rest`);
* close: task stopped, final outputs (0 V) written, watchdog stopped, task deleted, board closed.

Only the SDK's ``HILError`` is caught; messages carry its ``error_code`` and ``get_error_message()``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .base import Capabilities, Driver, DriverContext, DriverError

#: QERR_BUFFER_OVERFLOW (quanser.common.ErrorCode.BUFFER_OVERFLOW): the task buffer overflowed
BUFFER_OVERFLOW = 111
#: HIL.INFINITE of the SDK (the number of samples of a task that runs until stopped), for SDKs without it
INFINITE = 0x7FFFFFFF
#: IntegerProperty.NUMBER_OF_ANALOG_OUTPUTS, NUMBER_OF_DIGITAL_OUTPUTS
ANALOG_OUTPUTS, DIGITAL_OUTPUTS = 20, 22
TRISTATE = 2  # DigitalState.TRISTATE
#: a read that lasts longer than this fraction of a period had to wait for the board to take its sample
#: (a read of samples already in the task buffer takes a USB or RPC round trip, far less)
WAITED = 0.5
#: how fast (s/s) the board's clock may run ahead of this host's (crystals: some 1e-5)
DRIFT = 1e-4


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
        from ...config import ConfigError, load, validate
        from ...config.rig import QuanserSpec, RigConfigFile

        try:
            rig, _ = load(RigConfigFile, path, "rig configuration")
            spec = validate(QuanserSpec, rig.hardware(), f"{path} (driver quanser)")
        except ConfigError as exc:
            raise DriverError(f"quanser rig configuration {exc}") from None
        return cls(spec.board_type, spec.board_id, list(spec.encoder_channels), list(spec.counts_per_rev),
                   [float(x) for x in spec.encoder_sign], list(spec.encoder_offset), list(spec.analog_channels),
                   spec.amplifier_gain, tuple(spec.dac_limits), spec.rate_filter, sample_period, spec.clock,
                   spec.task_buffer, spec.watchdog)

    @property
    def q8_series(self) -> bool:
        """Q8-series cards reset their analog outputs on expiry only with every digital output tristate."""
        return self.board_type.startswith("q8")


def sdk():
    """Quanser's ``quanser.hardware`` module, or :class:`DriverError` saying the SDK is missing."""
    try:
        import quanser.hardware as hardware  # Quanser's HIL SDK, installed with QUARC / the Quanser SDK
    except ImportError:
        raise DriverError("the Quanser driver needs Quanser's Python HIL API (module quanser.hardware, from the "
                          "Quanser SDK or QUARC); it is not installed here. Without it, simulate the rig (the default "
                          "--driver).") from None
    return hardware


class QuanserDriver(Driver):
    """A vehicle on a Quanser HIL board (angles from encoders, inputs through an amplifier).

    Angles ``2 pi counts / counts_per_rev * sign + offset`` (rad); rates the difference of the two newest
    board samples over the sample period (optionally low-pass filtered, ``rate_filter`` s); volts
    ``u / amplifier_gain`` clipped to the DAC limits.
    """

    capabilities = Capabilities(hardware=True, board_paced=True, lockstep=False, needs_rig_config=True)
    absolute_angles = False  # incremental encoders: counts since they were last set

    def __init__(self, config: QuanserConfig, vtype=None, trim: tuple[np.ndarray, np.ndarray] | None = None):
        self.cfg = config
        self.hil = None
        self.task = None
        self.running = False
        self.notes: list[str] = []  # what open() found worth telling (an earlier session's expired watchdog)
        n_enc, n_out = len(config.encoder_channels), len(config.analog_channels)
        if vtype is not None:
            self._check_vehicle(vtype)
            self.angle_idx = list(vtype.angle_states)
            self.rate_idx = [next(r for r, a in vtype.rate_of.items() if a == i) for i in self.angle_idx]
            self.n = vtype.n
        else:  # the angles alone, in channel order, then their rates
            self.angle_idx, self.rate_idx, self.n = list(range(n_enc)), list(range(n_enc, 2 * n_enc)), 2 * n_enc
        self.trim = trim if trim is not None else (np.zeros(self.n), np.zeros(n_out))

    def _check_vehicle(self, vtype) -> None:
        n_enc, n_out = len(self.cfg.encoder_channels), len(self.cfg.analog_channels)
        angles = list(getattr(vtype, "angle_states", ()))
        rates = {a: r for r, a in getattr(vtype, "rate_of", {}).items()}
        if n_enc != len(angles) or any(a not in rates for a in angles) or len(angles) + len(rates) != vtype.n:
            raise DriverError(f"quanser: a {vtype.name} has {len(angles)} angle states with their rates "
                              f"({vtype.n} states): the rig configuration gives {n_enc} encoder channels")
        if n_out != vtype.m:
            raise DriverError(f"quanser: a {vtype.name} has {vtype.m} inputs: the rig configuration gives "
                              f"{n_out} analog channels")

    @classmethod
    def build(cls, ctx: DriverContext) -> "QuanserDriver":
        cfg = QuanserConfig.load(ctx.rig_config, ctx.exp.control_period)
        return cls(cfg, ctx.vtype, (ctx.model.x0.copy(), ctx.model.u0.copy()))

    @classmethod
    def check_config(cls, rig_config: str | None, vtype) -> None:
        super().check_config(rig_config, vtype)
        cls(QuanserConfig.load(rig_config, 1.0), vtype)
        sdk()

    def channel_counts(self) -> dict[str, int]:
        return {"encoders": len(self.cfg.encoder_channels), "analog": len(self.cfg.analog_channels)}

    # ------------------------------------------------------------------ errors
    def _fail(self, what: str, exc) -> DriverError:
        """A DriverError naming the board, the operation, the SDK's error code and its message."""
        code = getattr(exc, "error_code", None)
        try:
            text = exc.get_error_message()
        except Exception:  # noqa: BLE001 - the message table of a broken install: the code still says it
            text = "no message"
        kind = " (task buffer overflow)" if code is not None and abs(code) == BUFFER_OVERFLOW else ""
        return DriverError(f"quanser {self.cfg.board_type} {self.cfg.board_id}: {what}: HIL error {code}{kind}: {text}")

    def _hil(self, what: str, call, *args):
        try:
            return call(*args)
        except self._HILError as exc:
            raise self._fail(what, exc) from None

    # ------------------------------------------------------------------ open
    def open(self) -> None:
        hardware = sdk()
        self._HILError = hardware.HILError
        self._infinite = getattr(hardware.HIL, "INFINITE", INFINITE)
        cfg = self.cfg
        try:
            self.hil = hardware.HIL(cfg.board_type, cfg.board_id)
        except self._HILError as exc:
            raise self._fail("cannot open the board", exc) from None
        try:
            self._configure()
        except DriverError:
            self.close()
            raise

    def _configure(self) -> None:
        cfg, hil = self.cfg, self.hil
        if self._hil("watchdog state", hil.watchdog_is_expired):
            self.notes.append("the board's watchdog expired in an earlier session: cleared")
        self._hil("watchdog_clear", hil.watchdog_clear)
        self._enc = np.array(cfg.encoder_channels, dtype=np.uint32)
        self._dac = np.array(cfg.analog_channels, dtype=np.uint32)
        self._buf = np.zeros(len(self._enc), dtype=np.int32)
        self._zeros = np.zeros(len(self._dac), dtype=np.float64)
        self._write(self._zeros)
        n_ao, n_do = self._outputs()
        self._hil("analog expiration state", hil.watchdog_set_analog_expiration_state,
                  np.arange(n_ao, dtype=np.uint32), n_ao, np.zeros(n_ao, dtype=np.float64))
        if cfg.q8_series and n_do:
            self._hil("digital expiration state", hil.watchdog_set_digital_expiration_state,
                      np.arange(n_do, dtype=np.uint32), n_do, np.full(n_do, TRISTATE, dtype=np.int32))
        self.capacity = max(2, math.ceil(cfg.task_buffer / cfg.sample_period))
        self.task = self._hil("task_create_encoder_reader", hil.task_create_encoder_reader,
                              self.capacity, self._enc, len(self._enc))
        self._samples = np.zeros(self.capacity * len(self._enc), dtype=np.int32)
        self._index = -1  # board sample of the last reading
        self._base = 0  # board sample index of the task's first sample (a restarted task starts later)
        self._taken = 0  # samples read since the task (re)started
        self._q = self._q_prev = None
        self._rates = np.zeros(len(self._enc))
        self._fresh = self._flying = False
        self._t_idle = None
        self.skipped = 0  # board samples read but not used (after a stall), over the run
        self.overflows = 0

    def _outputs(self) -> tuple[int, int]:
        """The card's analog and digital output counts (every one gets an expiration state)."""
        props = np.array([ANALOG_OUTPUTS, DIGITAL_OUTPUTS], dtype=np.int32)
        counts = np.zeros(2, dtype=np.int32)
        self._hil("output counts", self.hil.get_integer_property, props, 2, counts)
        return int(counts[0]), int(counts[1])

    def zero_at_rest(self, x_rest: np.ndarray) -> None:
        """Set the counters so that the next angles read are ``x_rest``'s (the vehicle rests there). A running
        task is restarted: the samples in its buffer carry the counts from before."""
        cfg = self.cfg
        q = np.asarray(x_rest, dtype=float)[self.angle_idx]
        counts = np.round((q - np.asarray(cfg.encoder_offset)) / (2 * math.pi * np.asarray(cfg.encoder_sign))
                          * np.asarray(cfg.counts_per_rev)).astype(np.int32)
        if self.running:
            self._hil("task_stop", self.hil.task_stop, self.task)
        self._hil("set_encoder_counts", self.hil.set_encoder_counts, self._enc, len(self._enc), counts)
        if self.running:
            self._base = self._index + 1
            self._start()
        self._q = self._q_prev = None

    def warm_up(self) -> None:
        """One immediate read before the first tick (the task and the watchdog start at the first tick)."""
        self._hil("read_encoder", self.hil.read_encoder, self._enc, len(self._enc), self._buf)

    # ------------------------------------------------------------------ the board's clock
    def _start(self) -> None:
        """Arm the board's watchdog, start the board-timed task (at the first tick: not while the rig waits)."""
        if not self.running:
            self._hil("watchdog_start", self.hil.watchdog_start, self.cfg.watchdog)
            self.running = True
        # sample i of the task is taken at anchor + i Ts: the anchor is a lower bound (taken before the
        # start; raised by every read that had to wait), so the samples due are never underestimated
        self._anchor = self._t_prev = time.monotonic()
        self._taken = 0
        self._hil("task_start", self.hil.task_start, self.task, self.cfg.clock, 1.0 / self.cfg.sample_period,
                  self._infinite)

    def next_sample(self) -> int:
        """Block until the board's next sample; read every sample due with it and keep the two newest
        (the reading and its rate). Which samples are due follows the board's clock: sample i of the task
        is taken at ``anchor + i Ts``, the anchor following the board (a read that blocked returned as
        its sample was taken) but never a stall of this process. After a stall the reading is fresh again
        at once: the samples the rig could not use are counted in :attr:`skipped`. A buffer overflow (the
        rig fell more than ``task_buffer`` behind) restarts the task; the samples lost are estimated from
        the wall clock."""
        if self.task is None:
            raise DriverError("quanser: the board is not open")
        if not self.running:
            self._start()
        Ts = self.cfg.sample_period
        t = time.monotonic()
        due = min(max(int((t - self._anchor) / Ts) + 1 - self._taken, 0), self.capacity)  # taken, not yet read
        try:
            self._read(max(due, 1))  # every sample waiting, the newest used; none: block on the next
            t_read = time.monotonic()
        except DriverError as exc:
            if not isinstance(exc.__cause__, self._HILError) or \
                    abs(getattr(exc.__cause__, "error_code", 0)) != BUFFER_OVERFLOW:
                raise
            self.overflows += 1
            lost = int((time.monotonic() - self._anchor) / Ts) + 1 - self._taken
            base = self._index + 1 + max(0, lost)
            self._hil("task_stop", self.hil.task_stop, self.task)
            self._start()
            self._base = base
            self.skipped += max(0, lost)
            self._read(1)
            self._q_prev = None  # no rate over the gap
            t_read = t = time.monotonic()
        if t_read - t >= WAITED * Ts:  # it waited: its newest sample was taken after t
            self._anchor = max(self._anchor, t - (self._taken - 1) * Ts)
        self._anchor -= DRIFT * (t - self._t_prev)  # a board whose clock runs fast is followed too
        self._t_prev = t
        self._fresh = True
        self._check_watchdog()
        return self._index

    def _read(self, n: int) -> int:
        """Read n samples from the task buffer; the newest two become the reading (and the rate)."""
        k = len(self._enc)
        try:
            self.hil.task_read_encoder(self.task, n, self._samples)
        except self._HILError as exc:
            raise self._fail(f"task_read_encoder of {n} samples", exc) from exc
        prev = self._q
        newest = self.angles(self._samples[(n - 1) * k : n * k])
        self._q_prev = self.angles(self._samples[(n - 2) * k : (n - 1) * k]) if n >= 2 else prev
        self._q = newest
        self.skipped += n - 1
        self._taken += n
        self._index = self._base + self._taken - 1
        return n

    def _check_watchdog(self) -> None:
        if not self._hil("watchdog_reload", self.hil.watchdog_reload):
            raise DriverError(f"quanser: the board's watchdog expired (no reload for {self.cfg.watchdog:g} s): "
                              "its outputs are in their expiration state (0 V)")

    @property
    def sample_index(self) -> int:
        return self._index if self.task is not None else -1

    def angles(self, counts: np.ndarray) -> np.ndarray:
        """Angles (rad) of encoder counts, in the order of ``encoder_channels``."""
        cfg = self.cfg
        return 2 * math.pi * np.asarray(counts, dtype=float) / np.asarray(cfg.counts_per_rev) \
            * np.asarray(cfg.encoder_sign) + np.asarray(cfg.encoder_offset)

    def enable(self) -> None:
        """The vehicle flies from the next read: the board's clock and its watchdog run from then on."""
        self._flying = True

    def _read_idle(self) -> None:
        """Before :meth:`enable` (an at-rest check): immediate reads one period apart, no watchdog."""
        Ts = self.cfg.sample_period
        if self._t_idle is not None:
            time.sleep(max(0.0, self._t_idle + Ts - time.monotonic()))
        self._t_idle = time.monotonic()
        self._hil("read_encoder", self.hil.read_encoder, self._enc, len(self._enc), self._buf)
        self._q_prev, self._q = self._q, self.angles(self._buf)

    def read_sensors(self) -> np.ndarray:
        if not self._flying:
            self._read_idle()
        elif not self._fresh:
            self.next_sample()
        self._fresh = False
        if self._q_prev is not None:
            raw = (self._q - self._q_prev) / self.cfg.sample_period
            tf, Ts = self.cfg.rate_filter, self.cfg.sample_period
            a = Ts / (tf + Ts) if tf > 0 else 1.0
            self._rates = self._rates + a * (raw - self._rates)
        return self._state()

    def _state(self) -> np.ndarray:
        y = np.zeros(self.n)
        y[self.angle_idx] = self._q
        y[self.rate_idx] = self._rates
        return y

    def truth(self) -> np.ndarray:
        """The last measurement (reading again would feed the rate differences at uneven times)."""
        return self.read_sensors() if self._q is None else self._state()

    # ------------------------------------------------------------------ outputs
    def dac_volts(self, u: np.ndarray) -> np.ndarray:
        lo, hi = self.cfg.dac_limits
        return np.clip(np.asarray(u, dtype=float) / self.cfg.amplifier_gain, lo, hi)

    def _write(self, volts: np.ndarray) -> None:
        self._hil("write_analog", self.hil.write_analog, self._dac, len(self._dac), np.ascontiguousarray(volts, dtype=np.float64))

    def write_actuators(self, u: np.ndarray) -> None:
        self._write(self.dac_volts(u))

    def disable(self) -> None:
        """0 V on the outputs; never reloads the watchdog. A board whose watchdog expired has its outputs
        at 0 V already (their expiration state): that is not an error."""
        if self.hil is None:
            return
        try:
            self.hil.write_analog(self._dac, len(self._dac), self._zeros)
        except self._HILError as exc:
            if not self._expired():
                raise self._fail("writing 0 V", exc) from None

    def _expired(self) -> bool:
        try:
            return bool(self.hil.watchdog_is_expired())
        except self._HILError:
            return False

    def close(self) -> None:
        """QUARC's order: stop the task, write the final outputs (0 V), stop the watchdog, delete the task,
        close the board. Every step is tried; the first failure is raised after the board is closed."""
        if self.hil is None:
            return
        errors = []

        def attempt(what, call, *args):
            try:
                call(*args)
            except self._HILError as exc:
                errors.append(self._fail(what, exc))

        if self.task is not None and self.running:
            attempt("task_stop", self.hil.task_stop, self.task)
        if getattr(self, "_dac", None) is not None and not self._expired():
            attempt("final outputs", self.hil.write_analog, self._dac, len(self._dac), self._zeros)
        if self.running:
            attempt("watchdog_stop", self.hil.watchdog_stop)
        if self.task is not None:
            attempt("task_delete", self.hil.task_delete, self.task)
        attempt("close", self.hil.close)
        self.hil, self.task, self.running = None, None, False
        if errors:
            raise errors[0]
