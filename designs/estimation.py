"""Steady-state Kalman filter of one vehicle at the control rate, from its design model.

Model (deviations from trim, ZOH at ``Ts`` like :meth:`designs.augment.AugmentedSystem.discretise`)::

    x[k+1] = Ad x[k] + Bd (u[k] + w_u[k]) + w_x[k]        w_u ~ N(0, diag(input_sigma^2))
    y[k]   = C x[k] + v[k]                                 v   ~ N(0, V)

``w_u`` is an input disturbance (unmodelled thrust, in input units), ``w_x`` optional state noise
with covariance ``diag(state_sigma^2) Ts``; ``C`` selects the measured states (by default the
vehicle's encoder angles, so the rates come from the model instead of finite differences). The
measurement noise of an encoder of ``counts`` per revolution is its quantisation,
``V = (2 pi / counts)^2 / 12`` (uniform rounding error), plus any stated Gaussian sigma.

With ``P`` the stabilising solution of the filter Riccati equation (``scipy.linalg.solve_discrete_are``
on the dual pair ``(Ad', C')``; a priori error covariance)::

    P = Ad P Ad' - Ad P C' (C P C' + V)^-1 C P Ad' + W,     W = Bd diag(input_sigma^2) Bd' + diag(state_sigma^2) Ts

the filter runs, per control tick, the measurement update and the time update::

    xh[k|k]   = xh[k|k-1] + M (y[k] - C xh[k|k-1]),     M = P C' (C P C' + V)^-1
    xh[k+1|k] = Ad xh[k|k] + Bd (u[k] - u0)

(the predictor gain of python-control's ``dlqe`` is ``Ad M``). ``posterior`` is the error
covariance of ``xh[k|k]``: ``(I - M C) P``. Units: the vehicle's SI state units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import scipy.linalg

from vehicles import LinearModel

from .discrete import zoh
from .errors import DesignError


@dataclass
class KalmanFilter:
    """Steady-state filter of one vehicle (see the module docstring)."""

    Ad: np.ndarray
    Bd: np.ndarray
    C: np.ndarray
    M: np.ndarray
    P: np.ndarray
    posterior: np.ndarray
    measured: tuple[int, ...]
    sample_period: float

    @property
    def eigenvalues(self) -> np.ndarray:
        """Error dynamics of the a priori estimate, eig(Ad - Ad M C) (z-plane)."""
        return np.linalg.eigvals(self.Ad - self.Ad @ self.M @ self.C)

    def step(self, prior: np.ndarray, y: np.ndarray, du: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One tick: (xh[k|k], xh[k+1|k]) from xh[k|k-1], the measured y[k] and the input deviation du[k]."""
        post = prior + self.M @ (y - self.C @ prior)
        return post, self.Ad @ post + self.Bd @ du


def steady_state_kalman(model: LinearModel, sample_period: float, input_sigma: Sequence[float] | float,
                        measured: Sequence[int] | None = None, encoder_counts: int | None = None,
                        measurement_sigma: Sequence[float] | float = 0.0,
                        state_sigma: Sequence[float] | float = 0.0, angle_states: Sequence[int] = ()) -> KalmanFilter:
    """Design the steady-state Kalman filter of one vehicle's design model at the control rate.

    The model is ZOH-discretised at ``sample_period``; the process noise is
    ``Bd diag(input_sigma^2) Bd' + diag(state_sigma^2) Ts`` and the measurement noise
    ``diag(measurement_sigma^2)`` plus the encoders' quantisation ``q^2 / 12``,
    ``q = 2 pi / encoder_counts``; the gain comes from ``scipy.linalg.solve_discrete_are``.

    Parameters
    ----------
    model : LinearModel
        The vehicle's linearisation at its trim (SI units, deviation variables).
    sample_period : float
        Control period Ts in s.
    input_sigma : float or sequence of float
        Standard deviation of the input disturbance, in the inputs' units (V for ``tandem3dof``);
        one value for all inputs or one per input.
    measured : sequence of int, optional
        Indices of the measured states (default ``angle_states``, the encoder angles).
    encoder_counts : int, optional
        Counts per revolution of the encoders on the ``angle_states`` (None: no quantisation).
    measurement_sigma : float or sequence of float, optional
        Standard deviation of the measurement noise, SI units (rad, rad/s, m), per measured state.
    state_sigma : float or sequence of float, optional
        Process noise on each state, SI units per sqrt(s).
    angle_states : sequence of int, optional
        Indices of the states read by encoders (``VehicleType.angle_states``).

    Returns
    -------
    KalmanFilter
        ``Ad``, ``Bd``, ``C``, the gain ``M`` of ``xh[k|k] = xh[k|k-1] + M (y - C xh[k|k-1])``,
        the prior and posterior covariances, and the error dynamics (``eigenvalues``, z-plane).

    Raises
    ------
    DesignError
        A non-positive sample period, no measured state, a measured state with no noise, or a
        Riccati equation without a stabilising solution.

    Examples
    --------
    >>> import vehicles
    >>> from designs.estimation import steady_state_kalman
    >>> vt = vehicles.get_type("tandem3dof")
    >>> (model,) = vt.linearise(vehicles.default_params(vt))
    >>> kf = steady_state_kalman(model, 0.002, 0.05, encoder_counts=4096, angle_states=vt.angle_states)
    >>> kf.M.shape, kf.measured, bool(abs(kf.eigenvalues).max() < 1)
    ((6, 3), (0, 1, 2), True)
    """
    Ts = float(sample_period)
    if not Ts > 0:
        raise DesignError(f"sample_period must be positive, got {sample_period!r}")
    n = model.n
    measured = tuple(angle_states if measured is None else measured)
    if not measured:
        raise DesignError(f"{model.vehicle_id or model.vehicle}: no measured states for the filter")
    Ad, Bd = zoh(model.A, model.B, Ts)
    C = np.zeros((len(measured), n))
    C[np.arange(len(measured)), list(measured)] = 1.0
    var = np.broadcast_to(np.asarray(measurement_sigma, dtype=float) ** 2, (len(measured),)).copy()
    if encoder_counts:
        q = 2 * math.pi / encoder_counts
        var += np.array([q * q / 12.0 if k in angle_states else 0.0 for k in measured])
    if np.any(var <= 0):
        raise DesignError("every measured state needs a positive noise variance (measurement_sigma or encoder_counts)")
    V = np.diag(var)
    su = np.broadcast_to(np.asarray(input_sigma, dtype=float), (model.m,))
    sx = np.broadcast_to(np.asarray(state_sigma, dtype=float), (n,))
    W = Bd @ np.diag(su ** 2) @ Bd.T + np.diag(sx ** 2) * Ts
    try:
        P = scipy.linalg.solve_discrete_are(Ad.T, C.T, W, V)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError(f"{model.vehicle_id or model.vehicle}: Kalman filter Riccati equation has no stabilising "
                          f"solution ({exc}); are the measured states {measured} enough to observe the model, and "
                          "does the process noise reach every unstable mode?") from None
    M = P @ C.T @ np.linalg.inv(C @ P @ C.T + V)
    return KalmanFilter(Ad, Bd, C, M, P, (np.eye(n) - M @ C) @ P, measured, Ts)
