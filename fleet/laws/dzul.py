"""Dzul, Lozano & Castillo's altitude law (adaptive or not) with yaw pole placement after cancelling
the coupling, for ``vstand_yaw`` (kernel :func:`fleet.laws.dzul_kernel.dzul_law`).

Defaults are the paper's section IV values (alpha1, alpha2: altitude pole placement; k7, k8: yaw;
gamma: adaptation rate; theta0 +- delta: the known interval of the hover collective k2/k1;
c1, c2: weights of the gradient rule theta' = -gamma (c1 (z - z_d) + c2 z_dot), paper eq 53,
i.e. 2 x'P b with P = [[., 1], [1, 2]]). The extraction prints alpha1 = 0.01; with it the
paper's own Lyapunov condition (A'P + PA < 0 needs k1 alpha1 > 1/2) fails and the adaptive
loop oscillates with growing amplitude, so helilab uses alpha1 = 0.1 (a lost digit; damping 0.44).
"""

from __future__ import annotations

from typing import Literal

from ..config.base import NonNegative, Spec
from . import Law, LawTarget, law_codes, register


class DzulSpec(Spec):
    """``{type: dzul, adaptive: true|false}`` and optionally the law's constants."""

    type: Literal["dzul"] = "dzul"
    adaptive: bool
    theta0: float = 1.6
    delta: NonNegative = 0.22
    gamma: NonNegative = 0.01
    c1: float = 2.0
    c2: float = 4.0
    alpha1: float = 0.1
    alpha2: float = 0.08
    k7: float = 0.1
    k8: float = 0.1


def build(t: LawTarget) -> None:
    from .dzul_kernel import (DZ_A1, DZ_A2, DZ_ADAPTIVE, DZ_C1, DZ_C2, DZ_DELTA, DZ_GAMMA, DZ_K3, DZ_K4, DZ_K5,
                              DZ_K6, DZ_K7, DZ_K8, DZ_THETA0)

    s, k = t.spec, t.vehicle.design_params  # the controller knows the nominal model
    t.laws.law[t.index] = law_codes()["dzul"]
    row = t.laws.params[t.index]
    row[DZ_ADAPTIVE] = 1.0 if s.adaptive else 0.0
    for index, value in ((DZ_THETA0, s.theta0), (DZ_DELTA, s.delta), (DZ_GAMMA, s.gamma), (DZ_C1, s.c1),
                         (DZ_C2, s.c2), (DZ_A1, s.alpha1), (DZ_A2, s.alpha2), (DZ_K7, s.k7), (DZ_K8, s.k8)):
        row[index] = value
    row[DZ_K3], row[DZ_K4], row[DZ_K5], row[DZ_K6] = k["k3"], k["k4"], k["k5"], k["k6"]
    t.laws.state[t.index] = s.theta0


register(Law("dzul", {"dzul": DzulSpec}, build, vehicle_types=("vstand_yaw",), title="Dzul et al.",
             kernel="fleet.laws.dzul_kernel:dzul_law", kernel_params=14))  # dzul_kernel.PARAMS (not imported
# here: reading an experiment must not import numba; tests/test_own_controllers.py checks they agree)
