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
