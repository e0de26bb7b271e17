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
from ..ramp import TRAJECTORY_PERIOD, Envelope, RampFlight, Regulator  # noqa: F401  (TRAJECTORY_PERIOD re-exported)


class SafetySupervisor:
    """Per-run safety state of one rig (vehicle type ``vtype``, linear model ``model``)."""

    def __init__(self, cfg: SafetyConfig, vtype, model, Ts: float):
        self.cfg, self.vtype, self.model, self.Ts = cfg, vtype, model, Ts
        self.envelope = Envelope(cfg, vtype)
        self.state_limits = self.envelope.limits
        self.watchdog_periods = cfg.periods(Ts)
        env_lo, env_hi = cfg.input_envelope(vtype, model.params)  # named inputs, else the actuators' limits
        self.input_limits = [(j, env_lo[j], env_hi[j], s.name) for j, s in enumerate(vtype.inputs)]
        self.regulator = Regulator(cfg, vtype, model, Ts)
        self.K = self.regulator.K
        self.u_lo, self.u_hi = self.regulator.u_lo, self.regulator.u_hi
        self.misses = 0
        self.armed = False  # the watchdog counts from the first command on

    # ------------------------------------------------------------------ checks
    def check_state(self, y: np.ndarray) -> str | None:
        return self.envelope.check(y)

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
        """Bounds of the descent command (input units): :meth:`fleet.ramp.Regulator.limits`."""
        return self.regulator.limits()

    def descend(self, driver, wall_clock: bool) -> dict:
        """Fly the whole :class:`Descent` of ``driver``'s vehicle (one period per ``Ts`` of the wall
        clock with ``wall_clock``), then motors off; returns what happened (:meth:`Descent.finish`)."""
        descent = Descent(self, driver)
        t0 = time.monotonic()
        while not descent.step():
            if wall_clock:
                _sleep_until_mono(t0 + descent.i * self.Ts)
        return descent.finish()


class Descent(RampFlight):
    """The safe-state descent of one vehicle, one control period per :meth:`step` (so that a rig
    host can land one vehicle while its others fly on, or land all of them in one loop).

    The local regulator (:class:`fleet.ramp.Regulator`) flies the first performance output down a ramp
    at ``descent_rate`` to ``landing``, holding the other outputs where they were. :meth:`finish` writes
    ``off_inputs``, de-energises and returns the outcome: ``trajectory`` ``[t s, first output (display
    units), inputs...]`` every :data:`TRAJECTORY_PERIOD` s, and the inputs written last before the motors
    went off (``u_before_off``). Driver errors (e.g. a board whose watchdog fired) propagate.
    """

    def __init__(self, supervisor: SafetySupervisor, driver):
        self.sup = supervisor
        reg, cfg = supervisor.regulator, supervisor.cfg
        super().__init__(reg, driver, cfg.landing / reg.factor, cfg.descent_rate / reg.factor, cfg.settle)
        self.landing = self.target
        self.landed_at = None

    def step(self) -> bool:
        """Fly one period of the descent; True once it is over (landed, or out of time)."""
        if self.i >= self.steps:
            return True
        t = self.t
        y = self.fly_period()
        if t >= self.ramp_time and abs(y[self.reg.k_out] - self.landing) < \
                0.01 * max(abs(self.start - self.landing), 1e-3) + 1e-3:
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
                "output": float(self.reg.factor * y[self.reg.k_out]), "landing": float(self.sup.cfg.landing),
                "u_before_off": None if self.u is None else [float(v) for v in self.u], "trajectory": self.trajectory}




def _sleep_until_mono(when: float) -> None:
    left = when - time.monotonic()
    if left > 0:
        time.sleep(left)
