"""Every shipped experiment designs and flies all its strategies (a short run of each), so a
change in the core cannot leave one of them broken."""

from __future__ import annotations

from pathlib import Path

import pytest

from fleet.experiment import load_experiment
from fleet.pipeline import design_strategies, prepare, run_strategy

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted((ROOT / "experiments").glob("*.yaml"))


@pytest.mark.slow
@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_every_strategy_of_a_shipped_experiment_flies(path):
    exp = load_experiment(path)
    exp.run.duration = min(exp.run.duration, 2.0)
    prep = prepare(exp)
    design_strategies(exp, prep)
    for strategy in exp.strategies:
        log, report = run_strategy(exp, prep, strategy.name, progress=False)
        assert report["status"] == "completed", (strategy.name, report["message"])


@pytest.mark.slow
@pytest.mark.parametrize("name", ["liu2006_trajectory.yaml", "liu2006_trajectory_observer.yaml"])
def test_trajectory_is_one_the_helicopters_can_fly(name):
    """liu2006_trajectory's plateaus are long enough for the whole serial chain (they were not: the
    leader peaked at 29 deg for 30 and the chain's end at 21-25 deg), and the chain settles inside the
    run; the observer variant flies the same waypoints (it kept 45 s ones that did not settle)."""
    import numpy as np

    exp = load_experiment(ROOT / "experiments" / name)
    prep = prepare(exp)
    design_strategies(exp, prep)
    log, report = run_strategy(exp, prep, "serial", progress=False)
    assert report["status"] == "completed"
    travel = np.degrees(log.z[:, :, 1])
    assert np.all(travel.max(axis=0) > 29.5) and np.all(travel.min(axis=0) < -9.5)  # deg, the 30 / -10 plateaus
    assert np.all(np.abs(travel[-1]) < 0.8)  # deg: within 2 % of the 40 deg travel range at the end
    assert np.all(np.abs(np.degrees(log.z[-1, :, 0])) < 0.24)  # deg: elevation within 2 % of its 12 deg


def followers_error(report: dict) -> float:
    """The followers' summed L2 tracking error over every output (deg s^0.5): what fleet tune minimises."""
    return sum(sum(errors[1:]) for errors in report["errors"].values())


@pytest.mark.slow
def test_trajectory_followers_error_falls_from_serial_to_centralized():
    """With the tuned weights of liu2006_trajectory.yaml the followers' error falls from
    serial to decentralized to centralized (Liu & Nowotny Table 10), every design's dominant damping
    is >= 0.3, the peak inputs stay within 80 % of the +-5 V range and every vehicle ends settled."""
    import numpy as np

    exp = load_experiment(ROOT / "experiments" / "liu2006_trajectory.yaml")
    prep = prepare(exp)
    design_strategies(exp, prep)
    followers = {}
    for name in ("serial", "decentralized", "centralized"):
        log, report = run_strategy(exp, prep, name, progress=False)
        assert report["status"] == "completed"
        assert report["closed_loop"]["fleet"]["dominant_damping"] >= 0.3, name
        assert max(u["value"] for v in report["vehicles"] for u in v["peak_input"].values()) <= 4.0, name  # V
        assert np.all(np.abs(np.degrees(log.z[-1, :, 1])) < 0.8), name  # deg, 2 % of the 40 deg travel range
        assert np.all(np.abs(np.degrees(log.z[-1, :, 0])) < 0.24), name  # deg, 2 % of 12 deg
        followers[name] = followers_error(report)
    assert followers["serial"] >= followers["decentralized"] >= followers["centralized"], followers


@pytest.mark.slow
def test_robust_design_settles_on_the_heavy_rigs():
    """liu2006_heavy_rigs_robust.yaml: every strategy's every step response settles (2 %) inside the
    run on the heavy rigs, where the nominal gains of liu2006_heavy_rigs.yaml let a pitch swing grow."""
    exp = load_experiment(ROOT / "experiments" / "liu2006_heavy_rigs_robust.yaml")
    prep = prepare(exp)
    design_strategies(exp, prep)
    for name in ("serial", "decentralized", "centralized"):
        log, report = run_strategy(exp, prep, name, progress=False)
        assert report["status"] == "completed"
        for v in report["vehicles"]:
            for output, result in v["outputs"].items():
                assert result["step_response"]["settling_time"] is not None, (name, v["id"], output)
