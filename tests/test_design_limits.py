"""Decentralized designs report progress, stop at design.time_limit with a clear message, and can
start from the certified LMI gain (design.start: lmi)."""

from __future__ import annotations

import copy
import io
from pathlib import Path

import pytest
import yaml

import designs
from fleet.experiment import ExperimentError, resolve_experiment
from fleet.pipeline import design_strategies, prepare
from fleet.progress import DesignProgress

ROOT = Path(__file__).resolve().parents[1]
BASE = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())


def experiment(**design):
    doc = copy.deepcopy(BASE)
    doc["design"].update(design)
    doc["design"]["strategies"] = ["serial", "decentralized"]
    return resolve_experiment(doc, ROOT / "experiments" / "x.yaml")


def test_progress_is_called_every_iteration_with_falling_cost():
    exp = experiment()
    prep = prepare(exp)
    serial = designs.design(prep.aug, "serial", exp.strategies[0].Q, exp.strategies[0].R, X0=exp.strategies[0].X0)
    seen = []
    dec = designs.design(prep.aug, "decentralized", exp.strategies[0].Q, exp.strategies[0].R, X0=exp.strategies[0].X0,
                         start=serial, progress=lambda *a: seen.append(a))
    assert len(seen) == dec.iterations and seen[0][0] == 0
    costs = [c for _, c, _, _ in seen]
    assert all(b <= a for a, b in zip(costs, costs[1:])) and dec.cost <= costs[-1]
    assert seen[0][1] == pytest.approx(serial.cost)


def test_the_time_limit_stops_the_design_with_a_clear_message():
    exp = experiment(time_limit=1e-9)
    with pytest.raises(ExperimentError, match=r"x\.yaml: design\.strategies\.decentralized: decentralized design: "
                                              r"structured design stopped at its time limit of 1e-09 s after 0 "
                                              r"iterations.*raise design\.time_limit"):
        design_strategies(exp, prepare(exp))


def test_progress_lines_appear_only_after_a_second():
    out = io.StringIO()
    progress = DesignProgress("decentralized", stream=out)
    progress(0, 10.0, 1e-2, 0.1)
    assert out.getvalue() == ""
    progress.t0 -= 2.0
    progress(3, 9.0, 1e-4, 2.1)
    assert out.getvalue() == "designing decentralized: iteration 3, J = 9, relative gradient 1.00e-04, 2.1 s\n"


def test_lmi_start_reaches_the_same_optimum_as_the_serial_start():
    serial_start = experiment()
    lmi_start = experiment(start="lmi")
    a = design_strategies(serial_start, prepare(serial_start))["decentralized"]
    b = design_strategies(lmi_start, prepare(lmi_start))["decentralized"]
    assert "LMI gain" in b.solver and "serial design" in a.solver
    assert b.cost == pytest.approx(a.cost, rel=1e-5)
