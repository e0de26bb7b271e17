"""Compiled (numba) kernels shared by the simulator and the bus processes.

Everything that runs once per integration step or control tick lives here, so the
in-process simulator, a simulated rig and an agent execute the very same floating-point
operations (the bus lockstep mode relies on it).

Data layout (flat arrays over the whole fleet):

* plant state ``S = [x_1, ..., x_N, ua_1, ..., ua_N]``: vehicle states followed by the
  actuator-lag states (the input actually applied, one per input; unused when tau = 0);
* ``Plant``, ``Sensor`` and ``Controller`` are namedtuples of arrays (built by :mod:`fleet.sim.build`); each
  field is declared with its stacking rule (:mod:`fleet.sim.stacking`: how a batch of fleets becomes one
  fleet), so a new field is one line here, rule included.

Vehicle dynamics are dispatched on an integer code: code 0 is the linear design model
(:data:`LINEAR`, written out in ``fleet_deriv``), the others call the registered vehicle types' own ``rhs`` kernels; the
control laws with a kernel of their own (:mod:`fleet.laws`) are dispatched likewise. The functions
that run a dispatch (``fleet_deriv``, ``plant_advance``, ``control_step``, ``control_tick``,
``simulate_ticks``) are compiled in a module generated from the registries
(:func:`fleet.sim.dispatch.plant_kernels`, source :mod:`fleet.sim.plant_template`); the rest is
here. ``sense`` and ``measure`` are inlined into their callers (the tick): as calls of their own they
cost a third of the whole tick (``benchmarks/bench_sim_kernel.py``); a function that takes the Controller
record stays a call (inlined, numba would count references to each of its arrays per tick).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .stacking import CONCAT, OFFSETS, PADDED, SAME, Concat, Index, record

Plant = record("Plant", [
    ("code", CONCAT),         # (N,) int64 dynamics code
    ("xoff", OFFSETS),        # (N+1,) int64 offsets of each vehicle's states in x
    ("uoff", OFFSETS),        # (N+1,) int64 offsets of each vehicle's inputs in u
    ("P", PADDED),            # (N, max params) parameter rows
    ("Alin", PADDED),         # (N, nmax, nmax) linear model (code 0): A ...
    ("Blin", PADDED),         # (N, nmax, mmax) ... and B
    ("x0", CONCAT),           # (n_total,) trim states
    ("u0", CONCAT),           # (m_total,) trim inputs
    ("tau", CONCAT),          # (m_total,) actuator lag time constants, s (0 = none)
    # (N, 5): pos index, vel index (global, -1 = none), static, coulomb (rad/s^2), viscous (1/s)
    ("fric", Index("x", columns=slice(0, 2))),
    ("lo", CONCAT),           # (m_total,) the actuators' own limits (+-inf with plant.saturation off) ...
    ("hi", CONCAT),           # ... upper
])

Sensor = record("Sensor", [
    ("qstep", CONCAT),        # (n,) encoder step of each state, rad (0 = not quantised)
    ("diff_rate", Index("x")),  # (k,) int64 states measured as backward differences (plant.rates: difference) ...
    ("diff_of", Index("x")),  # (k,) int64 ... of these states (the rest: truth + noise)
    ("Ts", SAME),             # float, control period, s (the differences' time step)
    ("ybuf", Concat(axis=1)),  # (depth, n) ring of measurements: the transport delay is depth - 1 ticks
    ("head", SAME),           # (1,) int64 ring row of this tick's measurement (mutable)
    ("last", CONCAT),         # (n,) the previous tick's undelayed measurement of the diff_of states (mutable)
])

Controller = record("Controller", [
    ("k_ptr", OFFSETS), ("k_idx", Index("aug")), ("k_val", CONCAT),    # CSR of K (m_total x n_aug), u = u0 - K xa
    ("ce_ptr", OFFSETS), ("ce_idx", Index("aug")), ("ce_val", CONCAT),  # CSR of Ce (N p x n_aug): e = Ce xa + De r
    ("de_ptr", OFFSETS), ("de_idx", Index("r")), ("de_val", CONCAT),    # CSR of De (N p x p)
    ("zidx", Index("x")),      # (N p,) global state index of every performance output
    ("aug_of_x", Index("aug")),  # (n_total,) index in xa of each plant state
    ("aug_of_xi", Index("aug")),  # (N p,) index in xa of each integral state
    ("owner_u", Index("vehicle")),  # (m_total,) vehicle of each input
    ("owner_z", Index("vehicle")),  # (N p,) vehicle of each output / integral state
    ("x0", CONCAT), ("u0", CONCAT),  # (n_total,), (m_total,) the design model's trim
    ("lo", CONCAT), ("hi", CONCAT),  # (m_total,) the controller's input limits (fleet.limits.input_limits)
    ("f_ptr", OFFSETS), ("f_idx", Index("z")), ("f_val", CONCAT),  # CSR of F (m_total x N p): feedforward, u += F c
    ("law", CONCAT),           # (N,) int64 control-law kernel: LAW_MATRIX (none), else fleet.laws.law_codes()
    ("law_par", CONCAT),       # (N, fleet.laws.law_params_width()) parameters of the law (its own columns)
    ("law_state", CONCAT),     # (N,) mutable state of the law (Dzul: the estimate theta of the hover collective)
    ("u_step", CONCAT),        # (m_total,) command resolution, e.g. 1 us for servo pulse widths (0 = continuous)
    # steady-state Kalman filters (fleet.estimator, designs.estimation), per vehicle, deviations from trim:
    ("est_on", CONCAT),        # (N,) bool: the vehicle's controller feeds back its estimate instead of Y
    ("est_xoff", OFFSETS), ("est_uoff", OFFSETS),  # (N+1,) int64 offsets of each vehicle's states / inputs
    ("est_Ad", PADDED), ("est_Bd", PADDED),  # (N, nmax, nmax), (N, nmax, mmax) ZOH design model at the period
    ("est_M", PADDED),         # (N, nmax, ymax) measurement-update gain
    ("est_meas", PADDED),      # (N, ymax) int64 measured states (vehicle-local indices)
    ("est_ny", CONCAT),        # (N,) int64 number of measured states
    ("est_x", CONCAT),         # (n_total,) mutable a priori estimate xh[k|k-1]
])

#: Plant.code of a vehicle flown as its linear design model, x' = A (x - x0) + B (u - u0) (written out in
#: ``fleet_deriv``); the registered vehicle types have the codes 1, 2, ... (:func:`fleet.sim.dispatch.kernel_codes`)
LINEAR = 0

#: Controller.law of a vehicle that flies the matrix law alone; the laws with a kernel have the codes
#: 1, 2, ... of :func:`fleet.laws.law_codes`
LAW_MATRIX = 0


@numba.njit(cache=True, error_model="numpy", inline="always")
def _karnopp(S, dS, vel, static, coulomb, viscous, dt):
    """Karnopp stick-slip friction on one axis (accelerations in rad/s^2).

    Sticking (|v| below 1e-4 rad/s and the driving acceleration below the static level)
    drives the rate to zero with a time constant of two integration steps.
    """
    v = S[vel]
    a = dS[vel]
    if abs(v) < 1e-4:
        if abs(a) <= static:
            dS[vel] = -v / (2.0 * dt)
        else:
            dS[vel] = a - math.copysign(coulomb, a)
    else:
        dS[vel] = a - math.copysign(coulomb, v) - viscous * v


def plant_workspace(S: np.ndarray, ucmd: np.ndarray) -> np.ndarray:
    """Scratch memory for ``plant_advance`` (:mod:`fleet.sim.plant_template`)."""
    return np.empty((5, S.shape[0] + ucmd.shape[0]))


@numba.njit(cache=True, error_model="numpy", inline="always")
def measure(S, noise, qstep, Y):
    """Measured states: truth + noise, then encoder quantisation (qstep > 0), into Y."""
    for j in range(Y.shape[0]):
        y = S[j] + noise[j]
        if qstep[j] > 0.0:
            y = np.round(y / qstep[j]) * qstep[j]
        Y[j] = y


@numba.njit(cache=True, error_model="numpy", inline="always")
def sense(sensor, S, noise):
    """The sense step of a tick: this tick's measurement into the delay ring, and the delayed one out.

    ``measure`` (truth + noise, quantised), then every state ``diff_rate[q]`` is replaced by
    the backward difference ``(y_a[k] - y_a[k-1]) / Ts`` of the measured (noisy, quantised) state
    ``a = diff_of[q]``, as an encoder-only rig differentiates its angles (``plant.rates: difference``). Returns the measurement
    of ``depth - 1`` ticks ago (a view into the ring, valid until the next :func:`sensor_shift`).
    Calling it twice in one tick gives the same row: the tick ends with :func:`sensor_shift`.
    """
    head = sensor.head[0]
    row = sensor.ybuf[head]
    measure(S, noise, sensor.qstep, row)
    for q in range(sensor.diff_rate.shape[0]):
        a = sensor.diff_of[q]
        row[sensor.diff_rate[q]] = (row[a] - sensor.last[a]) / sensor.Ts
    return sensor.ybuf[(head + 1) % sensor.ybuf.shape[0]]


@numba.njit(cache=True, error_model="numpy", inline="always")
def sensor_shift(sensor):
    """End of a tick: this tick's differenced states become the previous ones, the ring moves by one row."""
    head = sensor.head[0]
    for q in range(sensor.diff_of.shape[0]):
        sensor.last[sensor.diff_of[q]] = sensor.ybuf[head, sensor.diff_of[q]]
    sensor.head[0] = (head + 1) % sensor.ybuf.shape[0]


@numba.njit(cache=True, error_model="numpy")
def sensor_reset(sensor, S):
    """Fill the ring with the noise-free measurement of S (the rig at rest before its first tick):
    measured states quantised, differenced rates 0 (no earlier sample to difference)."""
    row = sensor.ybuf[0]
    measure(S, np.zeros(row.shape[0]), sensor.qstep, row)
    for q in range(sensor.diff_rate.shape[0]):
        row[sensor.diff_rate[q]] = 0.0
    for d in range(1, sensor.ybuf.shape[0]):
        sensor.ybuf[d] = row
    sensor.last[:] = row
    sensor.head[0] = 0


@numba.njit(cache=True, error_model="numpy")
def hold_integrals(xi, xi_before):
    """Copy the integral states into ``xi_before`` before the control step updates them: what the logs
    and the agents' command messages record for the tick."""
    for k in range(xi.shape[0]):
        xi_before[k] = xi[k]


@numba.njit(cache=True, error_model="numpy", inline="always")
def _csr_matvec(ptr, idx, val, v, out):
    for r in range(ptr.shape[0] - 1):
        s = 0.0
        for k in range(ptr[r], ptr[r + 1]):
            s += val[k] * v[idx[k]]
        out[r] = s


@numba.njit(cache=True, error_model="numpy")
def _estimate(ctrl, Y, Yh, post):
    """Measurement update of every filter: est_x becomes xh[k|k] and Yh = x0 + xh[k|k] for the
    vehicles with one (``post`` is scratch of length n_total)."""
    for i in range(ctrl.est_on.shape[0]):
        if not ctrl.est_on[i]:
            continue
        a, b = ctrl.est_xoff[i], ctrl.est_xoff[i + 1]
        for r in range(b - a):
            s = ctrl.est_x[a + r]
            for q in range(ctrl.est_ny[i]):
                j = a + ctrl.est_meas[i, q]
                s += ctrl.est_M[i, r, q] * ((Y[j] - ctrl.x0[j]) - ctrl.est_x[j])
            post[a + r] = s
        for j in range(a, b):
            ctrl.est_x[j] = post[j]
            Yh[j] = ctrl.x0[j] + post[j]


@numba.njit(cache=True, error_model="numpy")
def _predict(ctrl, u, prior):
    """Time update of every filter with the command sent: est_x = Ad xh[k|k] + Bd (u - u0) = xh[k+1|k]
    (``prior`` is scratch of length n_total)."""
    for i in range(ctrl.est_on.shape[0]):
        if not ctrl.est_on[i]:
            continue
        a, b = ctrl.est_xoff[i], ctrl.est_xoff[i + 1]
        c, d = ctrl.est_uoff[i], ctrl.est_uoff[i + 1]
        for r in range(b - a):
            s = 0.0
            for q in range(b - a):
                s += ctrl.est_Ad[i, r, q] * ctrl.est_x[a + q]
            for q in range(d - c):
                s += ctrl.est_Bd[i, r, q] * (u[c + q] - ctrl.u0[c + q])
            prior[a + r] = s
        for j in range(a, b):
            ctrl.est_x[j] = prior[j]


def control_workspace(ctrl: Controller) -> np.ndarray:
    """Scratch memory for :func:`control_step`."""
    return np.empty(3 * ctrl.aug_of_x.shape[0] + 3 * ctrl.zidx.shape[0])
