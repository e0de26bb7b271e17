"""Steady-state Kalman filter: gain against python-control's dlqe (SLICOT) and its covariance by Monte Carlo."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

import vehicles
from designs.errors import DesignError
from designs.estimation import steady_state_kalman

VT = vehicles.get_type("tandem3dof")
MODEL = VT.linearise(vehicles.default_params(VT, 1), ["heli1"])[0]
TS = 0.002


def design():
    return steady_state_kalman(MODEL, TS, input_sigma=0.05, encoder_counts=4096, angle_states=VT.angle_states)


def test_filter_gain_equals_dlqe_and_solves_the_riccati_equation():
    kf = design()
    q = 2 * math.pi / 4096
    G = kf.Bd
    L, P, _ = control.dlqe(kf.Ad, G, kf.C, 0.05 ** 2 * np.eye(2), q * q / 12 * np.eye(3), method="slycot")
    # two solvers (scipy's DARE, SLICOT sb02od) on a stiff problem (P spans 1e-6 .. 1e-24): agree to 1e-5
    assert np.allclose(kf.P, P, rtol=1e-5, atol=1e-8 * np.abs(P).max())
    assert np.allclose(kf.Ad @ kf.M, L, rtol=1e-5, atol=1e-8 * np.abs(L).max())
    assert np.all(np.abs(kf.eigenvalues) < 1)
    residual = kf.Ad @ kf.P @ kf.Ad.T - kf.Ad @ kf.P @ kf.C.T @ np.linalg.solve(
        kf.C @ kf.P @ kf.C.T + q * q / 12 * np.eye(3), kf.C @ kf.P @ kf.Ad.T) + G @ G.T * 0.05 ** 2 - kf.P
    assert np.abs(residual).max() < 1e-9 * np.abs(kf.P).max()


def test_error_covariance_matches_a_monte_carlo_run():
    kf = design()
    rng = np.random.default_rng(1)
    q = 2 * math.pi / 4096
    runs, steps = 400, 4000  # 8 s: the error is stationary after about 2 s
    x, prior = np.zeros((runs, 6)), np.zeros((runs, 6))
    errs = []
    for k in range(steps):
        y = x @ kf.C.T + rng.standard_normal((runs, 3)) * q / math.sqrt(12)
        post = prior + (y - prior @ kf.C.T) @ kf.M.T
        if k in (2500, 3000, 3500, 3999):
            errs.append(post - x)
            one = kf.step(prior[0], y[0], np.zeros(2))
            assert np.allclose(one[0], post[0]) and np.allclose(one[1], kf.Ad @ post[0])
        x = x @ kf.Ad.T + (rng.standard_normal((runs, 2)) * 0.05) @ kf.Bd.T
        prior = post @ kf.Ad.T
    cov = np.cov(np.concatenate(errs).T)
    for k in range(6):  # the rates come from the model: their error variance is what the design predicts
        assert cov[k, k] == pytest.approx(kf.posterior[k, k], rel=0.15)


def test_unobservable_measurement_choice_is_refused():
    with pytest.raises(DesignError, match="Riccati"):
        steady_state_kalman(MODEL, TS, input_sigma=0.05, measured=[3], measurement_sigma=0.01)  # rate only
