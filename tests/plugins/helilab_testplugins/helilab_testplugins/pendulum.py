"""One-axis pendulum driven by a torque: m l^2 theta'' = tau - m g l sin(theta) - b theta'.

State x = [angle, rate] (rad, rad/s), input u = [torque] (N m), output z = [angle] (rad).
"""

import math

import numba
import numpy as np

from vehicles import register
from vehicles.base import ParamSpec, Signal, VehicleType

M, L, G, B, TAU_MAX, THETA0 = range(6)


@numba.njit(cache=True, error_model="numpy")
def rhs(x, u, p, dx):
    dx[0] = x[1]
    dx[1] = (u[0] - p[M] * p[G] * p[L] * math.sin(x[0]) - p[B] * x[1]) / (p[M] * p[L] ** 2)


@numba.njit(cache=True)
def jac(x, u, p, A, Bu):
    J = p[M] * p[L] ** 2
    A[0, 1] = 1.0
    A[1, 0] = -p[M] * p[G] * p[L] * math.cos(x[0]) / J
    A[1, 1] = -p[B] / J
    Bu[1, 0] = 1.0 / J


class Pendulum(VehicleType):
    name = "pendulum"
    description = "one-axis pendulum driven by a torque (test plugin)"
    states = (Signal("angle", "rad"), Signal("rate", "rad/s"))
    inputs = (Signal("torque", "N m"),)
    outputs = (states[0],)
    output_states = (0,)
    angle_states = (0,)
    parameters = (
        ParamSpec("m", "kg", "bob mass", minimum=0.0),
        ParamSpec("l", "m", "rod length", minimum=0.0),
        ParamSpec("g", "m/s^2", "gravity", minimum=0.0),
        ParamSpec("b", "N m s", "viscous damping", minimum=0.0, exclusive_minimum=False),
        ParamSpec("tau_max", "N m", "torque limit", minimum=0.0),
        ParamSpec("theta0", "rad", "trim angle", minimum=-1.5, maximum=1.5),
    )
    param_sets = {"pendulum-lab": {"m": 0.2, "l": 0.3, "g": 9.81, "b": 0.01, "tau_max": 1.0, "theta0": 0.3}}
    default_param_set = "pendulum-lab"
    safety_defaults = {"envelope": {"angle": [-90.0, 90.0]}, "inputs": {"torque": [-1.0, 1.0]},
                       "landing": 0.0, "descent_rate": 30.0, "off_inputs": [0.0], "descent_weights": [[10, 1], 1.0]}
    rhs = staticmethod(rhs)
    jac = staticmethod(jac)

    def check_physical(self, params):
        return [(i, "tau_max", "cannot hold the trim angle")
                for i in range(len(params))
                if abs(self.trim(params.take([i]))[1][0, 0]) >= params["tau_max"][i]]

    def trim(self, params):
        x0 = np.column_stack([params["theta0"], np.zeros(len(params))])
        u0 = (params["m"] * params["g"] * params["l"] * np.sin(params["theta0"]))[:, None]
        return x0, u0

    def input_limits(self, params):
        return -params["tau_max"][:, None], params["tau_max"][:, None]


PENDULUM = register(Pendulum())
