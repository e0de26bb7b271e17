"""LMI initialiser for the block-diagonal (decentralized) gain, with a certified cost bound.

With a block-diagonal Lyapunov matrix ``X = diag(X_i)`` and ``Y = diag(Y_i)`` (one block per
vehicle), ``K = Y X^-1`` is block-diagonal. The convex problem (cvxpy, Clarabel)

    minimise  trace(Q X) + trace(W)
    subject   [[W, R^1/2 Y], [Y' R^1/2, X]] >= 0,  X >= eps I,  and
              continuous:  A X + X A' - B Y - Y'B' + X0 <= 0
              discrete:    [[X - X0, A X - B Y], [(A X - B Y)', X]] >= 0

gives a stabilising K with ``L <= X`` (L the state covariance of the closed loop), hence
the guaranteed cost ``J(K) = trace((Q + K'RK) L) <= trace(Q X) + trace(W)``. The Lyapunov
function ``x' X^-1 x`` certifies stability. Meant for small fleets (the SDP grows as n_aug^2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .augment import AugmentedSystem
from .errors import DesignError

EPS = 1e-6


@dataclass
class LmiGain:
    """Block-diagonal stabilising gain and its certified cost bound ``J(K) <= bound``."""

    K: np.ndarray
    bound: float
    solver: str


def lmi_gain(system: AugmentedSystem, Q: np.ndarray, R: np.ndarray, X0: np.ndarray) -> LmiGain:
    """Solve the LMI of the module docstring for ``system`` (continuous or discrete)."""
    try:
        import cvxpy as cp
    except ImportError:
        raise DesignError("the LMI start needs cvxpy: pip install 'helilab[lmi]'") from None

    A, B = system.A, system.B
    n, m = B.shape
    X_blocks = [cp.Variable((s.stop - s.start, s.stop - s.start), symmetric=True) for s in system.state_slices]
    Y_blocks = [cp.Variable((u.stop - u.start, s.stop - s.start)) for s, u in
                zip(system.state_slices, system.input_slices)]
    X, Y = cp.bmat(_block_diag(X_blocks)), cp.bmat(_block_diag(Y_blocks))
    W = cp.Variable((m, m), symmetric=True)
    Rh = np.real(scipy.linalg.sqrtm(R))
    constraints = [cp.bmat([[W, Rh @ Y], [(Rh @ Y).T, X]]) >> 0, X >> EPS * np.eye(n)]
    if system.sample_period is None:
        constraints.append(A @ X + X @ A.T - B @ Y - (B @ Y).T + X0 << 0)
    else:
        M = A @ X - B @ Y
        constraints.append(cp.bmat([[X - X0, M], [M.T, X]]) >> 0)
    problem = cp.Problem(cp.Minimize(cp.trace(Q @ X) + cp.trace(W)), constraints)
    try:
        problem.solve(solver=cp.CLARABEL)
    except cp.SolverError as exc:
        raise DesignError(f"LMI initialiser: solver failed ({exc})") from None
    if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        raise DesignError(f"LMI initialiser: no block-diagonal Lyapunov certificate found (status {problem.status})")
    K = np.zeros((m, n))
    for s, u, Xi, Yi in zip(system.state_slices, system.input_slices, X_blocks, Y_blocks):
        K[u, s] = np.linalg.solve(Xi.value.T, Yi.value.T).T  # K_i = Y_i X_i^-1
    return LmiGain(K, float(problem.value), f"cvxpy/Clarabel LMI ({problem.status})")


def _block_diag(blocks: list) -> list[list]:
    """Nested list for cp.bmat with ``blocks`` on the diagonal and zeros elsewhere."""
    import cvxpy as cp

    N = len(blocks)
    return [[blocks[i] if i == j else cp.Constant(np.zeros((blocks[i].shape[0], blocks[j].shape[1])))
             for j in range(N)] for i in range(N)]
