"""Pallett & Ahmad's pole-placement and LQ hover regulators on the vstand_rotor linearisation (designs.pole_placement, designs.regulators).

Paper numbers used (Purdue TR-EE 91-35, section 4.1; signs restored where the PDF extraction lost them):
pole-placement poles -2, -2, -20, -20, -20 and one gain "1607.1213" (4.1.2.1); decoupled flight-test
eigenvalues -2.65 +/- 11.17j, -3.74, -6.84, -53.05 (4.1.2.3); LQ (Q = 500 I, R = 0.25 I) closed-loop poles
-1.1022, -2.3708, -5.4129, -15.6686, -49.9868 (4.1.3.1). The LQ gain matrix (eq 4.1.56) is lost in the
extraction, so the LQ gain is checked against python-control computed independently.
"""

import dataclasses

import control
import numpy as np
import pytest
import scipy.signal

import vehicles
from designs.pole_placement import pole_placement_gain
from designs.regulators import closed_loop_poles, discretise, lq_regulator_gain, setpoint_feedforward
from vehicles.vstand_rotor_regulators import (
    PALLETT_DECOUPLED_K, PALLETT_LQ_POLES, PALLETT_POLES, PALLETT_Q, PALLETT_R, PALLETT_THROTTLE_GAINS,
)

ROTOR = vehicles.get_type("vstand_rotor")
PARAMS = vehicles.default_params(ROTOR, 1)
MODEL = ROTOR.linearise(PARAMS)[0]
TS = 0.02  # the rig's sample period, s
Z_START, Z_END = 0.75, 1.20  # the paper's height step, m (sections 4.1.2.2, 4.1.3.2)
W, TC = 2, 3  # rotor_speed and collective columns


def assert_poles(achieved, desired, rtol):
    """Each desired pole has its own achieved pole within rtol (relative to max(|p|, 1))."""
    achieved, desired = np.asarray(achieved, complex), np.asarray(desired, complex)
    assert achieved.shape == desired.shape
    left = list(achieved)
    for p in sorted(desired, key=lambda z: (z.real, z.imag)):
        k = int(np.argmin([abs(a - p) for a in left]))
        assert abs(left[k] - p) <= rtol * max(abs(p), 1.0), (achieved, desired)
        left.pop(k)


@pytest.fixture(scope="module")
def pallett():
    return pole_placement_gain(MODEL, PALLETT_POLES, ["rotor_speed"], throttle_gains=PALLETT_THROTTLE_GAINS)


@pytest.fixture(scope="module")
def lq():
    return lq_regulator_gain(MODEL, PALLETT_Q, PALLETT_R)


# ------------------------------------------------------------ pole placement
def test_pallett_pole_placement(pallett):
    assert_poles(np.linalg.eigvals(MODEL.A - MODEL.B @ pallett), PALLETT_POLES, 0.01)
    assert_poles(closed_loop_poles(MODEL, pallett), PALLETT_POLES, 1e-3)
    throttle = np.delete(pallett[0], W)
    np.testing.assert_array_equal(throttle, 0.0)
    assert pallett[0, W] == 20.0
    # the one gain the paper's text keeps ("a gain of 1607.1213", sign lost; ours = -K_paper)
    assert abs(pallett[1, TC]) == pytest.approx(1607.1213, rel=1e-3)


def test_structured_default_is_smallest_gain(pallett):
    K = pole_placement_gain(MODEL, PALLETT_POLES, ["rotor_speed"])
    assert_poles(closed_loop_poles(MODEL, K), PALLETT_POLES, 0.01)
    np.testing.assert_array_equal(np.delete(K[0], W), 0.0)
    assert np.linalg.norm(K) < np.linalg.norm(pallett)
    for dg in (-1.0, 1.0):  # a local minimum of ||K||_F along the one-parameter family
        Kn = pole_placement_gain(MODEL, PALLETT_POLES, ["rotor_speed"], throttle_gains=[K[0, W] + dg])
        assert np.linalg.norm(Kn) > np.linalg.norm(K)


def test_unconstrained_placement():
    K = pole_placement_gain(MODEL, PALLETT_POLES)  # triple pole > rank B: single-input Ackermann
    assert_poles(closed_loop_poles(MODEL, K), PALLETT_POLES, 0.01)
    distinct = [-1.0 + 1.0j, -1.0 - 1.0j, -3.0, -10.0, -30.0]  # scipy place_poles
    K = pole_placement_gain(MODEL, distinct)
    assert_poles(closed_loop_poles(MODEL, K), distinct, 1e-6)
    K = pole_placement_gain(MODEL, distinct, ["rotor_speed", "altitude"])
    assert_poles(closed_loop_poles(MODEL, K), distinct, 1e-6)
    np.testing.assert_array_equal(K[0, [1, 3, 4]], 0.0)


def test_structure_that_cannot_reach_the_poles():
    # without the collective's drag on the rotor (A[Omega, theta_c] = 0) the collective cannot move Omega
    A = MODEL.A.copy()
    A[W, TC] = 0.0
    cut = dataclasses.replace(MODEL, A=A)
    with pytest.raises(ValueError, match=r"not achievable .*best achieved poles \[.*-1\.644"):
        pole_placement_gain(cut, PALLETT_POLES, [])  # throttle unused: Omega stays at -1.644
    with pytest.raises(ValueError, match="best achieved poles"):
        pole_placement_gain(cut, PALLETT_POLES, ["rotor_speed"], throttle_gains=[20.0])
    # the throttle alone can put Omega's pole on a requested one (found by the coefficient fit)
    K = pole_placement_gain(cut, PALLETT_POLES, ["rotor_speed"])
    assert_poles(closed_loop_poles(cut, K), PALLETT_POLES, 0.01)


def test_bad_requests():
    with pytest.raises(ValueError, match="unknown state 'speed'"):
        pole_placement_gain(MODEL, PALLETT_POLES, ["speed"])
    with pytest.raises(ValueError, match="5 closed-loop poles"):
        pole_placement_gain(MODEL, [-1.0, -2.0])
    with pytest.raises(ValueError, match="conjugate"):
        pole_placement_gain(MODEL, [-1 + 1j, -2, -3, -4, -5])
    with pytest.raises(ValueError, match="throttle_gains must be 1"):
        pole_placement_gain(MODEL, PALLETT_POLES, ["rotor_speed"], throttle_gains=[1.0, 2.0])


def test_decoupled_flight_controller_eigenvalues():
    """Section 4.1.2.3: confirms K = -K_paper and the throttle gain 20 us/(rad/s) of both paper designs."""
    paper = [-2.65 + 11.17j, -2.65 - 11.17j, -3.74, -6.84, -53.05]
    assert_poles(closed_loop_poles(MODEL, PALLETT_DECOUPLED_K), paper, 3e-3)


# ------------------------------------------------------------ LQ
def test_lq_poles_match_paper(lq):
    assert_poles(closed_loop_poles(MODEL, lq), PALLETT_LQ_POLES, 1e-3)
    K_ref, _, _ = control.lqr(MODEL.A, MODEL.B, 500.0 * np.eye(5), 0.25 * np.eye(2))
    np.testing.assert_allclose(lq, K_ref, rtol=1e-8, atol=1e-9 * np.abs(K_ref).max())
    np.testing.assert_allclose(lq_regulator_gain(MODEL, 500.0 * np.eye(5), 0.25 * np.eye(2)), lq, rtol=1e-12)


def test_discrete_lq(lq):
    Kd = lq_regulator_gain(MODEL, PALLETT_Q, PALLETT_R, sample_period=TS)
    sysd = control.c2d(control.ss(MODEL.A, MODEL.B, MODEL.H, 0), TS, method="zoh")
    K_ref, _, _ = control.dlqr(sysd.A, sysd.B, 500.0 * np.eye(5), 0.25 * np.eye(2))
    np.testing.assert_allclose(Kd, K_ref, rtol=1e-7, atol=1e-9 * np.abs(K_ref).max())
    assert np.all(np.abs(closed_loop_poles(MODEL, Kd, TS)) < 1.0)
    # same weights per sample: tends to the continuous gain as the period shrinks
    np.testing.assert_allclose(lq_regulator_gain(MODEL, PALLETT_Q, PALLETT_R, 1e-4), lq, rtol=2e-3, atol=0.02)


def test_lq_bad_weights():
    with pytest.raises(ValueError, match="Q must be a scalar or a 5 x 5"):
        lq_regulator_gain(MODEL, np.eye(4), 1.0)
    with pytest.raises(ValueError, match="R must be positive definite"):
        lq_regulator_gain(MODEL, 1.0, 0.0)


# ------------------------------------------------------------ set point and simulations
def test_setpoint_feedforward(pallett):
    F = setpoint_feedforward(MODEL, pallett)
    assert F.shape == (2, 1)
    np.testing.assert_array_equal(F[:, 0], pallett[:, 0])
    np.testing.assert_array_equal(setpoint_feedforward(MODEL, pallett, None), F)
    H = np.zeros((1, 5))
    H[0, W] = 1.0
    with pytest.raises(ValueError, match="enters the dynamics"):
        setpoint_feedforward(dataclasses.replace(MODEL, H=H), pallett)


def _step_start():
    x = MODEL.x0.copy()
    x[0] = Z_START  # z does not enter the dynamics: hover at 0.75 m with the same trim
    return x - MODEL.x0, Z_END - MODEL.x0[0]


@pytest.mark.parametrize("design", ["pole placement", "LQ"])
def test_continuous_step_settles_without_error(design, pallett, lq):
    K = pallett if design == "pole placement" else lq
    F = setpoint_feedforward(MODEL, K)
    dx0, dz = _step_start()
    t = np.linspace(0.0, 20.0, 2001)
    closed = scipy.signal.StateSpace(MODEL.A - MODEL.B @ K, MODEL.B @ F, np.vstack([MODEL.H, -K]), np.vstack([[0.0], F]))
    _, y, _ = scipy.signal.lsim(closed, np.full(t.size, dz), t, X0=dx0)
    z, du = MODEL.x0[0] + y[:, 0], y[:, 1:]
    assert z[0] == pytest.approx(Z_START)
    assert abs(z[-1] - Z_END) < 1e-6  # zero steady-state error
    np.testing.assert_allclose(du[-1], 0.0, atol=1e-4)  # same trim input at the new height
    settled = t >= (5.0 if design == "pole placement" else 8.0)
    assert np.max(np.abs(z[settled] - Z_END)) < 0.02 * (Z_END - Z_START)
    assert z.max() < Z_END + 0.05 * (Z_END - Z_START)  # (s + 2)^2 / slowest LQ pole -1.1: little overshoot


def _digital_step(K, quantise, seconds=20.0):
    """Linear plant, 20 ms ZOH, u clipped to the servo ranges and quantised: z (m) and u (us) per sample."""
    Ad, Bd = discretise(MODEL, TS)
    lo, hi = (a[0] for a in ROTOR.input_limits(PARAMS))
    F = setpoint_feedforward(MODEL, K)[:, 0]
    dx, dz = _step_start()
    z, u_log = [], []
    for _ in range(int(round(seconds / TS))):
        u = quantise(np.clip(MODEL.u0 - K @ dx + F * dz, lo, hi))
        dx = Ad @ dx + Bd @ (u - MODEL.u0)
        z.append(MODEL.x0[0] + dx[0])
        u_log.append(u)
    return np.array(z), np.array(u_log)


@pytest.mark.parametrize("design", ["pole placement", "LQ", "discrete LQ"])
def test_integer_microseconds_do_not_destabilise(design, pallett, lq):
    K = {"pole placement": pallett, "LQ": lq,
         "discrete LQ": lq_regulator_gain(MODEL, PALLETT_Q, PALLETT_R, TS)}[design]
    assert np.all(np.abs(closed_loop_poles(MODEL, K, TS)) < 0.99)  # the digital loop itself is stable
    z_exact, _ = _digital_step(K, lambda u: u)
    assert abs(z_exact[-1] - Z_END) < 1e-6
    z, u = _digital_step(K, np.rint)
    np.testing.assert_array_equal(u, np.rint(u))
    tail = z[-250:]  # last 5 s
    assert np.max(np.abs(tail - Z_END)) < 3e-3  # a small offset/limit cycle from rounding (paper 4.1.2.2)
    assert np.ptp(tail) < 1e-3
    assert np.max(np.abs(z - z_exact)) < 5e-3
    # the rig code truncates with (int): biased by half a microsecond, still bounded
    z_trunc, _ = _digital_step(K, np.trunc)
    assert np.max(np.abs(z_trunc[-250:] - Z_END)) < 0.02


def test_nonlinear_model_follows_the_linear_step(pallett):
    """Paper 4.1.2.2: 'relatively no difference' between the linearised and the nonlinear response."""
    F = setpoint_feedforward(MODEL, pallett)[:, 0]
    dx, dz = _step_start()
    x = (MODEL.x0 + dx)[None, :]
    h, sub = 0.002, int(round(TS / 0.002))
    z_lin, _ = _digital_step(pallett, lambda u: u, seconds=8.0)
    z = []
    for _ in range(z_lin.size):
        u = (MODEL.u0 - pallett @ (x[0] - MODEL.x0) + F * dz)[None, :]
        for _ in range(sub):  # RK4 over the hold
            k1 = ROTOR.f(x, u, PARAMS)
            k2 = ROTOR.f(x + 0.5 * h * k1, u, PARAMS)
            k3 = ROTOR.f(x + 0.5 * h * k2, u, PARAMS)
            k4 = ROTOR.f(x + h * k3, u, PARAMS)
            x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        z.append(x[0, 0])
    z = np.array(z)
    assert np.max(np.abs(z - z_lin)) < 0.02 * (Z_END - Z_START)
    assert abs(z[-1] - Z_END) < 1e-3
