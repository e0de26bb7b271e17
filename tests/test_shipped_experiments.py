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
def test_trajectory_is_one_the_helicopters_can_fly():
    """liu2006_trajectory's plateaus are long enough for the whole serial chain (they were not: the
    leader peaked at 29 deg for 30 and the chain's end at 21-25 deg), and the chain settles inside the run."""
    import numpy as np

    exp = load_experiment(ROOT / "experiments" / "liu2006_trajectory.yaml")
    prep = prepare(exp)
    design_strategies(exp, prep)
    log, report = run_strategy(exp, prep, "serial", progress=False)
    assert report["status"] == "completed"
    travel = np.degrees(log.z[:, :, 1])
    assert np.all(travel.max(axis=0) > 29.5) and np.all(travel.min(axis=0) < -9.5)  # deg, the 30 / -10 plateaus
    assert np.all(np.abs(travel[-1]) < 0.8)  # deg: within 2 % of the 40 deg travel range at the end
    assert np.all(np.abs(np.degrees(log.z[-1, :, 0])) < 0.24)  # deg: elevation within 2 % of its 12 deg
