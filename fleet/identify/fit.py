"""Prediction-error fit of a vehicle's physical parameters to a recorded run.

Formulation (chosen because ``tandem3dof`` is not stable open loop in travel, so a simulation of
the whole record on the recorded inputs drifts away whatever the parameters): the record is cut
into windows of ``horizon`` seconds; each window's prediction starts from the *measured* state at
its first tick and runs the vehicle's own nonlinear model (``VehicleType.rhs``, RK4 at the record's
integration step) on the recorded inputs ``u`` (zero-order hold over each control period, as the
controller applied them) through an optional first-order actuator lag ``motor_lag`` (its state is
the exact lag filter of the whole input record, started at ``u[0]``; the first ``skip`` seconds
are not fitted, so that this unknown start has died out). The residuals are the
predicted minus the measured states on every tick of every window, each state channel divided by
its standard deviation over the fitted part (at least 1 % of the largest of its unit) so that angles
and rates weigh alike. This is the
multiple-shooting prediction-error method without continuity constraints (Ljung, System
Identification, 2nd ed., sec. 7.2; Bock & Plitt's multiple shooting re-initialised from data),
the least-squares fits of Pallett & Ahmad (TR-EE 91-35, sec. 2.2) done on the full nonlinear model.

Minimiser: ``scipy.optimize.least_squares`` (trust-region reflective, bounds from the parameters'
physical limits) on the scaled unknowns ``q = (p - p_start) / s`` with ``s = |p_start|`` (1 when the
start value is 0). Jacobian: **central finite differences** of the window predictions (the
vehicles' analytic Jacobians are in the states and inputs, not in the parameters), step
``1e-4`` in q.

Statistics at the optimum: the ordinary least-squares covariance ``cov_ols(q) = sigma^2 (J'J)^-1``,
``sigma^2 = ||r||^2 / (N_residuals - k)``, is reported (``sd_ols``), but the residuals of one window
are correlated (they share the error of its measured start state and the quantisation), which makes
it too small. The 95 % interval ``p +- 1.96 sd(p)`` uses the window-clustered sandwich covariance
``(J'J)^-1 (sum_w J_w' r_w r_w' J_w) (J'J)^-1 W / (W - 1)`` over the W windows (Liang & Zeger,
Biometrika 73(1), 1986), which stays valid for correlated residuals within a window.
Identifiability: before the fit and at its end the columns of J are checked: a column whose norm
is below ``1e-8`` of the largest is a parameter the excitation does not reach; a condition number
of the column-normalised J above ``1e8`` means a combination of parameters is not determined
(the parameters of the near-null singular vector are named). Either refuses the request.

Validation: the last ``holdout`` fraction of the record is never used by the fit; on it the
fit percentage per state channel is ``100 (1 - ||y - yhat|| / ||y - mean(y)||)`` with yhat the
same ``horizon``-ahead window predictions.

The model is the vehicle type's rigid-body model plus the lag: friction is not modelled, and on a
real rig a sensor delay shows in the residuals (fly identification runs without friction, or
expect it in the residuals).

Units: SI, radians, the vehicle's own input units; ``motor_lag`` in seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numba
import numpy as np
from scipy.optimize import least_squares

from vehicles import ModelError, VehicleType
from vehicles.errors import UserError

from ..config import ConfigError
from ..experiment import ExperimentError, load_experiment
from ..runlog import LogFileError, read_log_arrays
from . import LAG

FD_STEP = 1e-4
ZERO_COLUMN = 1e-8
MAX_CONDITION = 1e8
Z95 = 1.959963984540054
METHOD = ("prediction error: windows of `horizon` s, each re-initialised from the measured state, RK4 of the "
          "vehicle's nonlinear model on the recorded inputs (ZOH, first-order motor lag); residuals = predicted - "
          "measured states / channel std; scipy least_squares (trf); central finite-difference Jacobian; "
          "95 % interval +- 1.96 sd from the window-clustered sandwich covariance; sd_ols = sqrt(sigma^2 (J'J)^-1)")


class IdentificationError(ConfigError):
    """A request the fit refuses (bad log, unknown vehicle or parameter, unidentifiable parameter)."""


@dataclass
class Record:
    """One vehicle's part of a run log (SI units): states x (T, n) as measured, inputs u (T, m)
    applied over [t_k, t_k+1), at control period Ts; integration substeps per period."""

    vehicle: str
    vtype: VehicleType
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    Ts: float
    substeps: int
    start: dict[str, float]
    motor_lag: float
    source: str
    simulated: bool = False  #: the simulator logged the true states (bus logs of real rigs: the measurements)

    @property
    def state_names(self) -> list[str]:
        return [s.name for s in self.vtype.states]


def load_record(log_dir: str | Path, vehicle: str) -> Record:
    """Read ``LOG_DIR/log.npz`` and ``LOG_DIR/experiment.yaml`` (both written by ``fleet run``).

    Start values of the parameters: the vehicle's ``design_params`` in the resolved experiment (the
    model the controller was designed on), else its ``params``; the start lag is the run's
    ``motor_lag``. The log must be logged at every tick (``outputs.log_every: 1``).
    """
    log_dir = Path(log_dir)
    npz, doc_path = log_dir / "log.npz", log_dir / "experiment.yaml"
    for path in (npz, doc_path):
        if not path.is_file():
            raise IdentificationError(f"{path}: missing; LOG_DIR must be the output directory of `fleet run`")
    try:
        data, meta = read_log_arrays(npz)  # bounded and checked: numbers only, shapes agree with the meta
        exp = load_experiment(doc_path)  # the typed configuration: its defaults, merges and resolution
    except (LogFileError, ExperimentError) as exc:
        raise IdentificationError(str(exc)) from None
    ids = meta["vehicles"]
    if vehicle not in ids:
        raise IdentificationError(f"{npz}: no vehicle {vehicle!r} in this log; it has {', '.join(ids)}")
    i = ids.index(vehicle)
    if [v.id for v in exp.vehicles] != ids or meta["types"][i] != exp.vehicles[i].vtype.name or \
            data["x"].shape[2] < exp.vehicles[i].vtype.n or data["u"].shape[2] < exp.vehicles[i].vtype.m:
        raise IdentificationError(f"{npz}: not a log of {doc_path} (vehicles {', '.join(ids)}, types "
                                  f"{', '.join(meta['types'])})")
    v = exp.vehicles[i]
    vtype = v.vtype
    t = np.asarray(data["t"], dtype=float)
    if t.size < 3:
        raise IdentificationError(f"{npz}: only {t.size} logged ticks")
    Ts = exp.run.period
    spacing = float(np.median(np.diff(t)))
    if abs(spacing / Ts - 1.0) > 1e-6:
        raise IdentificationError(f"{npz}: logged every {spacing:g} s but the control period is {Ts:g} s; "
                                  "identify from a run with outputs.log_every: 1")
    x = np.asarray(data["x"][:, i, :vtype.n], dtype=float)
    u = np.asarray(data["u"][:, i, :vtype.m], dtype=float)
    good = np.all(np.isfinite(x), axis=1) & np.all(np.isfinite(u), axis=1)
    if not good.all():
        last = int(np.argmin(good))
        x, u, t = x[:last], u[:last], t[:last]
    return Record(vehicle, vtype, t, x, u, Ts, exp.run.substeps, dict(v.design_params), v.plant.motor_lag,
                  str(log_dir), simulated=vehicle not in exp.backend.remote_rigs)


# ------------------------------------------------------------------ prediction
@numba.njit(error_model="numpy")
def _predict_windows(rhs, X0, UA0, U, tau, P, Ts, substeps, out):
    """RK4 predictions of S windows: X0 (S, n) start states, UA0 (S, m) lag states, U (S, H, m)
    inputs held per period, tau (m,) lags (0 = none); writes out (S, H + 1, n)."""
    S, H, m = U.shape
    n = X0.shape[1]
    h = Ts / substeps
    x = np.empty(n)
    tmp = np.empty(n)
    k1, k2, k3, k4 = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    ua = np.empty(m)
    ut = np.empty(m)
    for s in range(S):
        x[:] = X0[s]
        ua[:] = UA0[s]
        out[s, 0] = x
        for k in range(H):
            u = U[s, k]
            for q in range(substeps):
                t0 = q * h
                for stage in range(4):
                    tt = t0 + (0.0 if stage == 0 else (h if stage == 3 else 0.5 * h))
                    for j in range(m):  # exact lag response to the held input
                        ut[j] = u[j] + (ua[j] - u[j]) * math.exp(-tt / tau[j]) if tau[j] > 0.0 else u[j]
                    if stage == 0:
                        rhs(x, ut, P, k1)
                        for a in range(n):
                            tmp[a] = x[a] + 0.5 * h * k1[a]
                    elif stage == 1:
                        rhs(tmp, ut, P, k2)
                        for a in range(n):
                            tmp[a] = x[a] + 0.5 * h * k2[a]
                    elif stage == 2:
                        rhs(tmp, ut, P, k3)
                        for a in range(n):
                            tmp[a] = x[a] + h * k3[a]
                    else:
                        rhs(tmp, ut, P, k4)
                for a in range(n):
                    x[a] += h / 6.0 * (k1[a] + 2.0 * k2[a] + 2.0 * k3[a] + k4[a])
            for j in range(m):
                if tau[j] > 0.0:
                    ua[j] = u[j] + (ua[j] - u[j]) * math.exp(-Ts / tau[j])
                else:
                    ua[j] = u[j]
            out[s, k + 1] = x


def lag_states(u: np.ndarray, tau: float, Ts: float) -> np.ndarray:
    """Exact first-order lag of the held inputs: ua[k] at every tick, ua[0] = u[0] (T, m)."""
    ua = np.empty_like(u)
    ua[0] = u[0]
    a = math.exp(-Ts / tau) if tau > 0 else 0.0
    for k in range(1, u.shape[0]):
        ua[k] = u[k - 1] + (ua[k - 1] - u[k - 1]) * a
    return ua


@dataclass
class Windows:
    """Tick ranges [start, start + H] of the prediction windows of one part of the record."""

    starts: np.ndarray
    H: int


def windows(first: int, last: int, H: int) -> Windows:
    """Windows of H periods covering ticks first..last (inclusive)."""
    starts = np.arange(first, last - H + 1, H)
    return Windows(starts, H)


def predict(rec: Record, params: dict[str, float], lag: float, win: Windows) -> np.ndarray:
    """Window predictions (S, H + 1, n) from the measured start states."""
    vt = rec.vtype
    P = vt.make_params([params]).values[0]
    idx = win.starts[:, None] + np.arange(win.H)[None, :]
    U = np.ascontiguousarray(rec.u[idx])
    UA0 = np.ascontiguousarray(lag_states(rec.u, lag, rec.Ts)[win.starts])
    X0 = np.ascontiguousarray(rec.x[win.starts])
    out = np.empty((win.starts.size, win.H + 1, vt.n))
    _predict_windows(type(vt).rhs, X0, UA0, U, np.full(vt.m, lag), P, rec.Ts, rec.substeps, out)
    return out


def measured(rec: Record, win: Windows) -> np.ndarray:
    idx = win.starts[:, None] + np.arange(win.H + 1)[None, :]
    return rec.x[idx]


# ------------------------------------------------------------------------- fit
@dataclass
class Estimate:
    name: str
    unit: str
    start: float
    value: float
    sd: float  #: window-clustered (sandwich) standard deviation: the one the interval uses
    sd_ols: float  #: ordinary least-squares standard deviation sqrt(sigma^2 (J'J)^-1)

    @property
    def ci95(self) -> tuple[float, float]:
        return self.value - Z95 * self.sd, self.value + Z95 * self.sd


@dataclass
class FitResult:
    """Outcome of :func:`identify`; ``fit_percent`` per state channel on the held-out tail."""

    vehicle: str
    vehicle_type: str
    estimates: list[Estimate]
    params: dict[str, float]
    motor_lag: float
    fit_percent: dict[str, float]
    fit_percent_train: dict[str, float]
    residual_sigma: float
    n_residuals: int
    condition: float
    horizon: float
    holdout: float
    train_ticks: tuple[int, int]
    test_ticks: tuple[int, int]
    nfev: int
    message: str
    source: str
    method: str = METHOD


class _Problem:
    def __init__(self, rec: Record, names: Sequence[str], start: dict[str, float], lag0: float, win: Windows,
                 scale: np.ndarray, on_eval: Callable[[], None] | None):
        self.on_eval = on_eval
        self.rec, self.names, self.start, self.lag0, self.win, self.chan_scale = rec, list(names), start, lag0, win, scale
        self.p0 = np.array([lag0 if n == LAG else start[n] for n in self.names], dtype=float)
        self.s = np.where(self.p0 != 0.0, np.abs(self.p0), 1.0)
        self.y = measured(rec, win)[:, 1:]

    def values(self, q: np.ndarray) -> tuple[dict[str, float], float]:
        p = self.p0 + q * self.s
        params, lag = dict(self.start), self.lag0
        for name, value in zip(self.names, p):
            if name == LAG:
                lag = float(value)
            else:
                params[name] = float(value)
        return params, lag

    def residuals(self, q: np.ndarray) -> np.ndarray:
        params, lag = self.values(q)
        if self.on_eval is not None:
            self.on_eval()
        try:
            yhat = predict(self.rec, params, max(lag, 0.0), self.win)[:, 1:]
        except ModelError:  # an infeasible parameter combination (e.g. no hover) during the search
            return np.full(self.y.size, 1e3)
        r = ((yhat - self.y) / self.chan_scale).ravel()
        return np.where(np.isfinite(r), np.clip(r, -1e3, 1e3), 1e3)

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        cols = []
        for j in range(q.size):
            dq = np.zeros_like(q)
            dq[j] = FD_STEP
            cols.append((self.residuals(q + dq) - self.residuals(q - dq)) / (2 * FD_STEP))
        return np.column_stack(cols)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = [], []
        specs = {s.name: s for s in self.rec.vtype.parameters}
        for name, p0, s in zip(self.names, self.p0, self.s):
            spec = specs.get(name)
            low = 0.0 if name == LAG else spec.minimum
            high = None if name == LAG else spec.maximum
            if low is not None and (name != LAG and spec.exclusive_minimum):
                low = low + 1e-9 * s
            lo.append(-np.inf if low is None else (low - p0) / s)
            hi.append(np.inf if high is None else (high - p0) / s)
        return np.array(lo), np.array(hi)


def check_identifiable(J: np.ndarray, names: Sequence[str], when: str) -> float:
    """Refuse parameters the data do not determine; returns the condition number of the normalised J."""
    norms = np.linalg.norm(J, axis=0)
    top = norms.max() if norms.size else 0.0
    dead = [n for n, c in zip(names, norms) if not c > ZERO_COLUMN * top]
    if dead:
        raise IdentificationError(
            f"{when}: the record does not determine {', '.join(dead)}: the excitation does not reach "
            f"{'it' if len(dead) == 1 else 'them'} (its column of the sensitivity matrix is zero: changing it does "
            "not change any predicted state). Excite the axis it acts on, or fix it and leave it out of --params")
    sv, Vt = np.linalg.svd(J / norms, full_matrices=False)[1:]
    condition = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
    if condition > MAX_CONDITION:
        null = np.abs(Vt[-1])
        involved = [names[k] for k in np.argsort(-null) if null[k] >= 0.1 * null.max()]
        raise IdentificationError(
            f"{when}: {', '.join(involved)} are not separately identifiable from this record (condition number "
            f"{condition:.3g} of the normalised sensitivity matrix > {MAX_CONDITION:g}): only a combination of them "
            "changes the predictions. Fix all but one of them and leave the others out of --params")
    return condition


def channel_scales(rec: Record, last: int) -> np.ndarray:
    """Residual scale of every state: its standard deviation over ticks 0..last, at least 1 % of the largest
    one of the same unit (a channel the flight hardly moves must not get an enormous weight)."""
    std = np.std(rec.x[: last + 1], axis=0)
    units = [s.unit for s in rec.vtype.states]
    floor = np.array([0.01 * max(std[j] for j in range(len(units)) if units[j] == u) for u in units])
    scale = np.maximum(std, floor)
    return np.where(scale > 0, scale, 1.0)


def fit_percent(y: np.ndarray, yhat: np.ndarray, names: Sequence[str]) -> dict[str, float]:
    """100 (1 - ||y - yhat|| / ||y - mean y||) per channel (last axis)."""
    y2, yh2 = y.reshape(-1, y.shape[-1]), yhat.reshape(-1, y.shape[-1])
    out = {}
    for k, name in enumerate(names):
        spread = np.linalg.norm(y2[:, k] - y2[:, k].mean())
        out[name] = float(100.0 * (1.0 - np.linalg.norm(y2[:, k] - yh2[:, k]) / spread)) if spread > 0 else math.nan
    return out


def identify(rec: Record, names: Sequence[str], holdout: float = 0.3, horizon: float = 0.5,
             start: dict[str, float] | None = None, start_lag: float | None = None, skip: float = 1.0,
             max_nfev: int = 200, on_eval: Callable[[], None] | None = None) -> FitResult:
    """Fit the parameters ``names`` (vehicle parameters and/or ``motor_lag``) to ``rec``; see the module docstring.

    ``start``/``start_lag``: start values (default: the record's); ``skip``: seconds at the start not fitted;
    ``on_eval``: called after every model evaluation (progress).
    """
    vt = rec.vtype
    if not names:
        raise IdentificationError("no parameters to identify (--params NAME ...)")
    known = list(vt.param_names) + [LAG]
    for name in names:
        if name not in known:
            raise IdentificationError(f"--params {name}: not a parameter of {vt.name} ({rec.vehicle}); known: "
                                      f"{', '.join(known)}")
    if len(set(names)) != len(names):
        raise IdentificationError("--params: a parameter is listed twice")
    if not 0.0 < holdout < 0.9:
        raise IdentificationError(f"--holdout must be in (0, 0.9), got {holdout:g}")
    H = int(round(horizon / rec.Ts))
    T = rec.t.size
    split = int(round((1.0 - holdout) * (T - 1)))
    train, test = windows(int(math.ceil(skip / rec.Ts)), split, H), windows(split, T - 1, H)
    if H < 2 or train.starts.size < 2 or test.starts.size < 1:
        raise IdentificationError(f"record of {rec.t[-1] - rec.t[0]:.3g} s is too short for windows of {horizon:g} s "
                                  f"with a held-out fraction of {holdout:g}")
    start = dict(rec.start if start is None else start)
    lag0 = start_lag if start_lag is not None else rec.motor_lag
    if LAG in names and lag0 <= 0:
        lag0 = 0.01  # the fit needs a start inside the open bound
    scale = channel_scales(rec, split)
    prob = _Problem(rec, names, start, lag0, train, scale, on_eval)
    check_identifiable(prob.jacobian(np.zeros(len(names))), prob.names, f"{rec.vehicle} at the start values")
    lo, hi = prob.bounds()
    res = least_squares(prob.residuals, np.zeros(len(names)), jac=prob.jacobian, bounds=(lo, hi), method="trf",
                        x_scale="jac", max_nfev=max_nfev)
    J = prob.jacobian(res.x)
    condition = check_identifiable(J, prob.names, f"{rec.vehicle} at the estimate")
    dof = max(1, res.fun.size - len(names))
    sigma2 = float(res.fun @ res.fun) / dof
    JtJ_inv = np.linalg.inv(J.T @ J)
    cov_ols = sigma2 * JtJ_inv
    per_window = (J * res.fun[:, None]).reshape(train.starts.size, -1, len(names)).sum(axis=1)
    cov_q = JtJ_inv @ (per_window.T @ per_window) @ JtJ_inv * (train.starts.size / (train.starts.size - 1))
    params, lag = prob.values(res.x)
    units = {s.name: s.unit for s in vt.parameters} | {LAG: "s"}
    estimates = [Estimate(n, units[n], float(p0), float(p0 + q * s), float(math.sqrt(cov_q[k, k]) * s),
                          float(math.sqrt(cov_ols[k, k]) * s))
                 for k, (n, p0, q, s) in enumerate(zip(prob.names, prob.p0, res.x, prob.s))]
    names_x = rec.state_names
    fit_test = fit_percent(measured(rec, test)[:, 1:], predict(rec, params, lag, test)[:, 1:], names_x)
    fit_train = fit_percent(prob.y, predict(rec, params, lag, train)[:, 1:], names_x)
    return FitResult(rec.vehicle, vt.name, estimates, vt.make_params([params]).row(0), lag, fit_test, fit_train,
                     math.sqrt(sigma2), int(res.fun.size), condition, horizon, holdout, (int(train.starts[0]), split), (split, T - 1),
                     int(res.nfev), str(res.message), rec.source)
