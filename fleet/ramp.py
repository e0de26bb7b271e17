"""The vehicle-local ramp regulator: the controlled descent to the safe state and its mirror, the take-off
from rest to trim (the same code on a rig and in the in-process simulator).

A local LQ regulator on the vehicle's own linearisation (its design model at trim, weights
``descent_weights`` of the safety settings) flies the first performance output along a ramp of
constant rate from where it is to a target, holding the other outputs where they were; its command
``u = u0 - K (y - x_ref)`` is clamped to the actuator limits within the commanded-input envelope
(:meth:`Regulator.limits`). One control period per call, on anything with the driver interface
(``read_sensors``, ``write_actuators``, ``step``, ``truth``): a rig's driver, or one vehicle of the
simulator's plant (:mod:`fleet.sim.ascent`).

* descent (:class:`fleet.bus.safety.Descent`): to ``landing`` at ``descent_rate``, then motors off;
* ascent (:class:`Ascent`): from the resting value (``rest``) to trim at ``ascent_rate`` (default the
  descent's), checked against the envelope every period; *airborne* once the ramp is over and the first
  output has stayed within ``airborne_tolerance`` of trim for ``rest_window`` seconds; a failure (the
  envelope, or not airborne ``settle`` seconds after the ramp) is reported so that the caller lands.

Units: SI inside (rad, m); the settings are display units (deg, deg/s, m), absolute.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .config.safety import SafetyConfig
from .units import display_factor

TRAJECTORY_PERIOD = 0.1  # s between the samples of a ramp kept in its outcome


class Envelope:
    """The state envelope of a vehicle type (display units), one vectorised check per tick."""

    def __init__(self, cfg: SafetyConfig, vtype):
        names = [s.name for s in vtype.states]
        self.limits = [(names.index(k), display_factor(vtype.states[names.index(k)].unit)[0], lo, hi, k)
                       for k, (lo, hi) in cfg.envelope.items() if k in names]
        lim = np.array([row[:4] for row in self.limits], dtype=float).reshape(-1, 4)
        self._idx, self._factor, self._lo, self._hi = lim[:, 0].astype(np.int64), lim[:, 1], lim[:, 2], lim[:, 3]

    def check(self, y: np.ndarray) -> str | None:
        """None inside the envelope, else which state is out and by how much."""
        value = self._factor * y[self._idx]
        if ((self._lo <= value) & (value <= self._hi)).all():  # False for NaN: the loop names it
            return None
        for k, factor, lo, hi, name in self.limits:
            value = factor * y[k]
            if not (lo <= value <= hi) or not math.isfinite(value):
                return f"envelope: {name} {value:.4g} outside [{lo:g}, {hi:g}]"
        return None


class Regulator:
    """The local LQ regulator of one vehicle (``model``: its linear model at trim) at the control period Ts."""

    def __init__(self, cfg: SafetyConfig, vtype, model, Ts: float):
        from designs import regulators

        self.cfg, self.vtype, self.model, self.Ts = cfg, vtype, model, Ts
        Q, R = cfg.descent_weights
        self.K = regulators.lq_regulator_gain(model, np.diag(Q) if isinstance(Q, list) else Q, R)
        self.u_lo, self.u_hi = self.limits()
        self.k_out = vtype.output_states[0]
        self.factor = display_factor(vtype.outputs[0].unit)[0]

    def limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of the regulator's command (input units): the actuator limits of the vehicle's parameters
        (``vtype.input_limits``) within the commanded-input envelope (``inputs``)."""
        vt = self.vtype
        lo, hi = (a[0].astype(float) for a in vt.input_limits(vt.make_params([self.model.params])))
        env_lo, env_hi = self.cfg.input_envelope(vt, self.model.params)
        return np.maximum(lo, env_lo), np.minimum(hi, env_hi)

    def command(self, y: np.ndarray, x_ref: np.ndarray) -> np.ndarray:
        return np.clip(self.model.u0 - self.K @ (y - x_ref), self.u_lo, self.u_hi)


class RampFlight:
    """One vehicle flying its first output from where it is to ``target`` (SI) at ``rate`` (SI per s),
    one control period per :meth:`fly_period`; ``steps`` bounds the flight: the ramp plus ``settle`` s."""

    def __init__(self, reg: Regulator, driver, target: float, rate: float, settle: float):
        self.reg, self.driver = reg, driver
        y = driver.read_sensors()
        self.start, self.target, self.rate = float(y[reg.k_out]), float(target), float(rate)
        self.x_ref = reg.model.x0.copy()
        for k in reg.vtype.output_states[1:]:
            self.x_ref[k] = y[k]  # other outputs held where they were
        self.ramp_time = abs(self.start - self.target) / self.rate
        self.steps = int(math.ceil((self.ramp_time + settle) / reg.Ts))
        self.every = max(1, round(TRAJECTORY_PERIOD / reg.Ts))
        self.i, self.u = 0, None
        self.trajectory: list[list[float]] = []  # [t s, first output (display units), inputs...] every 0.1 s

    @property
    def t(self) -> float:
        """Time into the flight of the next period, s."""
        return self.i * self.reg.Ts

    def fly_period(self) -> np.ndarray:
        """Read, command the ramp's point of this period, let the period pass; the measurement read."""
        reg, t = self.reg, self.t
        self.x_ref[reg.k_out] = self.target if t >= self.ramp_time else \
            self.start + math.copysign(self.rate * t, self.target - self.start)
        y = self.driver.read_sensors()
        self.u = reg.command(y, self.x_ref)
        if self.i % self.every == 0:
            self.trajectory.append([round(t, 6), float(reg.factor * y[reg.k_out]), *map(float, self.u)])
        self.driver.write_actuators(self.u)
        self.driver.step()
        self.i += 1
        return y


class Ascent(RampFlight):
    """The take-off of one vehicle from rest to trim (see the module text); ``check(y)`` is the envelope
    (a reason or None). :meth:`step` until it returns True, then :attr:`airborne` or :attr:`failure`;
    an airborne vehicle hovers by :meth:`hold` (one period each) until its experiment starts.
    ``record``: keep every period's true state and input (:attr:`rows`, for the simulator's log)."""

    def __init__(self, reg: Regulator, driver, check: Callable[[np.ndarray], str | None], record: bool = False):
        cfg = reg.cfg
        super().__init__(reg, driver, reg.model.x0[reg.k_out], cfg.climb_rate / reg.factor, cfg.settle)
        self.check, self.record = check, record
        self.tolerance = cfg.airborne_tolerance / reg.factor
        self.window = max(1, int(math.ceil(cfg.rest_window / reg.Ts)))
        self.inside = 0  # consecutive periods within the tolerance after the ramp
        self.airborne_at: float | None = None
        self.failure: str | None = None
        self.rows: list[tuple[np.ndarray, np.ndarray]] = []

    @property
    def airborne(self) -> bool:
        return self.airborne_at is not None

    def step(self) -> bool:
        """Fly one period of the ascent; True once it is over (airborne, or failed)."""
        if self.airborne or self.failure:
            return True
        truth = self.driver.truth() if self.record else None
        y = self.fly_period()
        if self.record:
            self.rows.append((truth, self.u.copy()))
        reason = self.check(y)
        if reason:
            self.failure = f"ascent: {reason}"
            return True
        t = self.t - self.reg.Ts  # the period just flown
        self.inside = self.inside + 1 if t >= self.ramp_time and abs(y[self.reg.k_out] - self.target) <= \
            self.tolerance else 0
        if self.inside >= self.window:
            self.airborne_at = self.t
            return True
        if self.i >= self.steps:
            f, name = self.reg.factor, self.reg.vtype.outputs[0].name
            self.failure = (f"ascent: not airborne {self.steps * self.reg.Ts:.3g} s after take-off "
                            f"({name} {f * y[self.reg.k_out]:.4g}, trim {f * self.target:.4g})")
            return True
        return False

    def hold(self) -> str | None:
        """Hover one period at trim (airborne, waiting for the experiment's start); an envelope violation's reason."""
        reason = self.check(self.fly_period())
        return f"hover before the start: {reason}" if reason else None

    def outcome(self) -> dict:
        """What happened: ``ascent_s``, ``airborne``, ``failure``, the start and trim values (display units)
        and the ``trajectory`` every :data:`TRAJECTORY_PERIOD` s."""
        f = self.reg.factor
        return {"ascent_s": self.airborne_at if self.airborne else self.t, "airborne": self.airborne,
                "failure": self.failure, "rest": float(f * self.start), "trim": float(f * self.target),
                "trajectory": self.trajectory}


#: rows of a take-off's trajectory told over the bus (a log line holds at most 2000 bytes)
TOLD_ROWS = 30


def told_outcome(outcome: dict) -> dict:
    """An :meth:`Ascent.outcome` small enough for one log line: the trajectory thinned to at most
    :data:`TOLD_ROWS` rows (its last row kept), values rounded to 1e-3."""
    rows = outcome["trajectory"]
    step = max(1, -(-len(rows) // TOLD_ROWS))
    kept = rows[::step] if not rows or (len(rows) - 1) % step == 0 else rows[::step][: TOLD_ROWS - 1] + rows[-1:]
    return {**outcome, "trajectory": [[round(v, 3) for v in row] for row in kept[:TOLD_ROWS]]}


def ascent_from_outcomes(exp, outcomes: dict) -> "AscentLog | None":
    """The take-off part of a log (:class:`fleet.runlog.AscentLog`) from the rigs' told outcomes
    (vehicle id -> :func:`told_outcome`), sampled every :data:`TRAJECTORY_PERIOD` s: the first output
    and the inputs (the other states are not told: NaN). Untrusted input: an outcome whose trajectory is
    not a list of at most 100 rows of finite numbers ``[t, output, inputs...]`` is left out."""
    from .runlog import AscentLog

    ids = [v.id for v in exp.vehicles]
    good = {}
    for vid, outcome in outcomes.items():
        rows = outcome.get("trajectory") if isinstance(outcome, dict) and vid in ids else None
        v = exp.vehicles[ids.index(vid)] if vid in ids else None
        try:
            data = np.array(rows, dtype=float) if isinstance(rows, list) and 0 < len(rows) <= 100 else None
        except (TypeError, ValueError):
            data = None
        seconds = outcome.get("ascent_s") if data is not None else None
        if data is None or data.ndim != 2 or data.shape[1] != 2 + v.vtype.m or not np.isfinite(data).all() \
                or isinstance(seconds, bool) or not isinstance(seconds, (int, float)) or not math.isfinite(seconds):
            continue
        good[ids.index(vid)] = (data, float(seconds))
    if not good:
        return None
    times = np.unique(np.concatenate([np.round(data[:, 0] - s, 6) for data, s in good.values()]))
    nmax, mmax, p = max(v.vtype.n for v in exp.vehicles), max(v.vtype.m for v in exp.vehicles), exp.layout.p
    x, u = np.full((times.size, exp.N, nmax), np.nan), np.full((times.size, exp.N, mmax), np.nan)
    z, seconds = np.full((times.size, exp.N, p), np.nan), np.zeros(exp.N)
    for i, (data, s) in good.items():
        vt = exp.vehicles[i].vtype
        k = vt.output_states[0]
        rows = np.searchsorted(times, np.round(data[:, 0] - s, 6))
        x[rows, i, k] = data[:, 1] / display_factor(vt.outputs[0].unit)[0]
        z[rows, i, 0] = x[rows, i, k] - vt.trim(vt.make_params([exp.vehicles[i].params]))[0][0, k]
        u[rows, i, : vt.m] = data[:, 2:]
        seconds[i] = s
    return AscentLog(t=times, z=z, x=x, u=u, seconds=seconds)


def rest_problem(driver, cfg: SafetyConfig, vtype, Ts: float, absolute: bool) -> str | None:
    """Does the vehicle rest? ``rest_window`` s of readings (at least two): every rate state within
    ``rest_rate`` and, where the driver's angles are ``absolute``, the first output within
    ``rest_tolerance`` of ``rest``. None, or why it does not (display units)."""
    reads = max(2, int(math.ceil(cfg.rest_window / Ts)))
    k_out, out = vtype.output_states[0], vtype.outputs[0]
    f_out = display_factor(out.unit)[0]
    rates = [(k, *display_factor(vtype.states[k].unit)) for k in vtype.rate_of]
    worst_rate, worst_off = (None, 0.0, ""), 0.0
    for _ in range(reads):
        y = driver.read_sensors()
        for k, f, unit in rates:
            if not abs(f * y[k]) <= abs(worst_rate[1]):
                worst_rate = (k, float(f * y[k]), unit)
        if absolute and cfg.rest is not None:
            off = f_out * y[k_out] - cfg.rest
            worst_off = off if not abs(off) <= abs(worst_off) else worst_off
    k, rate, unit = worst_rate
    if k is not None and not abs(rate) <= cfg.rest_rate:
        return (f"not at rest: {vtype.states[k].name} {rate:.4g} {unit} "
                f"(at most {cfg.rest_rate:g} allowed at arming); the vehicle moves")
    if not abs(worst_off) <= cfg.rest_tolerance:
        return (f"not at rest: {out.name} {cfg.rest + worst_off:.4g}, the resting value is {cfg.rest:g} "
                f"+- {cfg.rest_tolerance:g} (safety.rest, safety.rest_tolerance)")
    return None
