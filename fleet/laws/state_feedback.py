"""State feedback on the vehicle's own linearisation: ``u = u0 - K (x - x0) + F c``.

Pallett & Ahmad section 4.1: pole placement with the throttle on chosen states only (4.1.2.1),
or LQ (4.1.3.1); continuous designs run digitally unless ``discrete`` asks for dlqr at the
control period. F = the gains on the output states (:func:`designs.regulators.setpoint_feedforward`),
c the vehicle's command from the topology.
"""

from __future__ import annotations

from typing import Literal, Union

from pydantic import Field

from ..config.base import Matrix, Spec, Vector
from . import Law, LawTarget, register

ScalarOrWeight = Union[float, Vector, Matrix]


class PolePlacementSpec(Spec):
    """``{type: state_feedback, design: pole_placement, poles: [...]}`` (poles in 1/s)."""

    type: Literal["state_feedback"] = "state_feedback"
    design: Literal["pole_placement"] = "pole_placement"
    poles: Vector
    throttle_states: list[str] | None = None
    throttle_gains: Vector | None = None


class LQSpec(Spec):
    """``{type: state_feedback, design: lq, Q: ..., R: ...}`` (SI units of states and inputs)."""

    type: Literal["state_feedback"] = "state_feedback"
    design: Literal["lq"] = "lq"
    Q: ScalarOrWeight
    R: ScalarOrWeight
    discrete: bool = Field(False, description="dlqr at the control period instead of a continuous design")


def build(t: LawTarget) -> None:
    from designs import pole_placement, regulators

    spec = t.spec
    if isinstance(spec, PolePlacementSpec):
        Ki = pole_placement.pole_placement_gain(t.model, spec.poles, spec.throttle_states, throttle_gains=spec.throttle_gains)
    else:
        Ki = regulators.lq_regulator_gain(t.model, spec.Q, spec.R, t.control_period if spec.discrete else None)
    t.K[t.rows, t.cols] = Ki
    t.laws.F[t.rows, t.fcols] = regulators.setpoint_feedforward(t.model, Ki, None)


register(Law("state_feedback", {"state_feedback/pole_placement": PolePlacementSpec, "state_feedback/lq": LQSpec},
             build, variant_key="design"))
