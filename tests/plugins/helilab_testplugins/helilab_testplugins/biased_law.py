"""LQ state feedback plus a constant bias on every input, added by the law's own kernel."""

from typing import Literal

import numba

from fleet.config.base import Spec
from fleet.laws import Law, law_codes, register


class BiasedSpec(Spec):
    type: Literal["biased_lq"] = "biased_lq"
    Q: float
    R: float
    bias: float = 0.0


def build(t):
    from designs import regulators

    Ki = regulators.lq_regulator_gain(t.model, t.spec.Q, t.spec.R, None)
    t.K[t.rows, t.cols] = Ki
    t.laws.F[t.rows, t.fcols] = regulators.setpoint_feedforward(t.model, Ki, None)
    t.laws.law[t.index] = law_codes()["biased_lq"]
    t.laws.params[t.index, 0] = t.spec.bias


@numba.njit(cache=True, error_model="numpy")
def bias_kernel(ctrl, i, Y, c, Ts, u):
    for j in range(ctrl.owner_u.shape[0]):
        if ctrl.owner_u[j] == i:
            u[j] += ctrl.law_par[i, 0]


register(Law("biased_lq", {"biased_lq": BiasedSpec}, build, kernel=__name__ + ":bias_kernel", kernel_params=1))
