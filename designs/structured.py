"""Structured LQ: minimise J(K) = trace(P X0) over gains K with a fixed 0/1 sparsity mask.

Continuous (Acl = A - B K):  Acl' P + P Acl + Q + K'RK = 0,   Acl L + L Acl' + X0 = 0
Discrete:                    P = Acl' P Acl + Q + K'RK,       L = Acl L Acl' + X0

Exact gradient ``grad J = 2 Y L`` with ``Y = R K - B'P`` (continuous) or
``Y = R K - B'P Acl`` (discrete), projected onto the mask. The exact Hessian action on a
direction D needs the first-order changes of P and L, two more Lyapunov solves with the
same Acl (so the Schur factorisations are reused):

    dP:  Lyapunov(Acl', D'Y + Y'D)       dL:  Lyapunov(Acl, -(B D L + L D'B'))   [discrete: B D L Acl' + Acl L D'B']
    H[D] = 2 (R~ D - B' dP A~) L + 2 Y dL,   R~ = R, A~ = I (continuous);  R~ = R + B'PB, A~ = Acl (discrete)

The minimiser is a line-search Newton-CG method (Nocedal & Wright, Algorithm 7.1):
preconditioned truncated CG on the masked Newton system, preconditioned with the
Gauss-Newton block ``D -> 2 R~ D L`` restricted to each group of input rows sharing one
support pattern (for a block-diagonal mask this is the Anderson-Moore/Levine-Athans
step); backtracking (Armijo) rejects every step whose closed loop is not stable.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import scipy.linalg

from .errors import DesignError
from .lyapunov import LyapunovSolver

ARMIJO = 1e-4
MIN_STEP = 1e-12


@dataclass
class StructuredResult:
    """Outcome of :func:`minimise`: final gain, its cost matrix P, cost, stationarity and Lyapunov block count."""

    K: np.ndarray
    P: np.ndarray
    cost: float
    gradient_norm: float
    iterations: int
    eigenvalues: np.ndarray
    blocks: int


class _Point:
    """Closed loop of one gain: Lyapunov solver, P, cost; L and gradient on demand."""

    def __init__(self, prob: "StructuredLQ", K: np.ndarray):
        self.prob, self.K = prob, K
        self.Acl = prob.A - prob.B @ K
        self.lyap = LyapunovSolver(self.Acl, prob.discrete, prob.groups, prob.structure)
        self.stable = self.lyap.stable
        if self.stable:
            self.P = self.lyap.solve(prob.Q + K.T @ prob.R @ K, transpose=True)
            self.cost = float(np.sum(self.P * prob.X0))
            self.stable = np.isfinite(self.cost)
        self._grad = None

    def gradient(self) -> np.ndarray:
        if self._grad is None:
            prob = self.prob
            self.L = self.lyap.solve(prob.X0)
            BtP = prob.B.T @ self.P
            self.Y = prob.R @ self.K - (BtP @ self.Acl if prob.discrete else BtP)
            self.Rt = prob.R + BtP @ prob.B if prob.discrete else prob.R
            self._grad = 2.0 * (self.Y @ self.L) * prob.mask
        return self._grad


class StructuredLQ:
    """The structured problem of one (A, B, Q, R, X0, mask); ``groups`` partition the states for the block solver."""

    def __init__(self, A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, X0: np.ndarray,
                 mask: np.ndarray, discrete: bool, groups: Sequence[np.ndarray] | None = None,
                 structure: str = "auto"):
        self.A, self.B, self.Q, self.R, self.X0 = A, B, Q, R, X0
        self.mask = mask.astype(float)
        self.discrete, self.groups, self.structure = discrete, groups, structure
        patterns: dict[bytes, list[int]] = {}
        for row in range(mask.shape[0]):
            patterns.setdefault(mask[row].astype(bool).tobytes(), []).append(row)
        self._row_groups = [(np.array(rows), np.flatnonzero(mask[rows[0]])) for rows in patterns.values()]

    def point(self, K: np.ndarray) -> _Point:
        return _Point(self, K)

    def hessp(self, pt: _Point, D: np.ndarray) -> np.ndarray:
        """Exact Hessian of J (restricted to the mask) applied to a masked direction D."""
        pt.gradient()
        B = self.B
        dP = pt.lyap.solve(D.T @ pt.Y + pt.Y.T @ D, transpose=True)
        BDL = B @ D @ pt.L
        if self.discrete:
            BDL = BDL @ pt.Acl.T
            H = 2.0 * (pt.Rt @ D - B.T @ dP @ pt.Acl) @ pt.L
        else:
            H = 2.0 * (pt.Rt @ D - B.T @ dP) @ pt.L
        dL = pt.lyap.solve(-(BDL + BDL.T))
        return (H + 2.0 * pt.Y @ dL) * self.mask

    def preconditioner(self, pt: _Point):
        """Inverse of the Gauss-Newton block ``D -> 2 R~ D L`` per row group (SPD on the mask)."""
        pt.gradient()
        factors = []
        for rows, cols in self._row_groups:
            if cols.size == 0:
                continue
            Lg = pt.L[np.ix_(cols, cols)]
            Lg = Lg + 1e-14 * np.trace(Lg) * np.eye(cols.size)
            factors.append((rows, cols, scipy.linalg.cho_factor(pt.Rt[np.ix_(rows, rows)]),
                            scipy.linalg.cho_factor(Lg)))

        def apply(G: np.ndarray) -> np.ndarray:
            out = np.zeros_like(G)
            for rows, cols, fr, fl in factors:
                X = scipy.linalg.cho_solve(fr, G[np.ix_(rows, cols)])
                out[np.ix_(rows, cols)] = 0.5 * scipy.linalg.cho_solve(fl, X.T).T
            return out

        return apply


#: progress callback: (iteration, cost J, relative gradient norm ||P_mask grad J|| / J, seconds so far)
Progress = Callable[[int, float, float, float], None]


def minimise(prob: StructuredLQ, K0: np.ndarray, tol: float = 1e-6, max_iter: int = 100,
             time_limit: float | None = None, progress: Progress | None = None) -> StructuredResult:
    """Newton-CG from the stabilising ``K0`` until ``||P_mask grad J||_F <= tol * J``.

    ``progress`` is called once per Newton iteration; ``time_limit`` (s) bounds the work.
    Raises :class:`DesignError` if K0 is not stabilising, the tolerance is not reached within
    ``max_iter`` Newton steps, or the time limit passes first.
    """
    t0 = time.perf_counter()
    K = K0 * prob.mask
    if np.any(K != K0):
        raise DesignError("start gain has non-zero entries outside the mask")
    pt = prob.point(K)
    if not pt.stable:
        raise DesignError("start gain does not stabilise the closed loop")
    n_free = int(prob.mask.sum())
    for iteration in range(max_iter + 1):
        g = pt.gradient()
        gnorm = float(np.linalg.norm(g))
        if gnorm <= tol * pt.cost:
            return StructuredResult(pt.K, pt.P, pt.cost, gnorm, iteration, pt.lyap.eigenvalues,
                                    pt.lyap.n_blocks)
        if iteration == max_iter:
            break
        relative = gnorm / pt.cost
        elapsed = time.perf_counter() - t0
        if progress is not None:
            progress(iteration, pt.cost, relative, elapsed)
        if time_limit is not None and elapsed > time_limit:
            raise DesignError(f"structured design stopped at its time limit of {time_limit:g} s after {iteration} "
                              f"iterations, relative gradient norm {relative:.3g} (tolerance {tol:g}); raise "
                              "design.time_limit, or start from a better gain")
        # forcing term: superlinear sqrt rule, but no more accuracy than the stopping test needs
        eta = max(min(0.5, np.sqrt(relative)), 0.1 * tol / relative)
        d = _newton_direction(prob, pt, g, eta=eta, max_cg=min(n_free, 200))
        slope = float(np.sum(g * d))
        step = 1.0
        while True:
            trial = prob.point(pt.K + step * d)
            if trial.stable and trial.cost <= pt.cost + ARMIJO * step * slope:
                pt = trial
                break
            step *= 0.5
            if step < MIN_STEP:
                raise DesignError(f"structured design stalled at relative gradient norm {gnorm / pt.cost:.3g} "
                                  f"(tolerance {tol:g}) after {iteration} iterations: no descent step found")
    raise DesignError(f"structured design did not converge in {max_iter} iterations: relative gradient norm "
                      f"{gnorm / pt.cost:.3g} > tolerance {tol:g}")


def _newton_direction(prob: StructuredLQ, pt: _Point, g: np.ndarray, eta: float, max_cg: int) -> np.ndarray:
    """Preconditioned truncated CG on H d = -g; stops at negative curvature (Nocedal & Wright Alg 7.1)."""
    precond = prob.preconditioner(pt)
    x = np.zeros_like(g)
    r = g.copy()
    z = precond(r)
    p = -z
    rz = float(np.sum(r * z))
    target = eta * np.linalg.norm(g)
    for j in range(max_cg):
        Hp = prob.hessp(pt, p)
        curvature = float(np.sum(p * Hp))
        if curvature <= 0.0:
            return p if j == 0 else x
        alpha = rz / curvature
        x += alpha * p
        r += alpha * Hp
        if np.linalg.norm(r) <= target:
            break
        z = precond(r)
        rz, rz_old = float(np.sum(r * z)), rz
        p = -z + (rz / rz_old) * p
    return x
