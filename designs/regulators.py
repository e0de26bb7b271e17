"""State-feedback regulators on one vehicle's linearisation: LQR, set points, digital loops.

* pole placement is :func:`designs.pole_placement.pole_placement_gain`;
* :func:`lq_regulator_gain`: LQR of the plant alone (no integrator), continuous or the dlqr of
  the ZOH plant;
* :func:`setpoint_feedforward`: the gain that moves a regulator's set point along outputs that
  do not enter the dynamics; :func:`discretise` and :func:`closed_loop_poles` for digital loops.

Designed after Pallett & Ahmad, Purdue TR-EE 91-35, 1991, section 4.1 (the ``vstand_rotor``
vehicle); that paper's design data, recovered gains and sign conversion are in
:mod:`vehicles.vstand_rotor_regulators`.

Sign convention: ``u = u0 - K (x - x0)`` (closed loop A - B K); K in input units per state unit.

Set point: an output state z that does not enter the dynamics (its column of A is zero) has the
same trim inputs u0 at any value z0 + dz, and the regulator tracks a command dz with

    u = u0 - K (x - x0 - e_z dz) = u0 - K (x - x0) + F dz,   F = K[:, z column]

(:func:`setpoint_feedforward`). Because A e_z = 0, the error x - x0 - e_z dz obeys the
regulator's closed loop, so any stabilising K settles to the new set point with zero
steady-state error on the model.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from vehicles.base import LinearModel

from .discrete import zoh
from .errors import DesignError


# ------------------------------------------------------------------ helpers
def discretise(model: LinearModel, sample_period: float) -> tuple[np.ndarray, np.ndarray]:
    """ZOH discretisation ``(Ad, Bd)`` of the linearisation at ``sample_period`` (s)."""
    if not (np.isfinite(sample_period) and sample_period > 0.0):
        raise DesignError(f"sample_period must be a positive number of seconds, got {sample_period!r}")
    return zoh(model.A, model.B, sample_period)


def closed_loop_poles(model: LinearModel, K: np.ndarray, sample_period: float | None = None) -> np.ndarray:
    """Eigenvalues of A - B K (1/s), or of Ad - Bd K (z-plane) for the ZOH loop at ``sample_period`` (s)."""
    K = _check_gain(model, K)
    if sample_period is None:
        return np.linalg.eigvals(model.A - model.B @ K)
    Ad, Bd = discretise(model, sample_period)
    return np.linalg.eigvals(Ad - Bd @ K)


def _check_gain(model: LinearModel, K) -> np.ndarray:
    K = np.asarray(K, dtype=float)
    if K.shape != (model.m, model.n):
        raise DesignError(f"K must have shape (m, n) = ({model.m}, {model.n}), got {K.shape}")
    if not np.all(np.isfinite(K)):
        raise DesignError("K must be finite")
    return K


# ---------------------------------------------------------------- LQ regulator
def lq_regulator_gain(model: LinearModel, Q, R, sample_period: float | None = None) -> np.ndarray:
    """LQR gain K (m x n, input units per state unit) of the plant alone (no integrator), ``u = u0 - K (x - x0)``.

    Minimises int (dx' Q dx + du' R du) dt (section 4.1.3, paper's design Q = 500 I5, R = 0.25 I2,
    section 4.1.3.1). ``Q`` (n x n) and ``R`` (m x m) are matrices or scalars (times identity), in
    the model's units. With ``sample_period`` (s) the design is the discrete LQR
    (dlqr) of the ZOH plant with the same Q, R per sample, sum_k (dx_k' Q dx_k + du_k' R du_k);
    it tends to the continuous gain as the period shrinks. Closed-loop poles:
    :func:`closed_loop_poles`. Riccati through SLICOT (:func:`designs.riccati.lqr`).
    """
    from .riccati import lqr

    n, m = model.n, model.m
    Qm, Rm = _weight(Q, n, "Q"), _weight(R, m, "R")
    if np.linalg.eigvalsh(Qm).min() < -1e-12 * max(1.0, np.abs(Qm).max()):
        raise DesignError("Q must be positive semi-definite")
    if np.linalg.eigvalsh(Rm).min() <= 0.0:
        raise DesignError("R must be positive definite")
    if sample_period is None:
        K, _, _ = lqr(np.asarray(model.A, float), np.asarray(model.B, float), Qm, Rm, discrete=False)
        stable = np.all(closed_loop_poles(model, K).real < 0.0)
    else:
        Ad, Bd = discretise(model, sample_period)
        K, _, _ = lqr(Ad, Bd, Qm, Rm, discrete=True)
        stable = np.all(np.abs(closed_loop_poles(model, K, sample_period)) < 1.0)
    if not (np.all(np.isfinite(K)) and stable):
        raise DesignError("LQR did not give a stabilising gain (is (Q, A) detectable?)")
    return K


def _weight(W, k: int, name: str) -> np.ndarray:
    W = np.asarray(W, dtype=float)
    if W.ndim == 0:
        W = float(W) * np.eye(k)
    if W.shape != (k, k):
        raise DesignError(f"{name} must be a scalar or a {k} x {k} matrix, got shape {W.shape}")
    if not np.all(np.isfinite(W)) or not np.allclose(W, W.T, rtol=1e-12, atol=0.0):
        raise DesignError(f"{name} must be finite and symmetric")
    return 0.5 * (W + W.T)


# ---------------------------------------------------------------- set point
def setpoint_feedforward(model: LinearModel, K: np.ndarray,
                         output_index: int | Sequence[int] | None = 0) -> np.ndarray:
    """Set-point gain F (m x p_sel, input units per output unit) with ``u = u0 - K (x - x0) + F dz``.

    ``dz`` are the commanded deviations (m for height) of the outputs ``output_index`` (an
    index, a list, or None for all) from their trim values; F = K[:, output state columns],
    i.e. the law u = u0 - K (x - x0 - e_z dz) of the module docstring (sections 4.1.2.2,
    4.1.3.2: height step from 0.75 to 1.20 m). Valid only for outputs that are states not
    entering the dynamics (zero column of A), so that the shifted trim has the same u0; a
    ValueError says otherwise.
    """
    K = _check_gain(model, K)
    H = np.asarray(model.H, dtype=float)
    if output_index is None:
        idx = list(range(model.p))
    elif np.ndim(output_index) == 0:
        idx = [int(output_index)]
    else:
        idx = [int(i) for i in output_index]
    cols = []
    for i in idx:
        if not 0 <= i < model.p:
            raise DesignError(f"output_index {i} out of range for {model.p} output(s)")
        row = H[i]
        nz = np.flatnonzero(row)
        if nz.size != 1 or row[nz[0]] != 1.0:
            raise DesignError(f"output {model.outputs[i].name!r} is not a single state (H row {row})")
        c = int(nz[0])
        if np.any(model.A[:, c] != 0.0):
            raise DesignError(f"output state {model.states[c].name!r} enters the dynamics: a set point there needs "
                             "a new trim, not a feedforward of K")
        cols.append(c)
    return K[:, cols].copy()
