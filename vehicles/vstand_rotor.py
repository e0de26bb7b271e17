"""Miniature helicopter on a vertical flying stand: height, rotor speed and collective pitch.

Pallett & Ahmad, "Real-Time Helicopter Flight Control: Modelling and Control by
Linearization and Neural Networks", Purdue TR-EE 91-35, 1991. Model of section 2.2 in the
form of section 4.1.1.1 (eqs 4.1.7-4.1.10), X-Cell 50 on a stand limited to the vertical plane:

    z''      = K1 C_T(theta_c) Omega^2 - g - K2 z' - K3 z'|z'| - K4                 (eq 4.1.7)
    C_T      = (sqrt(CT_b + CT_c theta_c) - CT_a)^2                                 (eq 4.1.8)
    Omega'   = K8 (u_th - thr_a0 - thr_a1 Omega - thr_a2 Omega^2) - K7 Omega^2 sin(theta_c)
                                                                   (eq 4.1.9 with eq 2.2.12)
    theta_c'' = K10 (A1 u_tc + A2 - theta_c) - K11 theta_c'                          (eq 4.1.10)

``thr_a0 + thr_a1 Omega + thr_a2 Omega^2`` is the steady-state throttle at zero pitch fitted
in eq 2.2.12 (the paper's K5/K8, K6/K8, -K9/K8). Two deliberate departures, both identical
to the paper at and near its operating point:

* the paper prints ``K3 z'^2``; helilab uses ``K3 z'|z'|`` so that the parasitic drag opposes
  motion in both directions (same for upward motion; derivative ``2 K3 |z'|``);
* eq 4.1.8 holds for positive thrust. With theta_z = (CT_a^2 - CT_b)/CT_c the pitch of
  zero thrust (about 4e-6 rad with the paper's digits) and s = theta_c - theta_z,
  ``C_T = sign(s) (sqrt(CT_a^2 + CT_c |s|) - CT_a)^2``: equal to eq 4.1.8 for theta_c >= theta_z
  and its odd continuation below, i.e. reverse thrust at negative pitch as for the paper's
  straight blades with symmetric (NACA 0012) sections. This keeps the model defined over the
  whole collective servo range: the servo map theta_c = A1 u_tc + A2 reaches -0.155 rad at
  2200 us, where the paper's square root would be of a negative number.

Trim (section 4.1.1.1): the paper chooses theta_c0 and solves x' = 0 for Omega0, u_th0 and
u_tc0; z does not enter the dynamics, so the trim height z0 is free within the stand.

State  x = [z, z_dot, Omega, theta_c, theta_c_dot]  (m, m/s, rad/s, rad, rad/s)
Input  u = [u_th, u_tc]                              (us, throttle / collective servo pulse widths)
Output z = [z]                                       (m)

Height is the only performance output (p = 1 <= m = 2; the paper controls height in hover,
section 4.1); rotor speed and pitch are internal states. At the paper's operating point the
linearisation has eigenvalues 0, -0.100, -1.644, -16.49, -48.51 (paper: 0, -0.10, -1.65,
-16.49, -48.51). The rotor-speed mode -K8 (6.4338 + 2 0.0257 Omega0) - 2 K7 Omega0 sin(theta_c0)
= -1.4718 - 0.1721 differs from the printed -1.65 by 0.4 %, more than the printed rounding; the
trim is Omega0 = 138.009 rad/s, u_th0 = 1614.48 us, u_tc0 = 1318.43 us (paper: 138.01, 1615.18,
1318.84; u_tc0 = (theta_c0 - A2)/A1 is exact with the printed A1, A2, and 1318.84 would need
A2 = 0.54373), i.e. within the 3-4 printed digits of the constants and below the 1 us servo step.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .base import ParamArray, ParamSpec, Signal, VehicleType
from .registry import register

# parameter row layout (order of VStandRotor.parameters)
(G, K1, K2, K3, K4, CT_A, CT_B, CT_C, K7, K8, THR_A0, THR_A1, THR_A2, K10, K11, A1, A2) = range(17)


@numba.njit(cache=True, inline="always")
def _thrust_coefficient(theta, p):
    """C_T(theta) of eq 4.1.8 continued oddly below the zero-thrust pitch, and dC_T/dtheta."""
    a = p[CT_A]
    s = theta - (a * a - p[CT_B]) / p[CT_C]
    root = math.sqrt(a * a + p[CT_C] * abs(s))
    magnitude = (root - a) ** 2
    slope = p[CT_C] * (root - a) / root  # d magnitude / d|s|; even in s
    return (magnitude if s >= 0.0 else -magnitude), slope


@numba.njit(cache=True, error_model="numpy")
def rhs(x, u, p, dx):
    """Paper eqs 4.1.7-4.1.10 for one instance; writes x' into dx."""
    ct, _ = _thrust_coefficient(x[3], p)
    w = x[2]
    dx[0] = x[1]
    dx[1] = p[K1] * ct * w * w - p[G] - p[K2] * x[1] - p[K3] * x[1] * abs(x[1]) - p[K4]
    dx[2] = p[K8] * (u[0] - p[THR_A0] - p[THR_A1] * w - p[THR_A2] * w * w) - p[K7] * w * w * math.sin(x[3])
    dx[3] = x[4]
    dx[4] = p[K10] * (p[A1] * u[1] + p[A2] - x[3]) - p[K11] * x[4]


@numba.njit(cache=True)
def jac(x, u, p, A, B):
    """Analytic Jacobians of eqs 4.1.7-4.1.10 (A = df/dx, B = df/du), written in place."""
    ct, dct = _thrust_coefficient(x[3], p)
    w = x[2]
    A[0, 1] = 1.0
    A[1, 1] = -p[K2] - 2.0 * p[K3] * abs(x[1])
    A[1, 2] = 2.0 * p[K1] * ct * w
    A[1, 3] = p[K1] * dct * w * w
    A[2, 2] = -p[K8] * (p[THR_A1] + 2.0 * p[THR_A2] * w) - 2.0 * p[K7] * w * math.sin(x[3])
    A[2, 3] = -p[K7] * w * w * math.cos(x[3])
    A[3, 4] = 1.0
    A[4, 3] = -p[K10]
    A[4, 4] = -p[K11]
    B[2, 0] = p[K8]
    B[4, 1] = p[K10] * p[A1]


@numba.njit(cache=True)
def _thrust_coefficients(theta, P):
    out = np.empty(theta.shape[0])
    for i in range(theta.shape[0]):
        out[i], _ = _thrust_coefficient(theta[i], P[i])
    return out


class VStandRotor(VehicleType):
    name = "vstand_rotor"
    description = ("miniature helicopter on a vertical stand, height, rotor speed and collective "
                   "(Pallett & Ahmad 1991, eqs 4.1.7-4.1.10)")
    states = (
        Signal("altitude", "m", "z, height on the stand"),
        Signal("altitude_rate", "m/s"),
        Signal("rotor_speed", "rad/s", "Omega, main-rotor speed"),
        Signal("collective", "rad", "theta_c, main-rotor collective pitch"),
        Signal("collective_rate", "rad/s"),
    )
    inputs = (
        Signal("u_th", "us", "throttle servo pulse width (integer microseconds on the rig)"),
        Signal("u_tc", "us", "collective servo pulse width (integer microseconds on the rig)"),
    )
    outputs = (states[0],)
    output_states = (0,)
    absolute_outputs = ("altitude",)  # figures: Pallett & Ahmad plot the height on the stand, 0.75 -> 1.20 m
    angle_states = ()  # height and collective are read by potentiometers, rotor speed by a tachometer
    friction_axis = None
    parameters = (
        ParamSpec("g", "m/s^2", "gravitational acceleration", minimum=0.0),
        ParamSpec("K1", "m", "thrust gain, z'' per C_T Omega^2", minimum=0.0),
        ParamSpec("K2", "1/s", "stand damping", minimum=0.0, exclusive_minimum=False),
        ParamSpec("K3", "1/m", "parasitic drag", minimum=0.0, exclusive_minimum=False),
        ParamSpec("K4", "m/s^2", "constant drag", minimum=0.0, exclusive_minimum=False),
        ParamSpec("CT_a", "1", "thrust coefficient C_T = (sqrt(CT_b + CT_c theta_c) - CT_a)^2: offset",
                  minimum=0.0),
        ParamSpec("CT_b", "1", "thrust coefficient: constant under the square root", minimum=0.0,
                  exclusive_minimum=False),
        ParamSpec("CT_c", "1/rad", "thrust coefficient: pitch slope under the square root", minimum=0.0),
        ParamSpec("K7", "1/rad", "rotor drag from collective, Omega' per Omega^2 sin(theta_c)",
                  minimum=0.0, exclusive_minimum=False),
        ParamSpec("K8", "rad/(s^2 us)", "rotor acceleration per microsecond of throttle", minimum=0.0),
        ParamSpec("thr_a0", "us", "steady-state throttle at zero pitch: constant term (eq 2.2.12)", minimum=None),
        ParamSpec("thr_a1", "us s/rad", "steady-state throttle at zero pitch: Omega term (eq 2.2.12)", minimum=None),
        ParamSpec("thr_a2", "us s^2/rad^2", "steady-state throttle at zero pitch: Omega^2 term (eq 2.2.12)",
                  minimum=None),
        ParamSpec("K10", "1/s^2", "collective servo stiffness", minimum=0.0),
        ParamSpec("K11", "1/s", "collective servo damping", minimum=0.0),
        ParamSpec("A1", "rad/us", "collective servo map theta_c = A1 u_tc + A2: slope", minimum=None),
        ParamSpec("A2", "rad", "collective servo map theta_c = A1 u_tc + A2: offset", minimum=None),
        ParamSpec("theta_c0", "rad", "trim collective pitch (paper: 7.16 deg = 0.125 rad)", minimum=None),
        ParamSpec("z0", "m", "trim height", minimum=None),
        ParamSpec("z_min", "m", "lowest height the stand allows", minimum=None),
        ParamSpec("z_max", "m", "highest height the stand allows", minimum=None),
        ParamSpec("u_th_min", "us", "lowest throttle pulse width", minimum=0.0, exclusive_minimum=False),
        ParamSpec("u_th_max", "us", "highest throttle pulse width", minimum=0.0),
        ParamSpec("u_tc_min", "us", "lowest collective pulse width", minimum=0.0, exclusive_minimum=False),
        ParamSpec("u_tc_max", "us", "highest collective pulse width", minimum=0.0),
    )
    default_param_set = "vstand_rotor-pallett"
    #: rig safety defaults (display units of fleet.bus.safety); descent: height down to the bottom stop
    safety_defaults = {
        # display units: rotor speed is an angular rate, so deg/s (3400-12600 deg/s = 59-220 rad/s)
        "envelope": {"altitude": [0.5, 1.4], "altitude_rate": [-1.5, 1.5], "rotor_speed": [3400.0, 12600.0]},
        "inputs": {"u_th": [1100.0, 2200.0], "u_tc": [1150.0, 2200.0]},
        "landing": 0.55, "descent_rate": 0.1, "off_inputs": [1100.0, 1319.0], "descent_weights": [500.0, 0.25],
        "settle": 5.0, "rest": 0.55, "rest_tolerance": 0.03, "rest_rate": 0.05, "airborne_tolerance": 0.01,
    }
    #: the input a structured pole placement restricts (designs.pole_placement.pole_placement_gain)
    throttle_input = "u_th"
    rhs = staticmethod(rhs)
    jac = staticmethod(jac)

    @staticmethod
    def thrust_coefficient(theta: np.ndarray, params: ParamArray) -> np.ndarray:
        """C_T at collective pitch ``theta`` (rad, shape (N,)) of each instance (eq 4.1.8, continued)."""
        return _thrust_coefficients(np.ascontiguousarray(theta, dtype=float), params.values)

    def hover(self, params: ParamArray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Trim rotor speed Omega0 (rad/s) and servo inputs u_th0, u_tc0 (us) at theta_c0.

        z'' = 0 gives Omega0 = sqrt((g + K4) / (K1 C_T(theta_c0))); Omega' = 0 gives u_th0;
        theta_c'' = 0 gives u_tc0 = (theta_c0 - A2) / A1 (section 4.1.1.1). Omega0 is NaN where
        C_T(theta_c0) <= 0.
        """
        theta = params["theta_c0"]
        ct = self.thrust_coefficient(theta, params)
        with np.errstate(invalid="ignore", divide="ignore"):
            w = np.where(ct > 0.0, np.sqrt((params["g"] + params["K4"]) / (params["K1"] * ct)), np.nan)
            u_th = (params["thr_a0"] + params["thr_a1"] * w + params["thr_a2"] * w ** 2
                    + params["K7"] * w ** 2 * np.sin(theta) / params["K8"])
            u_tc = (theta - params["A2"]) / params["A1"]
        return w, u_th, u_tc

    def check_physical(self, params: ParamArray) -> list[tuple[int, str, str]]:
        problems = []
        w0, u_th0, u_tc0 = self.hover(params)
        for i in range(len(params)):
            row = params.row(i)
            if row["z_min"] >= row["z_max"]:
                problems.append((i, "z_min", f"must be < z_max = {row['z_max']:g} m, got {row['z_min']:g} m"))
            elif not row["z_min"] <= row["z0"] <= row["z_max"]:
                problems.append((i, "z0", f"trim height {row['z0']:g} m is outside the stand's range "
                                 f"[{row['z_min']:g}, {row['z_max']:g}] m"))
            elif row["u_th_min"] >= row["u_th_max"]:
                problems.append((i, "u_th_min", f"must be < u_th_max = {row['u_th_max']:g} us, "
                                 f"got {row['u_th_min']:g} us"))
            elif row["u_tc_min"] >= row["u_tc_max"]:
                problems.append((i, "u_tc_min", f"must be < u_tc_max = {row['u_tc_max']:g} us, "
                                 f"got {row['u_tc_min']:g} us"))
            elif row["A1"] == 0.0:
                problems.append((i, "A1", "must be non-zero: the collective servo would not move the pitch"))
            elif not np.isfinite(w0[i]):
                theta_z = (row["CT_a"] ** 2 - row["CT_b"]) / row["CT_c"]
                problems.append((i, "theta_c0", f"impossible hover: trim pitch {row['theta_c0']:g} rad gives no "
                                 f"positive thrust (C_T = 0 at {theta_z:.4g} rad)"))
            elif not row["u_tc_min"] < u_tc0[i] < row["u_tc_max"]:
                problems.append((i, "theta_c0", f"trim pitch {row['theta_c0']:g} rad needs u_tc = "
                                 f"(theta_c0 - A2)/A1 = {u_tc0[i]:.1f} us, outside the collective servo range "
                                 f"[{row['u_tc_min']:g}, {row['u_tc_max']:g}] us"))
            elif not row["u_th_min"] < u_th0[i] < row["u_th_max"]:
                problems.append((i, "u_th_max", f"impossible hover: Omega0 = {w0[i]:.2f} rad/s needs "
                                 f"u_th = {u_th0[i]:.1f} us, outside the throttle servo range "
                                 f"[{row['u_th_min']:g}, {row['u_th_max']:g}] us"))
        return problems

    def trim(self, params: ParamArray) -> tuple[np.ndarray, np.ndarray]:
        """Hover at z0 with theta_c = theta_c0 and the rotor speed that balances weight and drag."""
        w0, u_th0, u_tc0 = self.hover(params)
        x0 = np.zeros((len(params), self.n))
        x0[:, 0] = params["z0"]
        x0[:, 2] = w0
        x0[:, 3] = params["theta_c0"]
        return x0, np.column_stack([u_th0, u_tc0])

    def input_limits(self, params: ParamArray) -> tuple[np.ndarray, np.ndarray]:
        lo = np.column_stack([params["u_th_min"], params["u_tc_min"]])
        hi = np.column_stack([params["u_th_max"], params["u_tc_max"]])
        return lo, hi

    def height_limits(self, params: ParamArray) -> tuple[np.ndarray, np.ndarray]:
        """The stand's height range (z_min (N,), z_max (N,)) in m; not enforced by ``rhs``."""
        return params["z_min"].copy(), params["z_max"].copy()


VSTAND_ROTOR = register(VStandRotor())
