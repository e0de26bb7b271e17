"""Weights of the LQ cost and the initial-state covariance X0, expanded and validated.

The cost of a gain K (convention ``u = -K x_a``) is ``J(K) = trace(P X0)`` with
``P`` the cost matrix of the closed loop (paper eq 26 averaged over ``x_a(0) ~ X0``).

Accepted forms of Q (sizes ``n_i + p``) and R (sizes ``m_i``):

* the full matrix (``n_aug x n_aug`` / ``m_tot x m_tot``) or its diagonal as a vector;
* one per-vehicle block (matrix or diagonal vector) used for every vehicle;
* a list or tuple with one block per vehicle (matrices or diagonal vectors); a list of N
  array-like items is always read this way.

Per-vehicle blocks give a block-diagonal weight.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import scipy.linalg
from scipy.sparse.csgraph import connected_components

from .augment import AugmentedSystem
from .errors import DesignError

#: relative tolerance of the symmetry and semidefiniteness checks
MATRIX_TOL = 1e-10
#: X0 = "step" adds this multiple of trace(V V')/n_aug times the identity (see :func:`initial_covariance`)
STEP_REGULARISATION = 0.3


def state_weight(aug: AugmentedSystem, Q) -> np.ndarray:
    """Q on the augmented state, symmetric positive semidefinite."""
    sizes = [s.stop - s.start for s in aug.state_slices]
    Q = _expand(Q, sizes, aug, "Q", lambda i: f"{aug.models[i].n} states + {aug.p} error integrals")
    return check_symmetric(Q, "Q", aug.state_labels, definite=False)


def input_weight(aug: AugmentedSystem, R) -> np.ndarray:
    """R on the stacked input, symmetric positive definite."""
    sizes = [s.stop - s.start for s in aug.input_slices]
    R = _expand(R, sizes, aug, "R", lambda i: f"{aug.models[i].m} inputs")
    return check_symmetric(R, "R", aug.input_labels, definite=True)


def initial_covariance(aug: AugmentedSystem, X0="identity") -> np.ndarray:
    """X0 of the cost ``trace(P X0)``: ``"identity"``, ``"step"`` or an explicit PSD matrix.

    ``"step"``: ``X0 = sum_k v_k v_k' + delta I``. ``v_k`` is the augmented deviation state that a
    unit step (1 output unit) of reference channel k creates: plant parts ``-x_ss,i``, where
    ``x_ss,i`` is the plant steady state of vehicle i with every output at its new equilibrium
    (:func:`step_directions`), integral parts zero. ``delta = STEP_REGULARISATION *
    trace(V V') / n_aug`` keeps X0 positive definite, so every state direction carries
    weight and the structured problem is well posed: the ridge's trace is 0.3 of the steps'.

    Why 0.3 and not a token ridge: V V' has rank p (2 of 8 N states for tandem3dof), so J is
    flat, within delta, along the gains that act only on states a step does not excite. With
    delta = 1e-3 trace(V V') / n_aug (condition number of X0 4e4 at N = 10, 1.2e5 at N = 30)
    the decentralized optimum was ill-posed (runs from different starts or with other step
    rules ended up to 4e-4 apart in J, all at gradient 1e-6 J), Newton-CG met negative
    curvature in 12 of 21 iterations, and the design took about 10x the time of X0 = identity
    (N = 10 and 30; 481 s at N = 50); its closed loop kept a mode of damping 0.06 that no step
    excites. With 0.3: condition number 1.3e2 (N = 10; 4e2 at N = 30), 1.2-2.0x the identity
    CPU time at N = 10-50 (docs/performance.md, "Designs"), smallest damping 0.25; the step part
    trace(P V V') of the optimum is 16 % above the 1e-3 design's (N = 10), the price of
    weighting every direction.
    """
    n = aug.n
    if isinstance(X0, str):
        if X0 == "identity":
            return np.eye(n)
        if X0 == "step":
            V = step_directions(aug)
            VV = V @ V.T
            return VV + STEP_REGULARISATION * np.trace(VV) / n * np.eye(n)
        raise DesignError(f"X0 must be 'identity', 'step' or a {n} x {n} matrix, got {X0!r}")
    X0 = _numeric(X0, "X0")
    if X0.shape != (n, n):
        raise DesignError(f"X0 must be {n} x {n} (augmented states), got shape {X0.shape}")
    return check_symmetric(X0, "X0", aug.state_labels, definite=False)


def step_directions(aug: AugmentedSystem) -> np.ndarray:
    """``V`` (n_aug x p): column k is the deviation state ``x_a(0)`` of a unit step on channel k.

    The new equilibrium has every error zero: stacked outputs ``z = Gr r + Gz z``; each plant
    then holds its outputs with ``A_i x + B_i u = 0, H_i x = z_i`` (the discrete equilibrium
    of a ZOH plant is the same).
    """
    p = aug.p
    Gr, Gz = aug.topology.command_matrices(p)
    I_G = np.eye(Gz.shape[0]) - Gz
    if np.linalg.matrix_rank(I_G) < I_G.shape[0]:
        raise DesignError("X0='step': the topology has no unique equilibrium for a constant reference (I - Gz is "
                          "singular); give X0 explicitly")
    Z = np.linalg.solve(I_G, Gr)
    V = np.zeros((aug.n, p))
    for i, mo in enumerate(aug.models):
        M = np.block([[mo.A, mo.B], [mo.H, np.zeros((p, mo.m))]])
        rhs = np.vstack([np.zeros((mo.n, p)), Z[i * p:(i + 1) * p]])
        sol = np.linalg.lstsq(M, rhs, rcond=None)[0]
        if not np.allclose(M @ sol, rhs, atol=1e-9 * max(1.0, np.abs(rhs).max())):
            raise DesignError(f"X0='step': vehicle {aug.names[i]} cannot hold its outputs at a constant value "
                              "(its plant has a transmission zero at s = 0)")
        V[aug.plant_slice(i)] = -sol[:mo.n]
    return V


def check_symmetric(M: np.ndarray, name: str, labels: Sequence[str], definite: bool) -> np.ndarray:
    """Refuse a non-finite, asymmetric or indefinite weight; return its symmetric part."""
    if not np.all(np.isfinite(M)):
        i, j = np.argwhere(~np.isfinite(M))[0]
        raise DesignError(f"{name}[{i}, {j}] ({labels[i]} / {labels[j]}) is not finite")
    scale = max(1.0, np.abs(M).max())
    asym = np.abs(M - M.T)
    if asym.max() > MATRIX_TOL * scale:
        i, j = np.unravel_index(np.argmax(asym), M.shape)
        raise DesignError(f"{name} is not symmetric: {name}[{i}, {j}] = {M[i, j]:g} but {name}[{j}, {i}] = "
                          f"{M[j, i]:g} ({labels[i]} / {labels[j]})")
    M = 0.5 * (M + M.T)
    count, label = connected_components(M != 0, directed=False)
    for c in range(count):  # eigenvalues of M: union over the blocks of its sparsity pattern
        idx = np.flatnonzero(label == c)
        w, v = np.linalg.eigh(M[np.ix_(idx, idx)])
        if (definite and w[0] <= MATRIX_TOL * scale) or w[0] < -MATRIX_TOL * scale:
            kind = "positive definite" if definite else "positive semidefinite"
            worst = labels[idx[int(np.argmax(np.abs(v[:, 0])))]]
            raise DesignError(f"{name} is not {kind}: smallest eigenvalue {w[0]:.3g}, eigenvector mostly "
                              f"along {worst}")
    return M


def _expand(W, sizes: list[int], aug: AugmentedSystem, name: str, why) -> np.ndarray:
    n, N = sum(sizes), len(sizes)
    if isinstance(W, (list, tuple)) and len(W) == N and all(np.ndim(w) >= 1 for w in W):
        blocks = [_block(w, k, f"{name} block of vehicle {aug.names[i]}", why(i)) for i, (w, k) in
                  enumerate(zip(W, sizes))]
        return scipy.linalg.block_diag(*blocks)
    W = _numeric(W, name)
    if W.ndim == 1:
        W = np.diag(W)
    if W.shape == (n, n):
        return W
    if W.ndim == 2 and len(set(sizes)) == 1 and W.shape == (sizes[0], sizes[0]):
        return scipy.linalg.block_diag(*([W] * N))
    per = f"a {sizes[0]} x {sizes[0]} block for every vehicle, " if len(set(sizes)) == 1 else ""
    raise DesignError(f"{name} must be {n} x {n} (full), {per}a diagonal vector of either size, or a list of "
                      f"{N} per-vehicle blocks; got shape {W.shape}")


def _block(w, k: int, what: str, why: str) -> np.ndarray:
    w = _numeric(w, what)
    if w.ndim == 1:
        w = np.diag(w)
    if w.shape != (k, k):
        raise DesignError(f"{what} must be {k} x {k} ({why}), got shape {w.shape}")
    return w


def _numeric(W, name: str) -> np.ndarray:
    try:
        W = np.array(W, dtype=float)
    except (TypeError, ValueError):
        raise DesignError(f"{name} must be numeric, got {type(W).__name__}") from None
    if W.ndim not in (1, 2):
        raise DesignError(f"{name} must be a matrix or a diagonal vector, got an array of shape {W.shape}")
    return W
