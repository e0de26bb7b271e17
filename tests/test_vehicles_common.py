"""Interface tests run on every registered vehicle type, plus the tandem3dof paper checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

import vehicles
from vehicles import ModelError, default_params, get_type, load_param_set, spread_params

TYPE_NAMES = sorted(vehicles.TYPES)

# relative 1-sigma spreads of the dynamics parameters used for the batch tests
SPREADS = {
    "tandem3dof": {"m_h": 0.01, "m_w": 0.01, "K_f": 0.05, "l_h": 0.02},
    "vstand_yaw": {"k1": 0.05, "k3": 0.05, "k4": 0.1, "k5": 0.05, "k6": 0.05},
    "vstand_rotor": {"K1": 0.05, "K2": 0.1, "K3": 0.1, "K4": 0.05, "K7": 0.05, "K8": 0.05, "K10": 0.05,
                     "K11": 0.05},
}

# deviations from trim (state, input) for the "perturbed point" checks
PERTURBATIONS = {
    "tandem3dof": ([0.1, -0.2, 0.3, 0.05, -0.1, 0.2], [0.4, -0.3]),
    "vstand_yaw": ([0.1, 0.5, 0.3, -0.8], [0.2, -0.4]),
    "vstand_rotor": ([0.1, 0.3, -5.0, 0.02, 0.1], [20.0, -15.0]),
}


def finite_difference_jacobians(vtype, x, u, params, rel_step=1e-7):
    """Central differences of f (shapes (n, n), (n, m)) for instance 0."""
    def f(xx, uu):
        return vtype.f(xx[None], uu[None], params)[0]

    def columns(v, other, wrt_x):
        cols = []
        for j in range(v.size):
            h = rel_step * max(1.0, abs(v[j]))
            plus, minus = v.copy(), v.copy()
            plus[j] += h
            minus[j] -= h
            fp = f(plus, other) if wrt_x else f(other, plus)
            fm = f(minus, other) if wrt_x else f(other, minus)
            cols.append((fp - fm) / (2.0 * h))
        return np.column_stack(cols)

    return columns(x, u, True), columns(u, x, False)


def assert_close_relative(analytic, numeric, rel=1e-6):
    """Entry-wise |analytic - numeric| <= rel * max(|analytic|, 1e-12)."""
    err = np.abs(analytic - numeric)
    bound = rel * np.maximum(np.abs(analytic), 1e-12)
    bad = np.argwhere(err > bound)
    assert bad.size == 0, f"entries {bad.tolist()} differ: analytic {analytic[tuple(bad.T)]}, fd {numeric[tuple(bad.T)]}"


@pytest.fixture(params=TYPE_NAMES)
def vtype(request):
    return get_type(request.param)


def test_registry_has_all_types():
    assert {"tandem3dof", "vstand_yaw", "vstand_rotor"} <= set(TYPE_NAMES)
    for name in TYPE_NAMES:
        assert name in PERTURBATIONS and name in SPREADS, f"add {name} to the common test tables"


def test_signals_and_sizes(vtype):
    assert len(vtype.outputs) == len(vtype.output_states) <= vtype.m
    H = vtype.output_matrix()
    assert H.shape == (vtype.p, vtype.n)
    assert all(0 <= k < vtype.n for k in vtype.angle_states)
    assert vtype.friction_axis is None or all(0 <= k < vtype.n for k in vtype.friction_axis)
    assert all(0 <= r < vtype.n and 0 <= a < vtype.n and r != a for r, a in vtype.rate_of.items())
    assert vtype.default_param_set in vehicles.shipped_param_sets(vtype.name)


def test_shipped_sets_load(vtype):
    for name in vehicles.shipped_param_sets(vtype.name):
        params = vehicles.instance_params(vtype, [load_param_set(name, vtype)])
        x0, u0 = vtype.trim(params)
        np.testing.assert_allclose(vtype.f(x0, u0, params), 0.0, atol=1e-10)


def test_trim_is_equilibrium_within_limits(vtype):
    params = default_params(vtype)
    x0, u0 = vtype.trim(params)
    assert x0.shape == (1, vtype.n) and u0.shape == (1, vtype.m)
    np.testing.assert_allclose(vtype.f(x0, u0, params), 0.0, atol=1e-10)
    lo, hi = vtype.input_limits(params)
    assert np.all(lo < u0) and np.all(u0 < hi)


@pytest.mark.parametrize("where", ["trim", "perturbed"])
def test_jacobians_match_finite_differences(vtype, where):
    params = default_params(vtype)
    x0, u0 = vtype.trim(params)
    x, u = x0[0].copy(), u0[0].copy()
    if where == "perturbed":
        dx, du = PERTURBATIONS[vtype.name]
        x += dx
        u += du
    A, B = vtype.jacobians(x[None], u[None], params)
    A_fd, B_fd = finite_difference_jacobians(vtype, x, u, params)
    assert_close_relative(A[0], A_fd)
    assert_close_relative(B[0], B_fd)


def test_batch_of_100_spread_instances(vtype):
    base = load_param_set(vtype.default_param_set, vtype)
    params = spread_params(vtype, base, 100, SPREADS[vtype.name], seed=7)
    assert len(params) == 100
    x0, u0 = vtype.trim(params)
    dx, du = PERTURBATIONS[vtype.name]
    x, u = x0 + dx, u0 + du
    f = vtype.f(x, u, params)
    A, B = vtype.jacobians(x, u, params)
    assert f.shape == (100, vtype.n) and A.shape == (100, vtype.n, vtype.n) and B.shape == (100, vtype.n, vtype.m)
    np.testing.assert_allclose(vtype.f(x0, u0, params), 0.0, atol=1e-9)
    for i in (0, 41, 99):  # batch rows equal single-instance evaluations
        one = params.take([i])
        np.testing.assert_array_equal(vtype.f(x[i:i + 1], u[i:i + 1], one)[0], f[i])
        np.testing.assert_array_equal(vtype.jacobians(x[i:i + 1], u[i:i + 1], one)[0][0], A[i])
    models = vtype.linearise(params)
    assert len(models) == 100 and len({m.A.tobytes() for m in models}) > 1


def test_linearisation_equals_the_compiled_jacobians_bit_for_bit(vtype):
    """linearise runs the jac kernel's Python source (no compiler start-up): the same numbers as the compiled
    batch kernel, at every shipped set's trim and at 100 spread instances off trim."""
    for name in vehicles.shipped_param_sets(vtype.name):
        params = vehicles.instance_params(vtype, [load_param_set(name, vtype)])
        x0, u0 = vtype.trim(params)
        A, B = vtype.jacobians(x0, u0, params)
        model = vtype.linearise(params)[0]
        np.testing.assert_array_equal(model.A, A[0] + 0.0)
        np.testing.assert_array_equal(model.B, B[0] + 0.0)
    params = spread_params(vtype, load_param_set(vtype.default_param_set, vtype), 100, SPREADS[vtype.name], seed=3)
    x0, u0 = vtype.trim(params)
    dx, du = PERTURBATIONS[vtype.name]
    for compiled, interpreted in zip(vtype.jacobians(x0 + dx, u0 + du, params),
                                     vtype._jacobians_interpreted(x0 + dx, u0 + du, params)):
        np.testing.assert_array_equal(compiled, interpreted)


def test_unknown_parameter_refused(vtype):
    base = load_param_set(vtype.default_param_set, vtype)
    with pytest.raises(ModelError, match=r"fleet\[0\]\.bogus: unknown parameter"):
        vtype.make_params([{**base, "bogus": 1.0}], ["fleet[0]"])


def test_missing_parameter_refused(vtype):
    base = load_param_set(vtype.default_param_set, vtype)
    first = vtype.param_names[0]
    del base[first]
    with pytest.raises(ModelError, match=rf"\.{first}: missing parameter"):
        vtype.make_params([base])


@pytest.mark.parametrize("bad", [math.nan, math.inf, "abc"])
def test_non_finite_or_non_numeric_refused(vtype, bad):
    base = load_param_set(vtype.default_param_set, vtype)
    name = vtype.param_names[1]
    with pytest.raises(ModelError, match=rf"\.{name}: must be"):
        vtype.make_params([{**base, name: bad}])


def test_wrong_array_shapes_refused(vtype):
    params = default_params(vtype, 3)
    x0, u0 = vtype.trim(params)
    with pytest.raises(ModelError, match=r"state array must have shape \(3, \d+\)"):
        vtype.f(x0[:2], u0, params)
    with pytest.raises(ModelError, match=r"state array must have shape"):
        vtype.f(x0[:, :-1], u0, params)
    with pytest.raises(ModelError, match=r"input array must have shape \(3, \d+\)"):
        vtype.jacobians(x0, u0[:, :1], params)


def test_unknown_type_refused():
    with pytest.raises(ModelError, match=r"unknown vehicle type 'nope'; known: .*vstand_rotor"):
        get_type("nope")


# ---------------------------------------------------------------- tandem3dof (Liu & Nowotny)
def test_tandem3dof_table2():
    """Liu & Nowotny Table 2: eps'' = 0.398 (V_f + V_b), theta'' = 2.44 (V_f - V_b), lambda'' = -0.526 theta."""
    vtype = get_type("tandem3dof")
    lm = vtype.linearise(default_params(vtype))[0]
    assert lm.B[3, 0] == pytest.approx(0.398, rel=0.01) and lm.B[3, 1] == pytest.approx(0.398, rel=0.01)
    assert lm.B[4, 0] == pytest.approx(2.44, rel=0.01) and lm.B[4, 1] == pytest.approx(-2.44, rel=0.01)
    assert lm.A[5, 1] == pytest.approx(-0.526, rel=0.01)


def test_tandem3dof_counterweight_check():
    vtype = get_type("tandem3dof")
    base = load_param_set("tandem3dof-quanser", vtype)
    with pytest.raises(ModelError, match=r"\.m_w: counterweight moment .* cannot hover"):
        vtype.make_params([{**base, "m_h": 1.308, "m_w": 1.924, "l_a": 0.66, "l_w": 0.47}])
