"""The outcome of one gain design and its JSON form."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .augment import AugmentedSystem

CONVENTIONS = (
    "Gain convention u = u0 - K x_a: K maps the augmented deviation state to the input deviation. "
    "x_a stacks, per vehicle in state_labels order, the plant state minus its trim x0 and the "
    "integrals of its tracking errors e_i = c_i - z_i (int_e_*), c_i the command of the topology. "
    "continuous: x_a' = A x_a + B (u - u0) + E r; discrete (sample_period Ts in s): "
    "x_a[k+1] = A x_a[k] + B (u[k] - u0) + E r[k], ZOH plant and forward-Euler integrators "
    "xi[k+1] = xi[k] + Ts e[k]. r is the reference in output units. cost = trace(P X0), P the "
    "closed-loop cost matrix of int (x_a'Q x_a + du'R du) dt (continuous) or of the sum over "
    "samples (discrete). eigenvalues of A - B K as [re, im]: 1/s (continuous) or z-plane "
    "(discrete). Units SI as in the vehicle signals (rad, rad/s, error integrals rad s, inputs as "
    "input_labels' vehicles define them, e.g. V)."
)


@dataclass
class Design:
    """A gain ``K`` (``u = u0 - K x_a``) for ``system`` with its cost and diagnostics.

    ``cost = trace(P X0)``; ``iterations``/``gradient_norm`` (Frobenius norm of the gradient
    projected onto ``mask``) are None for the centralized design. ``seconds`` is wall time.
    """

    strategy: str
    system: AugmentedSystem
    Q: np.ndarray
    R: np.ndarray
    X0: np.ndarray
    K: np.ndarray
    mask: np.ndarray
    P: np.ndarray
    cost: float
    eigenvalues: np.ndarray
    iterations: int | None
    gradient_norm: float | None
    solver: str
    seconds: float

    @property
    def time_domain(self) -> str:
        return self.system.time_domain

    @property
    def sample_period(self) -> float | None:
        return self.system.sample_period

    def closed_loop(self):
        """The closed loop of this design's system under its gain as a python-control ``StateSpace``
        (inputs ``r``, outputs ``[z; e]``; :func:`designs.statespace.closed_loop_statespace`)."""
        return self.system.closed_loop(self.K)

    def to_json(self) -> dict:
        """JSON-ready dict (nested lists); keys documented in :data:`CONVENTIONS`."""
        eig = sorted(self.eigenvalues, key=lambda z: (z.real, z.imag))
        return {
            "strategy": self.strategy,
            "state_labels": list(self.system.state_labels),
            "input_labels": list(self.system.input_labels),
            "A": self.system.A.tolist(),
            "B": self.system.B.tolist(),
            "E": self.system.E.tolist(),
            "Q": self.Q.tolist(),
            "R": self.R.tolist(),
            "X0": self.X0.tolist(),
            "K": self.K.tolist(),
            "mask": self.mask.astype(int).tolist(),
            "cost": float(self.cost),
            "eigenvalues": [[float(z.real), float(z.imag)] for z in eig],
            "iterations": self.iterations,
            "gradient_norm": None if self.gradient_norm is None else float(self.gradient_norm),
            "solver": self.solver,
            "seconds": float(self.seconds),
            "time_domain": self.time_domain,
            "sample_period": self.sample_period,
            "conventions": CONVENTIONS,
        }
