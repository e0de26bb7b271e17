"""The safety supervisor inside every rig process, independent of the network.

It watches three things every tick and, on the first violation, takes the vehicle to its
safe state and says why:

* the command deadline watchdog: ``watchdog_time`` (0.25 s; or ``watchdog_periods`` ticks)
  without a fresh command (realtime; armed by the first command, ``startup_grace`` (5 s) before it), or no
  command for ``lockstep_timeout`` seconds (lockstep);
* the envelope: measured states (and commanded inputs) outside their limits;
* emergency stops: ABORT from the bus, SIGINT/SIGTERM, internal errors (handled by the rig).

Safe state: a local regulator (LQ on the vehicle's own linearisation, computed when the rig
arms) flies the first performance output down a ramp at ``descent_rate`` to ``landing``
(``tandem3dof``: elevation to the resting angle; stands: altitude to the bottom stop), holding
the other outputs where they were; then the actuators go to ``off_inputs`` (motors off). The
bound on the time to safe state is ``watchdog + (output - landing) / descent_rate + settle``.
Limits are in display units (deg, deg/s, m, inputs' own units), absolute values.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..config.safety import SafetyConfig, SafetyConfigError  # noqa: F401  (the rig's settings, re-exported)
from ..units import display_factor


class SafetySupervisor:
    """Per-run safety state of one rig (vehicle type ``vtype``, linear model ``model``)."""

    def __init__(self, cfg: SafetyConfig, vtype, model, Ts: float):
        from designs import regulators

        self.cfg, self.vtype, self.model, self.Ts = cfg, vtype, model, Ts
        names = [s.name for s in vtype.states]
        self.state_limits = [(names.index(k), display_factor(vtype.states[names.index(k)].unit)[0], lo, hi, k)
                             for k, (lo, hi) in cfg.envelope.items() if k in names]
        # the same as arrays, for one vectorised check per tick (the loop above only says which one failed)
        lim = np.array([row[:4] for row in self.state_limits], dtype=float).reshape(-1, 4)
        self._env_idx, self._env_factor, self._env_lo, self._env_hi = lim[:, 0].astype(np.int64), lim[:, 1], \
            lim[:, 2], lim[:, 3]
        self.watchdog_periods = cfg.periods(Ts)
        inputs = [s.name for s in vtype.inputs]
        self.input_limits = [(inputs.index(k), lo, hi, k) for k, (lo, hi) in cfg.inputs.items() if k in inputs]
        Q, R = cfg.descent_weights
        self.K = regulators.lq_regulator_gain(model, np.diag(Q) if isinstance(Q, list) else Q, R)
        self.u_lo, self.u_hi = self.descent_limits()
        self.misses = 0
        self.armed = False  # the watchdog counts from the first command on

    # ------------------------------------------------------------------ checks
    def check_state(self, y: np.ndarray) -> str | None:
        value = self._env_factor * y[self._env_idx]
        if ((self._env_lo <= value) & (value <= self._env_hi)).all():  # False for NaN: the loop names it
            return None
        for k, factor, lo, hi, name in self.state_limits:
            value = factor * y[k]
            if not (lo <= value <= hi) or not math.isfinite(value):
                return f"envelope: {name} {value:.4g} outside [{lo:g}, {hi:g}]"
        return None

    def check_input(self, u: np.ndarray) -> str | None:
        for j, lo, hi, name in self.input_limits:
            if not (lo <= u[j] <= hi) or not math.isfinite(u[j]):
                return f"envelope: commanded {name} {u[j]:.4g} outside [{lo:g}, {hi:g}]"
        return None

    def command(self, got_fresh: bool) -> str | None:
        """Watchdog (realtime): call once per tick. Armed by the first command; before it, the
        rig waits at most ``startup_grace`` seconds for one."""
        self.misses = 0 if got_fresh else self.misses + 1
        self.armed = self.armed or got_fresh
        periods = self.watchdog_periods
        limit = periods if self.armed else max(periods, int(self.cfg.startup_grace / self.Ts))
        if self.misses >= limit:
            what = "fresh command" if self.armed else "first command"
            return f"watchdog: no {what} for {self.misses} periods ({self.misses * self.Ts * 1e3:.0f} ms)"
        return None

    # --------------------------------------------------------------- safe state
    def descent_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of the descent command (input units): the actuator limits of the vehicle's
        parameters (``vtype.input_limits``) within the commanded-input envelope."""
        vt = self.vtype
        lo, hi = (a[0].astype(float) for a in vt.input_limits(vt.make_params([self.model.params])))
        for j, env_lo, env_hi, _ in self.input_limits:
            lo[j], hi[j] = max(lo[j], env_lo), min(hi[j], env_hi)
        return lo, hi

    def descend(self, driver, wall_clock: bool) -> dict:
        """Fly the whole :class:`Descent` of ``driver``'s vehicle (one period per ``Ts`` of the wall
        clock with ``wall_clock``), then motors off; returns what happened (:meth:`Descent.finish`)."""
        descent = Descent(self, driver)
        t0 = time.monotonic()
        while not descent.step():
            if wall_clock:
                _sleep_until_mono(t0 + descent.i * self.Ts)
        return descent.finish()


class Descent:
    """The safe-state descent of one vehicle, one control period per :meth:`step` (so that a rig
    host can land one vehicle while its others fly on, or land all of them in one loop).

    The local regulator flies the first performance output down a ramp at ``descent_rate`` to
    ``landing``, holding the other outputs where they were; the command ``u = u0 - K (y - x_ref)``
    is clamped to :meth:`SafetySupervisor.descent_limits`. :meth:`finish` writes ``off_inputs``,
    de-energises and returns the outcome: ``trajectory`` ``[t s, first output (display units),
    inputs...]`` every :data:`TRAJECTORY_PERIOD` s, and the inputs written last before the motors
    went off (``u_before_off``). Driver errors (e.g. a board whose watchdog fired) propagate.
    """

    def __init__(self, supervisor: SafetySupervisor, driver):
        self.sup, self.driver = supervisor, driver
        vt, model, cfg = supervisor.vtype, supervisor.model, supervisor.cfg
        self.k_out = vt.output_states[0]
        self.factor = display_factor(vt.outputs[0].unit)[0]
        y = driver.read_sensors()
        self.start = y[self.k_out]
        self.landing = cfg.landing / self.factor
        self.rate = cfg.descent_rate / self.factor
        self.x_ref = model.x0.copy()
        for k in vt.output_states[1:]:
            self.x_ref[k] = y[k]  # other outputs held where they were
        self.ramp_time = abs(self.start - self.landing) / self.rate
        self.steps = int(math.ceil((self.ramp_time + cfg.settle) / supervisor.Ts))
        self.every = max(1, round(TRAJECTORY_PERIOD / supervisor.Ts))
        self.i, self.landed_at, self.u = 0, None, None
        self.trajectory: list[list[float]] = []

    def step(self) -> bool:
        """Fly one period of the descent; True once it is over (landed, or out of time)."""
        if self.i >= self.steps:
            return True
        sup, k_out = self.sup, self.k_out
        t = self.i * sup.Ts
        self.x_ref[k_out] = self.landing if t >= self.ramp_time else \
            self.start + math.copysign(self.rate * t, self.landing - self.start)
        y = self.driver.read_sensors()
        self.u = np.clip(sup.model.u0 - sup.K @ (y - self.x_ref), sup.u_lo, sup.u_hi)
        if self.i % self.every == 0:
            self.trajectory.append([round(t, 6), float(self.factor * y[k_out]), *map(float, self.u)])
        self.driver.write_actuators(self.u)
        self.driver.step()
        self.i += 1
        if t >= self.ramp_time and abs(y[k_out] - self.landing) < 0.01 * max(abs(self.start - self.landing), 1e-3) \
                + 1e-3:
            self.landed_at = t
            return True
        return self.i >= self.steps

    def finish(self) -> dict:
        """Motors off (``off_inputs``), actuators de-energised; what happened."""
        driver = self.driver
        driver.write_actuators(np.asarray(self.sup.cfg.off_inputs, dtype=float))
        driver.disable()
        y = driver.read_sensors()
        return {"descent_s": (self.landed_at if self.landed_at is not None else self.steps * self.sup.Ts),
                "landed": self.landed_at is not None,
                "output": float(self.factor * y[self.k_out]), "landing": float(self.sup.cfg.landing),
                "u_before_off": None if self.u is None else [float(v) for v in self.u], "trajectory": self.trajectory}


TRAJECTORY_PERIOD = 0.1  # s between the samples of a descent kept in its outcome


def _sleep_until_mono(when: float) -> None:
    left = when - time.monotonic()
    if left > 0:
        time.sleep(left)
