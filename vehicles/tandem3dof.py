"""3-DOF tandem-rotor laboratory helicopter (elevation, pitch, travel).

Liu & Nowotny, "Coordinated Tracking Control of Multiple Laboratory Helicopters",
section II: point-mass model, propeller force F = K_f V (eq 1), nonlinear equations
(eqs 2-4) and their linearisation at eps = theta = lambda = 0 (eqs 5-9, Table 2).

    J_eps    eps''    = K_f l_a cos(theta) (V_f + V_b) - g (m_h l_a - m_w l_w) cos(eps)   (eq 2)
    J_theta  theta''  = K_f l_h (V_f - V_b)                                             (eq 3)
    J_lambda lambda'' = -K_f l_a sin(theta) (V_f + V_b) / cos(eps)                       (eq 4)

with J_eps = m_h l_a^2 + m_w l_w^2, J_theta = m_h l_h^2, J_lambda = m_h (l_a^2 + l_h^2) + m_w l_w^2.
A positive pitch gives a negative travel rate (paper section II).

State  x = [eps, theta, lambda, eps_dot, theta_dot, lambda_dot]  (rad, rad/s)
Input  u = [V_f, V_b]                                              (V, motor voltages)
Output z = [eps, lambda]                                           (rad)
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .base import ParamArray, ParamSpec, Signal, VehicleType
from .registry import register

# parameter row layout (order of Tandem3DOF.parameters)
G, M_H, M_W, L_A, L_H, L_W, K_F, V_MIN, V_MAX = range(9)


@numba.njit(cache=True, inline="always")
def _inertias(p):
    j_eps = p[M_H] * p[L_A] ** 2 + p[M_W] * p[L_W] ** 2
    j_theta = p[M_H] * p[L_H] ** 2
    j_lambda = p[M_H] * (p[L_A] ** 2 + p[L_H] ** 2) + p[M_W] * p[L_W] ** 2
    return j_eps, j_theta, j_lambda


@numba.njit(cache=True, error_model="numpy")
def rhs(x, u, p, dx):
    """Paper eqs 2-4 for one instance; writes x' into dx."""
    j_eps, j_theta, j_lambda = _inertias(p)
    s = u[0] + u[1]
    d = u[0] - u[1]
    unbalance = p[M_H] * p[L_A] - p[M_W] * p[L_W]  # m_eff l_a
    dx[0] = x[3]
    dx[1] = x[4]
    dx[2] = x[5]
    dx[3] = (p[K_F] * p[L_A] * math.cos(x[1]) * s - p[G] * unbalance * math.cos(x[0])) / j_eps
    dx[4] = p[K_F] * p[L_H] * d / j_theta
    dx[5] = -p[K_F] * p[L_A] * math.sin(x[1]) * s / (j_lambda * math.cos(x[0]))


@numba.njit(cache=True)
def jac(x, u, p, A, B):
    """Analytic Jacobians of eqs 2-4 (A = df/dx, B = df/du), written in place."""
    j_eps, j_theta, j_lambda = _inertias(p)
    s = u[0] + u[1]
    unbalance = p[M_H] * p[L_A] - p[M_W] * p[L_W]
    ce, se = math.cos(x[0]), math.sin(x[0])
    ct, st = math.cos(x[1]), math.sin(x[1])
    kl = p[K_F] * p[L_A]
    A[0, 3] = 1.0
    A[1, 4] = 1.0
    A[2, 5] = 1.0
    A[3, 0] = p[G] * unbalance * se / j_eps
    A[3, 1] = -kl * st * s / j_eps
    A[5, 0] = -kl * st * s * se / (j_lambda * ce * ce)
    A[5, 1] = -kl * ct * s / (j_lambda * ce)
    B[3, 0] = B[3, 1] = kl * ct / j_eps
    B[4, 0] = p[K_F] * p[L_H] / j_theta
    B[4, 1] = -B[4, 0]
    B[5, 0] = B[5, 1] = -kl * st / (j_lambda * ce)


class Tandem3DOF(VehicleType):
    name = "tandem3dof"
    description = "3-DOF tandem-rotor laboratory helicopter (Quanser type), Liu & Nowotny eqs 2-9"
    states = (
        Signal("elevation", "rad", "eps, arm elevation about the horizontal"),
        Signal("pitch", "rad", "theta, body pitch about the arm"),
        Signal("travel", "rad", "lambda, rotation about the vertical pole"),
        Signal("elevation_rate", "rad/s"),
        Signal("pitch_rate", "rad/s"),
        Signal("travel_rate", "rad/s"),
    )
    inputs = (Signal("V_f", "V", "front motor voltage"), Signal("V_b", "V", "back motor voltage"))
    outputs = (states[0], states[2])
    output_states = (0, 2)
    angle_states = (0, 1, 2)
    rate_of = {3: 0, 4: 1, 5: 2}
    friction_axis = (2, 5)
    parameters = (
        ParamSpec("g", "m/s^2", "gravitational acceleration", minimum=0.0),
        ParamSpec("m_h", "kg", "mass of the helicopter body (both motors)", minimum=0.0),
        ParamSpec("m_w", "kg", "mass of the counterweight", minimum=0.0, exclusive_minimum=False),
        ParamSpec("l_a", "m", "elevation axis to helicopter body", minimum=0.0),
        ParamSpec("l_h", "m", "pitch axis to either motor", minimum=0.0),
        ParamSpec("l_w", "m", "elevation axis to counterweight", minimum=0.0, exclusive_minimum=False),
        ParamSpec("K_f", "N/V", "propeller force constant, F = K_f V", minimum=0.0),
        ParamSpec("V_min", "V", "lowest motor voltage command", minimum=None),
        ParamSpec("V_max", "V", "highest motor voltage command", minimum=None),
    )
    default_param_set = "tandem3dof-liu2006"
    #: rig safety defaults (display units of fleet.bus.safety); descent: elevation down to just above the
    #: table, take-off from the resting angle. No ``inputs`` here: the commanded-input envelope defaults to
    #: the parameter set's own V_min/V_max (+-5 V amplifier input for tandem3dof-liu2006, +-24 V motor volts
    #: for tandem3dof-quanser), so one envelope fits both sets. The resting angle -27.5 deg is Quanser's
    #: (``elev_0 = -27.5*pi/180`` in its setup_lab_heli_3d.m for the 3-DOF Helicopter).
    safety_defaults = {
        "envelope": {"elevation": [-40.0, 45.0], "pitch": [-60.0, 60.0], "elevation_rate": [-150.0, 150.0],
                     "pitch_rate": [-400.0, 400.0], "travel_rate": [-150.0, 150.0]},
        "landing": -25.0, "descent_rate": 15.0, "off_inputs": [0.0, 0.0], "descent_weights": [[100, 50, 10, 10, 1, 10], 1.0],
        "rest": -27.5, "rest_tolerance": 3.0, "rest_rate": 2.0, "airborne_tolerance": 1.0,
    }
    rhs = staticmethod(rhs)
    jac = staticmethod(jac)

    @staticmethod
    def hover_voltage(params: ParamArray) -> np.ndarray:
        """Per-motor voltage that holds eps = theta = 0: K_f (V_f + V_b) = g m_eff (V)."""
        unbalance = params["m_h"] * params["l_a"] - params["m_w"] * params["l_w"]
        return params["g"] * unbalance / (2.0 * params["K_f"] * params["l_a"])

    def check_physical(self, params: ParamArray) -> list[tuple[int, str, str]]:
        problems = []
        v_hover = self.hover_voltage(params)
        for i in range(len(params)):
            row = params.row(i)
            if row["m_w"] * row["l_w"] >= row["m_h"] * row["l_a"]:
                problems.append((i, "m_w", f"counterweight moment m_w l_w = {row['m_w'] * row['l_w']:.4g} kg m is not "
                                 f"below m_h l_a = {row['m_h'] * row['l_a']:.4g} kg m: the body cannot hover at "
                                 "eps = 0 with positive thrust"))
            elif row["V_min"] >= row["V_max"]:
                problems.append((i, "V_min", f"must be < V_max = {row['V_max']:g}, got {row['V_min']:g}"))
            elif not row["V_min"] < v_hover[i] < row["V_max"]:
                problems.append((i, "V_max", f"hover needs {v_hover[i]:.3g} V per motor, outside "
                                 f"[{row['V_min']:g}, {row['V_max']:g}] V"))
        return problems

    def friction_inertia(self, params: ParamArray) -> np.ndarray:
        """J_lambda = m_h (l_a^2 + l_h^2) + m_w l_w^2 about the travel axis (kg m^2)."""
        return params["m_h"] * (params["l_a"] ** 2 + params["l_h"] ** 2) + params["m_w"] * params["l_w"] ** 2

    def trim(self, params: ParamArray) -> tuple[np.ndarray, np.ndarray]:
        """Hover at eps = theta = lambda = 0 (paper's linearisation point)."""
        N = len(params)
        v = self.hover_voltage(params)
        return np.zeros((N, self.n)), np.column_stack([v, v])

    def input_limits(self, params: ParamArray) -> tuple[np.ndarray, np.ndarray]:
        lo = np.column_stack([params["V_min"], params["V_min"]])
        hi = np.column_stack([params["V_max"], params["V_max"]])
        return lo, hi


TANDEM3DOF = register(Tandem3DOF())
