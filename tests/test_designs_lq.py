"""Serial, decentralized and centralized LQ designs (designs.lq, designs.structured, designs.riccati)."""

import json

import numpy as np
import pytest
import scipy.linalg

import vehicles
from designs import (
    STRATEGIES, Topology, block_diagonal, build_augmented, design, design_all, own_plus_predecessor_outputs,
    step_directions,
)
from designs.lmi import lmi_gain
from designs.structured import StructuredLQ

TANDEM = vehicles.get_type("tandem3dof")
#: per-helicopter weights on [eps, theta, lambda, eps', theta', lambda', int e_eps, int e_lambda]; the
#: paper's values lost their digits (section V.A shows "diag 5 5 4 3"), these keep the visible ones
Q_HELI = np.array([5.0, 1.0, 5.0, 1.0, 1.0, 1.0, 4.0, 3.0])
R_HELI = np.eye(2)
TS = 0.01


def fleet(n, topology=None):
    models = TANDEM.linearise(vehicles.default_params(TANDEM, n), ids=[f"heli{i + 1}" for i in range(n)])
    return build_augmented(models, topology or Topology.serial_chain(n))


@pytest.fixture(scope="module")
def aug3():
    return fleet(3)


@pytest.fixture(scope="module")
def designs3(aug3):
    return design_all(aug3, STRATEGIES, Q_HELI, R_HELI)


@pytest.fixture(scope="module")
def designs3_discrete(aug3):
    return design_all(aug3, STRATEGIES, Q_HELI, R_HELI, sample_period=TS)


def lyapunov_cost_and_gradient(sys, K, Q, R, X0, mask):
    """Independent dense evaluation with scipy (continuous or discrete)."""
    Acl = sys.A - sys.B @ K
    if sys.sample_period is None:
        P = scipy.linalg.solve_continuous_lyapunov(Acl.T, -(Q + K.T @ R @ K))
        L = scipy.linalg.solve_continuous_lyapunov(Acl, -X0)
        G = 2 * (R @ K - sys.B.T @ P) @ L
    else:
        P = scipy.linalg.solve_discrete_lyapunov(Acl.T, Q + K.T @ R @ K)
        L = scipy.linalg.solve_discrete_lyapunov(Acl, X0)
        G = 2 * (R @ K - sys.B.T @ P @ Acl) @ L
    return np.trace(P @ X0), G * mask


def off_block_entries(aug, K):
    return K[block_diagonal(aug) == 0]


# ------------------------------------------------------------------ continuous
def test_all_strategies_and_cost_ordering(designs3):
    assert list(designs3) == ["serial", "decentralized", "centralized"]
    J = {k: d.cost for k, d in designs3.items()}
    assert J["centralized"] < J["decentralized"] < J["serial"]
    for d in designs3.values():
        assert np.all(np.isfinite(d.K)) and np.all(d.eigenvalues.real < 0)


def test_serial_gain_is_the_single_vehicle_lqr_repeated(aug3, designs3):
    one = aug3.single(0)
    P = scipy.linalg.solve_continuous_are(one.A, one.B, np.diag(Q_HELI), R_HELI)
    K1 = np.linalg.solve(R_HELI, one.B.T @ P)
    K = designs3["serial"].K
    for s, u in zip(aug3.state_slices, aug3.input_slices):
        assert np.allclose(K[u, s], K1, rtol=1e-8, atol=1e-10)
    assert not np.any(off_block_entries(aug3, K))
    assert "1 single-vehicle design" in designs3["serial"].solver


def test_decentralized_is_exactly_block_diagonal(aug3, designs3):
    d = designs3["decentralized"]
    assert np.all(off_block_entries(aug3, d.K) == 0.0)
    assert np.array_equal(d.mask, block_diagonal(aug3))


def test_decentralized_is_stationary(aug3, designs3):
    d = designs3["decentralized"]
    assert d.gradient_norm <= 1e-6 * d.cost
    cost, G = lyapunov_cost_and_gradient(aug3, d.K, d.Q, d.R, d.X0, d.mask)
    assert cost == pytest.approx(d.cost, rel=1e-10)
    assert np.linalg.norm(G) <= 1e-6 * cost
    assert designs3["serial"].gradient_norm > 1e-2 * designs3["serial"].cost  # serial is not stationary


def test_centralized_matches_scipy_care(aug3, designs3):
    d = designs3["centralized"]
    P = scipy.linalg.solve_continuous_are(aug3.A, aug3.B, d.Q, d.R)
    K = np.linalg.solve(d.R, aug3.B.T @ P)
    assert np.linalg.norm(d.K - K) <= 1e-6 * np.linalg.norm(K)
    assert d.cost == pytest.approx(np.trace(P @ d.X0), rel=1e-9)
    assert d.solver.startswith("slycot.sb02md") and d.iterations is None and d.gradient_norm is None
    forced = design(aug3, "centralized", Q_HELI, R_HELI, riccati="scipy")
    assert forced.solver.startswith("scipy") and np.allclose(forced.K, d.K, rtol=1e-8, atol=1e-9)


@pytest.mark.parametrize("discrete", [False, True])
def test_gradient_and_hessian_match_finite_differences(aug3, designs3, discrete):
    sys = aug3.discretise(TS) if discrete else aug3
    serial = design(sys, "serial", Q_HELI, R_HELI)
    prob = StructuredLQ(sys.A, sys.B, serial.Q, serial.R, serial.X0, serial.mask, discrete)
    pt = prob.point(serial.K)
    G = pt.gradient()
    rng = np.random.default_rng(3)
    D = rng.normal(size=G.shape) * serial.mask
    h = 1e-5
    plus, minus = prob.point(serial.K + h * D), prob.point(serial.K - h * D)
    fd_slope = (plus.cost - minus.cost) / (2 * h)
    assert np.sum(G * D) == pytest.approx(fd_slope, rel=1e-6)
    fd_hess = (plus.gradient() - minus.gradient()) / (2 * h)
    assert np.linalg.norm(prob.hessp(pt, D) - fd_hess) <= 1e-5 * np.linalg.norm(fd_hess)


def test_block_structured_and_dense_solves_give_the_same_design(aug3, designs3):
    dense = design(aug3, "decentralized", Q_HELI, R_HELI, structure="dense")
    auto = designs3["decentralized"]
    assert "dense" in dense.solver and "block-triangular" in auto.solver
    assert dense.cost == pytest.approx(auto.cost, rel=1e-10)
    assert np.allclose(dense.K, auto.K, rtol=1e-5, atol=1e-6)


def test_single_vehicle_all_strategies_coincide():
    ds = design_all(fleet(1), STRATEGIES, Q_HELI, R_HELI)
    costs = [d.cost for d in ds.values()]
    assert max(costs) - min(costs) <= 1e-9 * max(costs)
    assert ds["decentralized"].iterations == 0


# -------------------------------------------------------------------- discrete
def test_discrete_strategies_and_ordering(aug3, designs3_discrete):
    for d in designs3_discrete.values():
        assert d.time_domain == "discrete" and d.sample_period == TS
        assert np.all(np.abs(d.eigenvalues) < 1)
    d = designs3_discrete["decentralized"]
    assert np.all(off_block_entries(aug3, d.K) == 0.0)
    cost, G = lyapunov_cost_and_gradient(d.system, d.K, d.Q, d.R, d.X0, d.mask)
    assert cost == pytest.approx(d.cost, rel=1e-9) and np.linalg.norm(G) <= 1e-6 * cost


def test_discrete_centralized_matches_scipy_dare(designs3_discrete):
    d = designs3_discrete["centralized"]
    A, B = d.system.A, d.system.B
    P = scipy.linalg.solve_discrete_are(A, B, d.Q, d.R)
    K = np.linalg.solve(d.R + B.T @ P @ B, B.T @ P @ A)
    assert np.linalg.norm(d.K - K) <= 1e-6 * np.linalg.norm(K)
    assert d.solver.startswith("slycot.sb02od")


def test_discrete_serial_uses_the_discretised_single_vehicle(aug3, designs3_discrete):
    one = aug3.single(0).discretise(TS)
    P = scipy.linalg.solve_discrete_are(one.A, one.B, np.diag(Q_HELI), R_HELI)
    K1 = np.linalg.solve(R_HELI + one.B.T @ P @ one.B, one.B.T @ P @ one.A)
    assert np.allclose(designs3_discrete["serial"].K[0:2, 0:8], K1, rtol=1e-7, atol=1e-9)


# ------------------------------------------------------------- other set-ups
def test_leader_follower_topology():
    aug = fleet(3, Topology.leader_follower(3))
    ds = design_all(aug, STRATEGIES, Q_HELI, R_HELI)
    assert ds["centralized"].cost < ds["decentralized"].cost < ds["serial"].cost
    assert np.all(off_block_entries(aug, ds["decentralized"].K) == 0.0)
    assert ds["decentralized"].gradient_norm <= 1e-6 * ds["decentralized"].cost


def test_predecessor_output_mask_improves_on_block_diagonal(aug3, designs3):
    mask = own_plus_predecessor_outputs(aug3)
    assert mask[2, 0] == 1 and mask[2, 2] == 1 and mask[2, 1] == 0 and mask[2, 6] == 0 and mask[0, 8] == 0
    richer = design(aug3, "decentralized", Q_HELI, R_HELI, mask=mask, start=designs3["decentralized"])
    assert np.all(richer.K[mask == 0] == 0.0)
    assert designs3["centralized"].cost <= richer.cost < designs3["decentralized"].cost
    assert richer.gradient_norm <= 1e-6 * richer.cost


def test_step_initial_state(aug3):
    V = step_directions(aug3)
    expected = np.zeros((24, 2))
    for i in range(3):
        expected[aug3.plant_slice(i).start + 0, 0] = -1.0  # elevation step: every eps starts 1 rad short
        expected[aug3.plant_slice(i).start + 2, 1] = -1.0  # travel step
    assert np.allclose(V, expected)
    ds = design_all(aug3, STRATEGIES, Q_HELI, R_HELI, X0="step")
    assert ds["centralized"].cost < ds["decentralized"].cost < ds["serial"].cost
    X0 = ds["serial"].X0
    assert np.allclose(X0 - V @ V.T, 0.3 * 6 / 24 * np.eye(24))  # trace(V V') = 6 unit entries


def test_mixed_parameter_sets_get_one_serial_design_each():
    base = vehicles.load_param_set(TANDEM.default_param_set, TANDEM)
    params = vehicles.instance_params(TANDEM, [base, {**base, "m_h": 1.6}, base])
    aug = build_augmented(TANDEM.linearise(params), Topology.serial_chain(3))
    ds = design_all(aug, STRATEGIES, Q_HELI, R_HELI)
    assert "2 single-vehicle design(s)" in ds["serial"].solver
    K = ds["serial"].K
    assert np.array_equal(K[0:2, 0:8], K[4:6, 16:24]) and not np.allclose(K[0:2, 0:8], K[2:4, 8:16])


def test_to_json_has_exactly_the_documented_keys(designs3):
    keys = {"strategy", "state_labels", "input_labels", "A", "B", "E", "Q", "R", "X0", "K", "mask", "cost",
            "eigenvalues", "iterations", "gradient_norm", "solver", "seconds", "time_domain", "sample_period",
            "conventions"}
    for name, d in designs3.items():
        doc = json.loads(json.dumps(d.to_json(), allow_nan=False))
        assert set(doc) == keys
        assert doc["strategy"] == name and doc["time_domain"] == "continuous" and doc["sample_period"] is None
        assert np.array(doc["K"]).shape == (6, 24) and np.array(doc["eigenvalues"]).shape == (24, 2)
        assert set(np.unique(doc["mask"])) <= {0, 1}
        assert doc["state_labels"][6] == "heli1.int_e_elevation" and doc["input_labels"][0] == "heli1.V_f"
    assert designs3["centralized"].to_json()["gradient_norm"] is None
    assert "u = u0 - K x_a" in designs3["serial"].to_json()["conventions"]


def test_cyclic_topology_uses_one_block_for_the_cycle():
    aug = fleet(3, Topology.from_edges(3, [(0, None), (1, 0, 0.5), (1, 2, 0.5), (2, 1)]))
    ds = design_all(aug, STRATEGIES, Q_HELI, R_HELI)
    assert ds["centralized"].cost < ds["decentralized"].cost < ds["serial"].cost
    assert ds["decentralized"].gradient_norm <= 1e-6 * ds["decentralized"].cost
    prob = StructuredLQ(aug.A, aug.B, ds["serial"].Q, ds["serial"].R, ds["serial"].X0, ds["serial"].mask, False,
                        [np.arange(s.start, s.stop) for s in aug.state_slices])
    assert prob.point(ds["decentralized"].K).lyap.n_blocks == 2  # {heli1}, {heli2, heli3}


@pytest.mark.parametrize("sample_period", [None, TS])
def test_lmi_start_is_certified_and_refined(aug3, sample_period):
    sys = aug3 if sample_period is None else aug3.discretise(sample_period)
    serial = design(sys, "serial", Q_HELI, R_HELI)
    lmi = lmi_gain(sys, serial.Q, serial.R, serial.X0)
    assert np.all(off_block_entries(aug3, lmi.K) == 0.0)
    cost, _ = lyapunov_cost_and_gradient(sys, lmi.K, serial.Q, serial.R, serial.X0, serial.mask)
    assert 0 < cost <= lmi.bound * (1 + 1e-6)
    refined = design(sys, "decentralized", Q_HELI, R_HELI, start="lmi")
    assert refined.cost <= cost and refined.gradient_norm <= 1e-6 * refined.cost
    assert "LMI gain" in refined.solver


def test_zoh_is_scipy_cont2discrete_bit_for_bit():
    import scipy.signal

    from designs.discrete import zoh

    rng = np.random.default_rng(11)
    for n, m, Ts in ((6, 2, 1e-3), (4, 2, 0.02), (5, 3, 0.5)):
        A, B = rng.standard_normal((n, n)), rng.standard_normal((n, m))
        Ad, Bd, _, _, _ = scipy.signal.cont2discrete((A, B, np.zeros((0, n)), np.zeros((0, m))), Ts, method="zoh")
        got = zoh(A, B, Ts)
        np.testing.assert_array_equal(got[0], Ad)
        np.testing.assert_array_equal(got[1], Bd)
