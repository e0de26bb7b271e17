"""Independent checks of the decentralized optimum: scipy's L-BFGS-B on a
cost written here from scipy's own Lyapunov solver cannot beat it, and scalar cases match their
closed form."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

from designs.structured import StructuredLQ, minimise
from fleet.experiment import load_experiment
from fleet.pipeline import design_strategies, prepare

ROOT = Path(__file__).resolve().parents[1]


def lq_cost_and_gradient(A, B, Q, R, X0, mask, k):
    """J(K) = trace(P X0) and its masked gradient 2 (R K - B'P) L, from scipy's Lyapunov solver."""
    K = np.zeros(mask.shape)
    K[mask] = k
    Acl = A - B @ K
    if np.max(np.linalg.eigvals(Acl).real) >= 0:
        return 1e30, np.zeros_like(k)
    P = scipy.linalg.solve_continuous_lyapunov(Acl.T, -(Q + K.T @ R @ K))
    L = scipy.linalg.solve_continuous_lyapunov(Acl, -X0)
    G = 2 * (R @ K - B.T @ P) @ L
    return float(np.trace(P @ X0)), G[mask]


def test_lbfgsb_from_the_serial_start_finds_no_lower_cost():
    exp = load_experiment(ROOT / "experiments" / "liu2006_elevation_step.yaml")
    prep = prepare(exp)
    d = design_strategies(exp, prep, ["serial", "decentralized"])
    dec, ser = d["decentralized"], d["serial"]
    A, B = dec.system.A, dec.system.B
    mask = dec.mask.astype(bool)
    fun = lambda k: lq_cost_and_gradient(A, B, dec.Q, dec.R, dec.X0, mask, k)  # noqa: E731
    J_dec, _ = fun(dec.K[mask])
    assert J_dec == pytest.approx(dec.cost, rel=1e-8)  # the designs' cost agrees with scipy's Lyapunov solver
    res = scipy.optimize.minimize(fun, ser.K[mask], jac=True, method="L-BFGS-B",
                                  options={"maxiter": 5000, "ftol": 1e-15, "gtol": 1e-10})
    assert res.fun >= J_dec * (1 - 1e-6), f"L-BFGS-B found {res.fun} < {J_dec}"
    assert res.fun <= fun(ser.K[mask])[0]  # it did descend from the serial start


@pytest.mark.parametrize("a, b, q, r", [(1.0, 1.0, 1.0, 1.0), (-2.0, 0.5, 10.0, 0.1), (0.3, 2.0, 4.0, 9.0)])
def test_scalar_structured_lq_equals_the_closed_form(a, b, q, r):
    """x' = a x + b u, J = int q x^2 + r u^2: optimal k = (a + sqrt(a^2 + q b^2 / r)) / b (the scalar
    Riccati solution), whatever the initial covariance."""
    A, B, Q, R, X0 = (np.array([[v]]) for v in (a, b, q, r, 1.0))
    k0 = (a + 1.0) / b + (0.5 if b > 0 else -0.5)  # stabilising: a - b k0 < 0
    prob = StructuredLQ(A, B, Q, R, X0, np.ones((1, 1)), discrete=False)
    res = minimise(prob, np.array([[k0]]), tol=1e-12)
    k_star = (a + math.sqrt(a * a + q * b * b / r)) / b
    assert res.K[0, 0] == pytest.approx(k_star, rel=1e-9)
    assert res.cost == pytest.approx((q + r * k_star**2) / (2 * (b * k_star - a)), rel=1e-9)


def test_decoupled_plants_with_a_diagonal_mask_give_each_scalar_optimum():
    a, b, q, r = np.array([1.0, -0.5]), np.array([2.0, 1.0]), np.array([3.0, 1.0]), np.array([1.0, 0.5])
    prob = StructuredLQ(np.diag(a), np.diag(b), np.diag(q), np.diag(r), np.eye(2), np.eye(2), discrete=False)
    res = minimise(prob, np.diag((a + 2.0) / b), tol=1e-12)
    expected = (a + np.sqrt(a * a + q * b * b / r)) / b
    np.testing.assert_allclose(np.diag(res.K), expected, rtol=1e-9)
    assert res.K[0, 1] == 0.0 and res.K[1, 0] == 0.0
