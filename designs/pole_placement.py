"""Pole placement for one vehicle's linearisation: ``eig(A - B K)`` at requested poles.

Unconstrained (scipy's ``place_poles``, or Ackermann for poles repeated beyond rank B), or with one
input (the vehicle type's ``throttle_input``) feeding back only chosen states while the other rows
stay exact. Designed after Pallett & Ahmad, Purdue TR-EE 91-35, 1991, section 4.1.1 (the
``vstand_rotor`` vehicle, whose design data live in :mod:`vehicles.vstand_rotor_regulators`).

Sign convention: ``u = u0 - K (x - x0)`` (closed loop A - B K); K in input units per state unit.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import scipy.linalg
import scipy.optimize
import scipy.signal

import vehicles
from vehicles.base import LinearModel

from .errors import DesignError


def _check_poles(poles, n: int) -> np.ndarray:
    p = np.asarray(poles, dtype=complex).ravel()
    if p.size != n:
        raise DesignError(f"need {n} closed-loop poles (one per state), got {p.size}")
    if not np.all(np.isfinite(p)):
        raise DesignError(f"poles must be finite, got {p}")
    if not np.allclose(np.sort_complex(p), np.sort_complex(p.conj()), rtol=1e-9, atol=1e-12):
        raise DesignError(f"complex poles must come in conjugate pairs, got {p}")
    return p


def _pole_error(achieved: np.ndarray, desired: np.ndarray) -> float:
    """Largest |achieved - desired| / max(|desired|, 1) after matching the poles one to one."""
    cost = np.abs(achieved[:, None] - desired[None, :]) / np.maximum(np.abs(desired), 1.0)[None, :]
    rows, cols = scipy.optimize.linear_sum_assignment(cost)
    return float(cost[rows, cols].max())


def _max_multiplicity(p: np.ndarray) -> int:
    scale = np.maximum(np.abs(p), 1.0)
    return int(max(np.sum(np.abs(p - q) <= 1e-9 * scale) for q in p))


def _ackermann(A: np.ndarray, b: np.ndarray, poles: np.ndarray) -> np.ndarray:
    """Single-input gain k (1 x n) with eig(A - b k) = poles (any multiplicities); LinAlgError if uncontrollable."""
    n = A.shape[0]
    # scale the states so that the controllability matrix is well conditioned (units differ widely)
    _, (s, _) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
    As, bs = A * (1.0 / s)[:, None] * s[None, :], b.reshape(n) / s
    C = np.empty((n, n))
    C[:, 0] = bs
    for i in range(1, n):
        C[:, i] = As @ C[:, i - 1]
    coeffs = np.poly(poles).real
    phi = np.zeros((n, n))
    for c in coeffs:  # Horner: phi(As)
        phi = phi @ As + c * np.eye(n)
    if np.linalg.cond(C) > 1e14:
        raise np.linalg.LinAlgError("single-input pair is not controllable")
    y = np.linalg.solve(C.T, np.eye(n)[:, -1])
    ks = y @ phi
    return (ks / s).reshape(1, n)


# ---------------------------------------------------------------- pole placement
def pole_placement_gain(
    model: LinearModel,
    poles: Sequence[complex],
    throttle_states: Sequence[str] | None = None,
    *,
    throttle_gains: Sequence[float] | None = None,
    throttle_input: str | None = None,
    rtol: float = 1e-3,
) -> np.ndarray:
    """State-feedback gain K (m x n, input units per state unit) with eig(A - B K) = ``poles`` (1/s).

    Convention ``u = u0 - K (x - x0)``. The Pallett design (section 4.1.2.1) is
    ``pole_placement_gain(model, PALLETT_POLES, ["rotor_speed"], throttle_gains=PALLETT_THROTTLE_GAINS)``
    (:mod:`vehicles.vstand_rotor_regulators`).

    ``throttle_states`` None: unconstrained placement, ``scipy.signal.place_poles`` (robust YT
    method) when no pole is repeated more than rank(B) times, otherwise Ackermann through the
    single input that achieves the poles with the smallest gain (the other rows are zero).

    ``throttle_states`` a list of state names: the throttle row (input ``throttle_input``, by
    default the vehicle type's ``throttle_input``, e.g. ``u_th`` of ``vstand_rotor``) is zero except
    on these states ("throttle acting on rotor speed only", section 4.1.2.1); the other rows are free.
    The throttle gains on those states are ``throttle_gains`` (same order, input units per state unit)
    or, when None, those of the smallest-norm K (Frobenius, in the model's units) in the family
    of solutions. Given the throttle row, the characteristic polynomial is affine in the
    collective row, so the latter is exact (Ackermann on (A - b_th k_th, b_tc)): the paper's
    "remaining five gains satisfy the five equations". When that pair is not controllable the
    free gains are fitted to the characteristic-polynomial coefficients by least squares.

    The achieved poles are verified (each within ``rtol * max(|p|, 1)`` of its requested pole);
    a ValueError reports the best achieved poles when the structure cannot reach the request.
    """
    A, B = np.asarray(model.A, float), np.asarray(model.B, float)
    n, m = B.shape
    p = _check_poles(poles, n)
    if throttle_states is None:
        if throttle_gains is not None:
            raise DesignError("throttle_gains needs throttle_states (the states the throttle feeds back)")
        return _unconstrained(A, B, p, rtol)

    names = [s.name for s in model.inputs]
    if throttle_input is None:
        throttle_input = vehicles.get_type(model.vehicle).throttle_input
    if throttle_input not in names:
        raise DesignError(f"model {model.vehicle!r} has no throttle input {throttle_input!r} for throttle_states; "
                         f"inputs: {', '.join(names)}")
    thr = names.index(throttle_input)
    state_names = [s.name for s in model.states]
    unknown = [s for s in throttle_states if s not in state_names]
    if unknown:
        raise DesignError(f"unknown state {unknown[0]!r} in throttle_states; states: {', '.join(state_names)}")
    cols = [state_names.index(s) for s in throttle_states]
    if len(set(cols)) != len(cols):
        raise DesignError(f"throttle_states lists a state twice: {list(throttle_states)}")
    rest = [j for j in range(m) if j != thr]
    mask = np.zeros((m, n), dtype=bool)
    mask[thr, cols] = True
    mask[rest, :] = True

    def complete(g: np.ndarray) -> np.ndarray:
        K = np.zeros((m, n))
        K[thr, cols] = g
        A1 = A - B[:, [thr]] @ K[[thr]]
        if not rest:
            return K
        if len(rest) == 1:
            K[rest] = _ackermann(A1, B[:, rest], p)
        else:
            K[rest] = scipy.signal.place_poles(A1, B[:, rest], p).gain_matrix
        return K

    K = None
    if throttle_gains is not None:
        g = np.asarray(throttle_gains, dtype=float).ravel()
        if g.size != len(cols) or not np.all(np.isfinite(g)):
            raise DesignError(f"throttle_gains must be {len(cols)} finite numbers (one per throttle state), got {throttle_gains!r}")
        try:
            K = complete(g)
        except (np.linalg.LinAlgError, ValueError):
            K = None
        if K is not None and _pole_error(np.linalg.eigvals(A - B @ K), p) > rtol:
            K = None
        if K is None:  # the fixed throttle row leaves a mode the other inputs cannot move: fit them
            fixed = np.zeros((m, n))
            fixed[thr, cols] = g
            free = mask.copy()
            free[thr] = False
            K = _fit_coefficients(A, B, p, free, fixed)
    else:
        K = _smallest_structured(A, B, p, cols, complete, rtol)
        if K is None:
            K = _fit_coefficients(A, B, p, mask, np.zeros((m, n)))
    what = f"the throttle feeding back only {list(throttle_states)}"
    if throttle_gains is not None:
        what += f" with gains {list(np.ravel(throttle_gains))}"
    return _verified(A, B, K, p, rtol, what)


def _unconstrained(A: np.ndarray, B: np.ndarray, p: np.ndarray, rtol: float) -> np.ndarray:
    n, m = B.shape
    rank = np.linalg.matrix_rank(B)
    if _max_multiplicity(p) <= rank:
        try:
            K = scipy.signal.place_poles(A, B, p, method="YT").gain_matrix
            return _verified(A, B, K, p, rtol, "unconstrained state feedback")
        except ValueError:
            pass
    best = None
    for j in range(m):  # repeated poles beyond rank(B): one input does it all (exact, any multiplicity)
        try:
            K = np.zeros((m, n))
            K[[j]] = _ackermann(A, B[:, [j]], p)
        except np.linalg.LinAlgError:
            continue
        if _pole_error(np.linalg.eigvals(A - B @ K), p) <= rtol and (best is None or np.linalg.norm(K) < np.linalg.norm(best)):
            best = K
    if best is None:
        best = _fit_coefficients(A, B, p, np.ones((m, n), dtype=bool), np.zeros((m, n)))
    return _verified(A, B, best, p, rtol, "unconstrained state feedback")


def _smallest_structured(A, B, p, cols, complete, rtol) -> np.ndarray | None:
    """Minimise ||K(g)||_F over the throttle gains g, K(g) completed exactly by the other inputs."""
    def ok(g):
        try:
            K = complete(g)
        except (np.linalg.LinAlgError, ValueError):
            return None
        return K if _pole_error(np.linalg.eigvals(A - B @ K), p) <= rtol else None

    g0 = np.zeros(len(cols))
    K0 = ok(g0)
    if K0 is None:
        return None
    if not cols:
        return K0

    def objective(g):
        K = ok(g)
        return np.inf if K is None else float(np.sum(K * K))

    scale = max(1.0, np.linalg.norm(K0)) ** 0.5
    simplex = np.vstack([g0, g0 + scale * np.eye(len(cols))])
    res = scipy.optimize.minimize(objective, g0, method="Nelder-Mead",
                                  options={"initial_simplex": simplex, "xatol": 1e-9, "fatol": 1e-12,
                                           "maxiter": 4000 * len(cols)})
    K = ok(res.x)
    return K if K is not None and np.sum(K * K) <= np.sum(K0 * K0) else K0


def _fit_coefficients(A, B, p, free: np.ndarray, fixed: np.ndarray) -> np.ndarray:
    """Least-squares match of the characteristic polynomial over the free entries of K (several starts)."""
    rho = max(float(np.max(np.abs(p))), 1.0)
    n = A.shape[0]
    weights = rho ** -np.arange(n + 1)
    target = np.poly(p).real * weights

    def gain(k):
        K = fixed.copy()
        K[free] = k
        return K

    def residual(k):
        return (np.poly(np.linalg.eigvals(A - B @ gain(k))).real * weights - target)[1:]

    rng = np.random.default_rng(0)
    best = None
    starts = [np.zeros(int(free.sum()))] + [rng.normal(scale=s, size=int(free.sum())) for s in (1.0, 10.0, 100.0)
                                              for _ in range(3)]
    for k0 in starts:
        res = scipy.optimize.least_squares(residual, k0, method="trf", x_scale="jac", xtol=1e-15, ftol=1e-15,
                                           gtol=1e-15, max_nfev=2000)
        if best is None or res.cost < best.cost:
            best = res
        if best.cost < 1e-20:
            break
    return gain(best.x)


def _verified(A, B, K, p, rtol, what: str) -> np.ndarray:
    achieved = np.linalg.eigvals(A - B @ K)
    err = _pole_error(achieved, p)
    if not (np.all(np.isfinite(K)) and err <= rtol):
        raise DesignError(
            f"poles {_fmt(p)} are not achievable with {what}: best achieved poles {_fmt(achieved)} "
            f"(relative error {err:.3g} > rtol {rtol:g})")
    return K + 0.0  # no negative zeros


def _fmt(p: np.ndarray) -> str:
    p = np.sort_complex(np.asarray(p, dtype=complex))
    return "[" + ", ".join(f"{z.real:.4g}" if abs(z.imag) < 1e-9 * max(abs(z), 1.0) else f"{z:.4g}" for z in p) + "]"
