"""Multi-model (robust) structured designs and the sparsity-promoting link search."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import designs
import vehicles
from designs.robust import MultiModelLQ, _problems, multi_model_cost, robust_design
from designs.sparsity import sparsity_sweep

VT = vehicles.get_type("tandem3dof")
BASE = vehicles.load_param_set("tandem3dof-liu2006", VT)
Q = np.diag([100, 10, 100, 1, 1, 1, 50, 10.0])
R = np.eye(2)
IDS = ["heli1", "heli2", "heli3"]


def fleet(masses, ts=None, n=3):
    P = VT.make_params([{**BASE, "m_h": m} for m in masses[:n]])
    aug = designs.build_augmented(VT.linearise(P, IDS[:n]), designs.Topology.serial_chain(n))
    return aug if ts is None else aug.discretise(ts)


MODEL_SET = [[1.44, 1.44, 1.44], [1.50, 1.55, 1.60], [1.60, 1.60, 1.65], [1.65, 1.55, 1.50]]


@pytest.mark.parametrize("objective, ts", [("average", None), ("worst_case", None), ("average", 0.01)])
def test_multi_model_gradient_and_hessian_match_finite_differences(objective, ts):
    systems = [fleet(m, ts) for m in MODEL_SET]
    nominal = designs.design(systems[0], "decentralized", Q, R)
    mask = designs.block_diagonal(systems[0])
    temperature = 0.01 * nominal.cost if objective == "worst_case" else None
    prob = MultiModelLQ(_problems(systems, Q, R, "identity", mask), np.full(4, 0.25), temperature)
    K = nominal.K
    pt = prob.point(K)
    g = pt.gradient()
    rng = np.random.default_rng(0)
    D = rng.standard_normal(K.shape) * mask
    h = 1e-6 * np.linalg.norm(K) / np.linalg.norm(D)
    fd = (prob.point(K + h * D).cost - prob.point(K - h * D).cost) / (2 * h)
    assert np.sum(g * D) == pytest.approx(fd, rel=1e-6)
    # the summed gradient is the sum of the single-model gradients (each checked in test_designs_lq)
    J, costs, _ = multi_model_cost(systems, K, Q, R, mask=mask)
    assert J == pytest.approx(np.mean(costs)) and costs[0] == pytest.approx(nominal.cost, rel=1e-10)
    fd_h = (prob.point(K + h * D).gradient() - prob.point(K - h * D).gradient()) / (2 * h)
    assert np.allclose(prob.hessp(pt, D), fd_h * mask, rtol=1e-4, atol=1e-6 * np.abs(fd_h).max())


def test_robust_designs_beat_the_nominal_design_on_the_model_set():
    systems = [fleet(m) for m in MODEL_SET]
    nominal = designs.design(systems[0], "decentralized", Q, R)
    mask = designs.block_diagonal(systems[0])
    J_nom, costs_nom, _ = multi_model_cost(systems, nominal.K, Q, R, mask=mask)
    avg = {s: robust_design(systems, s, Q, R) for s in ("serial", "decentralized", "centralized")}
    assert avg["decentralized"].cost <= J_nom
    assert avg["centralized"].cost <= avg["decentralized"].cost <= avg["serial"].cost
    assert np.all(avg["decentralized"].max_real_eigenvalue < 0)
    assert np.all(avg["decentralized"].K[mask == 0] == 0)
    worst = robust_design(systems, "decentralized", Q, R, objective="worst_case")
    assert worst.cost <= costs_nom.max()
    assert worst.cost <= avg["decentralized"].costs.max() + 1e-9 * worst.cost
    assert worst.cost == pytest.approx(worst.costs.max())


def test_robust_design_refuses_a_start_that_destabilises_a_model():
    systems = [fleet(m) for m in MODEL_SET] + [fleet([1.8, 1.8, 1.8])]
    nominal = designs.design(systems[0], "decentralized", Q, R)
    with pytest.raises(designs.DesignError, match=r"does not stabilise every model.*\[4\]"):
        robust_design(systems, "decentralized", Q, R, start=nominal.K)


@pytest.mark.slow
def test_sparsity_search_spans_decentralized_to_centralized():
    aug = fleet([1.44] * 3)
    sweep = sparsity_sweep(aug, Q, R, gammas=[0.0, 0.01, 0.1, 10.0])
    first, last = sweep.points[0], sweep.points[-1]
    cen = designs.design(aug, "centralized", Q, R)
    assert first.n_links == 6 and np.allclose(first.polished.K, cen.K)
    ser = designs.design(aug, "serial", Q, R)
    dec = designs.design(aug, "decentralized", Q, R, start=ser)
    assert last.n_links == 0 and np.allclose(last.polished.K, dec.K)
    links = [p.n_links for p in sweep.points]
    assert links == sorted(links, reverse=True)
    costs = [p.polished.cost for p in sweep.points]
    assert all(cen.cost * (1 - 1e-9) <= c <= dec.cost * (1 + 1e-9) for c in costs)
    assert sweep.to_json()["possible_links"] == 6


def test_design_models_in_an_experiment_gives_the_multi_model_counterparts(tmp_path):
    import yaml

    from fleet.experiment import ExperimentError, load_experiment, resolve_experiment
    from fleet.pipeline import design_strategies, prepare
    from fleet.robust_models import model_systems

    path = Path(__file__).resolve().parents[1] / "experiments" / "liu2006_heavy_rigs_robust.yaml"
    exp = load_experiment(path)
    prep = prepare(exp)
    result = design_strategies(exp, prep)
    systems = model_systems(exp, prep)
    assert len(systems) == 4
    spec = exp.strategy("decentralized")
    J, _, _ = multi_model_cost(systems, result["decentralized"].K, spec.Q, spec.R, spec.X0)
    assert J == pytest.approx(result["decentralized"].cost, rel=1e-10)
    assert result["centralized"].cost <= result["decentralized"].cost <= result["serial"].cost
    doc = yaml.safe_load(path.read_text())
    doc["design"]["models"]["sets"].append({"heli9": {"m_h": 1.5}})
    bad = resolve_experiment(doc, tmp_path / "bad.yaml")
    with pytest.raises(ExperimentError, match=r"bad.yaml: design.models.sets\[3\].heli9: neither a vehicle id"):
        design_strategies(bad, prepare(bad))


def test_robust_design_json_gives_every_model_its_damping_and_slowest_time_constant():
    from designs.modes import REPORT_FLOOR, dominant_modes
    from fleet.experiment import load_experiment
    from fleet.pipeline import design_strategies, prepare
    from fleet.robust_models import model_systems

    path = Path(__file__).resolve().parents[1] / "experiments" / "liu2006_heavy_rigs_robust.yaml"
    exp = load_experiment(path)
    prep = prepare(exp)
    design = design_strategies(exp, prep, ["decentralized"])["decentralized"]
    doc = json.loads(json.dumps(design.to_json()))  # as design-decentralized.json holds it
    systems = model_systems(exp, prep)
    assert len(doc["models"]) == len(doc["eigenvalues"]) == len(systems) == 4
    for k, (system, model) in enumerate(zip(systems, doc["models"])):
        lam = np.linalg.eigvals(system.A - system.B @ design.K)
        zeta, tau = dominant_modes(lam, system.sample_period, REPORT_FLOOR)
        assert model["model"] == k and model["stable"]
        assert model["dominant_damping"] == pytest.approx(zeta, rel=1e-6)
        assert model["slowest_time_constant_s"] == pytest.approx(tau, rel=1e-6)
        got = np.array([complex(re, im) for re, im in doc["eigenvalues"][k]])
        assert np.allclose(np.sort_complex(got), np.sort_complex(lam), rtol=1e-6, atol=1e-8)
