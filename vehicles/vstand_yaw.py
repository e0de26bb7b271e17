"""Small helicopter on a vertical flying stand: altitude and yaw.

Dzul, Lozano & Castillo, "Adaptive Altitude Control for a Small Helicopter in a Vertical
Flying Stand", 42nd IEEE CDC 2003, section II. With the main-rotor speed nearly constant
(1550 rpm) the Lagrangian model (eq 1) reduces to (eqs 8-9)

    z''   = k1 u1 - k2                                (eq 8, from eq 6: m z'' = c8 Omega^2 u1 - m g)
    psi'' = k3 u2 - k4 psi' - k5 u1 - k6               (eq 9, from eq 7)

``-k4 psi'`` is the helicopter's own yaw-rate gyro loop (paper section II and IV-A);
``k5 u1 + k6`` is the main-rotor torque reaction the tail rotor must cancel.
Neither z nor psi appears on the right-hand side, so any (z0, psi0) is an equilibrium
with u1 = k2/k1 and u2 = (k5 u1 + k6)/k3.
A controller whose hover estimate differs from k2/k1 holds the stand elsewhere: Dzul's
non-adaptive law u1 = theta0 - alpha2 (z - z_d) at z - z_d = (theta0 - k2/k1)/alpha2 (-0.248 m
for theta0 = 1.6, k1 = 6.05, alpha2 = 0.08); an experiment starts there from hover with
``fleet[i].initial`` (experiments/dzul2003_adaptive_altitude.yaml).

The paper gives no unit for u1 ("the blades collective pitch angle") and u2 (tail-rotor
collective); both are the commands the PC's D/A card applies to the transmitter's stick
potentiometers (section IV-A), so helilab treats them as normalised commands (unit "1").

State  x = [z, psi, z_dot, psi_dot]   (m, rad, m/s, rad/s)
Input  u = [u1, u2]                   (1, normalised main / tail-rotor collective)
Output z = [z, psi]                   (m, rad)
"""

from __future__ import annotations

import numba
import numpy as np

from .base import ParamArray, ParamSpec, Signal, VehicleType
from .registry import register

# parameter row layout (order of VStandYaw.parameters)
K1, K2, K3, K4, K5, K6 = range(6)


@numba.njit(cache=True, error_model="numpy")
def rhs(x, u, p, dx):
    """Paper eqs 8-9 for one instance; writes x' into dx."""
    dx[0] = x[2]
    dx[1] = x[3]
    dx[2] = p[K1] * u[0] - p[K2]
    dx[3] = p[K3] * u[1] - p[K4] * x[3] - p[K5] * u[0] - p[K6]


@numba.njit(cache=True)
def jac(x, u, p, A, B):
    """Analytic Jacobians of eqs 8-9 (A = df/dx, B = df/du), written in place."""
    A[0, 2] = 1.0
    A[1, 3] = 1.0
    A[3, 3] = -p[K4]
    B[2, 0] = p[K1]
    B[3, 0] = -p[K5]
    B[3, 1] = p[K3]


class VStandYaw(VehicleType):
    name = "vstand_yaw"
    description = "helicopter on a vertical flying stand, altitude and yaw (Dzul, Lozano & Castillo 2003, eqs 8-9)"
    states = (
        Signal("altitude", "m", "z, height on the stand"),
        Signal("yaw", "rad", "psi, heading about the vertical axis"),
        Signal("altitude_rate", "m/s"),
        Signal("yaw_rate", "rad/s"),
    )
    inputs = (
        Signal("u1", "1", "main-rotor collective command (normalised, paper gives no unit)"),
        Signal("u2", "1", "tail-rotor collective command (normalised, paper gives no unit)"),
    )
    outputs = (states[0], states[1])
    output_states = (0, 1)
    absolute_outputs = ("altitude",)  # figures: Dzul et al. plot the height on the stand (1.8 to 2.5 m)
    angle_states = (1,)  # psi: angular encoder; z comes from a linear optical encoder
    rate_of = {2: 0, 3: 1}
    friction_axis = None
    parameters = (
        ParamSpec("k1", "m/s^2", "altitude acceleration per unit u1 (c8 Omega^2 / m)", minimum=0.0),
        ParamSpec("k2", "m/s^2", "gravitational acceleration", minimum=0.0),
        ParamSpec("k3", "rad/s^2", "yaw acceleration per unit u2 (tail-rotor authority)", minimum=0.0),
        ParamSpec("k4", "1/s", "yaw-rate gyro feedback gain", minimum=0.0, exclusive_minimum=False),
        ParamSpec("k5", "rad/s^2", "main-rotor torque reaction per unit u1"),
        ParamSpec("k6", "rad/s^2", "constant main-rotor torque reaction"),
        ParamSpec("z_min", "m", "lowest altitude the stand allows", minimum=None),
        ParamSpec("z_max", "m", "highest altitude the stand allows", minimum=None),
        ParamSpec("z0", "m", "trim altitude", minimum=None),
        ParamSpec("psi0", "rad", "trim yaw", minimum=None),
        ParamSpec("u1_min", "1", "lowest main-rotor collective command", minimum=None),
        ParamSpec("u1_max", "1", "highest main-rotor collective command", minimum=None),
        ParamSpec("u2_min", "1", "lowest tail-rotor collective command", minimum=None),
        ParamSpec("u2_max", "1", "highest tail-rotor collective command", minimum=None),
    )
    default_param_set = "vstand_yaw-dzul2003"
    #: rig safety defaults (display units of fleet.bus.safety); descent: altitude down to the bottom stop
    safety_defaults = {
        "envelope": {"altitude": [1.75, 2.55], "altitude_rate": [-1.0, 1.0], "yaw_rate": [-200.0, 200.0]},
        "inputs": {"u1": [0.0, 10.0], "u2": [0.0, 10.0]},
        "landing": 1.8, "descent_rate": 0.1, "off_inputs": [0.0, 0.0], "descent_weights": [[100, 10, 10, 1], 1.0],
        "rest": 1.8, "rest_tolerance": 0.03, "rest_rate": 0.05, "airborne_tolerance": 0.01,  # the bottom stop
    }
    rhs = staticmethod(rhs)
    jac = staticmethod(jac)

    @staticmethod
    def hover_inputs(params: ParamArray) -> tuple[np.ndarray, np.ndarray]:
        """Inputs that hold z and psi still: u1 = k2/k1 (eq 8), u2 = (k5 u1 + k6)/k3 (eq 9)."""
        u1 = params["k2"] / params["k1"]
        u2 = (params["k5"] * u1 + params["k6"]) / params["k3"]
        return u1, u2

    def check_physical(self, params: ParamArray) -> list[tuple[int, str, str]]:
        problems = []
        u1, u2 = self.hover_inputs(params)
        for i in range(len(params)):
            row = params.row(i)
            if row["z_min"] >= row["z_max"]:
                problems.append((i, "z_min", f"must be < z_max = {row['z_max']:g} m, got {row['z_min']:g} m"))
            elif not row["z_min"] <= row["z0"] <= row["z_max"]:
                problems.append((i, "z0", f"trim altitude {row['z0']:g} m is outside the stand's range "
                                 f"[{row['z_min']:g}, {row['z_max']:g}] m"))
            elif row["u1_min"] >= row["u1_max"]:
                problems.append((i, "u1_min", f"must be < u1_max = {row['u1_max']:g}, got {row['u1_min']:g}"))
            elif row["u2_min"] >= row["u2_max"]:
                problems.append((i, "u2_min", f"must be < u2_max = {row['u2_max']:g}, got {row['u2_min']:g}"))
            elif not row["u1_min"] < u1[i] < row["u1_max"]:
                problems.append((i, "k1", f"impossible hover: k1 u1 = k2 needs u1 = k2/k1 = {u1[i]:.4g}, outside "
                                 f"[{row['u1_min']:g}, {row['u1_max']:g}]"))
            elif not row["u2_min"] < u2[i] < row["u2_max"]:
                problems.append((i, "k3", f"yaw cannot be held: cancelling the main-rotor torque needs "
                                 f"u2 = (k5 u1 + k6)/k3 = {u2[i]:.4g}, outside [{row['u2_min']:g}, {row['u2_max']:g}]"))
        return problems

    def trim(self, params: ParamArray) -> tuple[np.ndarray, np.ndarray]:
        """Hover at (z0, psi0) with zero rates: u1 = k2/k1, u2 = (k5 u1 + k6)/k3."""
        N = len(params)
        x0 = np.zeros((N, self.n))
        x0[:, 0] = params["z0"]
        x0[:, 1] = params["psi0"]
        return x0, np.column_stack(self.hover_inputs(params))

    def input_limits(self, params: ParamArray) -> tuple[np.ndarray, np.ndarray]:
        lo = np.column_stack([params["u1_min"], params["u2_min"]])
        hi = np.column_stack([params["u1_max"], params["u2_max"]])
        return lo, hi

    def height_limits(self, params: ParamArray) -> tuple[np.ndarray, np.ndarray]:
        """The stand's altitude range (z_min (N,), z_max (N,)) in m; not enforced by ``rhs``."""
        return params["z_min"].copy(), params["z_max"].copy()


VSTAND_YAW = register(VStandYaw())
