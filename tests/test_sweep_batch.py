"""Batched simulation equals the single-run simulator bit for bit (fleet.sweep.batch)."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml

from fleet.experiment import load_experiment, resolve_experiment
from fleet.pipeline import gains, prepare, run_strategy, strategy_report
from fleet.sweep.batch import Run, simulate_many

ROOT = Path(__file__).resolve().parents[1]
ELEVATION = ROOT / "experiments" / "liu2006_elevation_step.yaml"
FIELDS = ("t", "r", "z", "c", "x", "u", "xi")


def scenario(changes: dict, duration: float = 2.0):
    doc = yaml.safe_load(ELEVATION.read_text())
    doc["run"]["duration"] = duration
    for key, value in changes.items():
        if key == "m_h":
            doc["fleet"][1]["params"] = {"set": "tandem3dof-liu2006", "m_h": value}
        elif key == "noise":
            doc["plant"]["noise"] = {"elevation": value}
        elif key == "seed":
            doc["plant"]["seed"] = value
        elif key == "step":
            doc["reference"]["elevation"][0]["step"]["magnitude"] = value
        elif key == "limit":
            doc["run"]["divergence_limit"] = value
        elif key == "motor_lag":
            doc["plant"]["motor_lag"] = value
    return resolve_experiment(copy.deepcopy(doc), ELEVATION)


def single_and_run(exp, strategy: str):
    prep = prepare(exp)
    K, laws = gains(exp, prep, strategy)
    log, report = run_strategy(exp, prep, strategy, progress=False)
    return log, report, Run(exp, K, prep.aug.Ce, prep.aug.De, prep.models, laws)


def assert_same(a, b):
    for name in FIELDS:
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    assert (a.status, a.message) == (b.status, b.message)


def test_a_batch_of_one_is_fleet_run_bit_for_bit():
    exp = load_experiment(ELEVATION)
    exp.run.duration = 3.0
    log, report, run = single_and_run(exp, "decentralized")
    batched = simulate_many([run])[0]
    assert_same(batched, log)
    assert strategy_report(exp, prepare(exp), "decentralized", run.K, run.laws, batched) == report


def test_every_scenario_of_a_batch_is_its_own_single_run():
    cases = [({}, "serial"), ({"m_h": 1.6, "noise": 0.05, "seed": 3}, "decentralized"),
             ({"m_h": 1.5, "step": 5.0, "motor_lag": 0.02}, "centralized"), ({"seed": 7, "noise": 0.02}, "serial")]
    singles = [single_and_run(scenario(changes), strategy) for changes, strategy in cases]
    logs = simulate_many([s[2] for s in singles])
    for (log, report, run), batched in zip(singles, logs):
        assert_same(batched, log)
        assert strategy_report(run.exp, prepare(run.exp), report["strategy"], run.K, run.laws, batched) == report
    assert not np.array_equal(logs[0].z, logs[3].z)  # the scenarios really differ


def test_a_divergent_scenario_is_a_result_and_the_others_are_unchanged():
    # a 0.1 rad runaway limit: the 10 deg step (0.17 rad) runs away, the 2 deg steps do not
    cases = [({"limit": 0.1, "step": 2.0}, "serial"), ({"limit": 0.1, "step": 10.0}, "serial"),
             ({"limit": 0.1, "step": 2.0, "m_h": 1.6}, "centralized")]
    singles = []
    for changes, strategy in cases:
        exp = scenario(changes)
        prep = prepare(exp)
        K, laws = gains(exp, prep, strategy)
        log, _ = run_strategy(exp, prep, strategy, progress=False)
        singles.append((log, Run(exp, K, prep.aug.Ce, prep.aug.De, prep.models, laws)))
    logs = simulate_many([s[1] for s in singles])
    assert [log.status for log in logs] == ["completed", "aborted: runaway state", "completed"]
    assert "at t = " in logs[1].message
    for (log, _), batched in zip(singles, logs):
        assert_same(batched, log)


@pytest.mark.parametrize("strategy", ["serial", "centralized"])
def test_stacks_split_by_time_grid(strategy):
    a, b = scenario({}, duration=1.0), scenario({"m_h": 1.6}, duration=1.5)
    singles = [single_and_run(exp, strategy) for exp in (a, b)]
    logs = simulate_many([s[2] for s in singles])
    for (log, _, _), batched in zip(singles, logs):
        assert_same(batched, log)


def test_a_mixed_fleet_batch_pads_like_the_single_run():
    # vehicles of different state and input widths: the per-vehicle logs are NaN-padded as in fleet run
    doc = yaml.safe_load((ROOT / "experiments" / "mixed_fleet_elevation.yaml").read_text())
    doc["run"]["duration"] = 1.5
    singles = []
    for strategy, mass in (("serial", None), ("centralized", 1.6)):
        d = copy.deepcopy(doc)
        if mass is not None:
            d["fleet"][0]["params"] = {"set": "tandem3dof-liu2006", "m_h": mass}
        singles.append(single_and_run(resolve_experiment(d, ROOT / "experiments" / "mixed_fleet_elevation.yaml"),
                                      strategy))
    logs = simulate_many([s[2] for s in singles])
    assert np.isnan(logs[0].x[:, 1, -1]).all()  # the stand has fewer states than the helicopter
    for (log, _, _), batched in zip(singles, logs):
        assert_same(batched, log)


def test_scenarios_that_change_only_the_truth_share_one_design_per_process(tmp_path):
    from fleet.sweep import evaluate as ev
    from fleet.sweep.scenarios import base_document

    exp = load_experiment(ELEVATION)
    exp.run.duration = 1.5
    base = base_document(exp)
    truth = [ev.Unit(f"s{k}", "decentralized", [(("fleet", 1, "params", "m_h"), 1.44 * (1 + 0.05 * k))])
             for k in range(3)]
    heavier = ev.Unit("q", "decentralized", [(("design", "Q"), [1.0] * 8)])
    ev.clear_design_cache()
    rows = ev.evaluate(base, str(ELEVATION), truth[:2]) + ev.evaluate(base, str(ELEVATION), truth[2:] + [heavier])
    assert len(ev._designs) == 2  # the three truth scenarios share a design; the new weights have their own
    assert all(r["status"] == "completed" for r in rows)
    for unit, shared in zip(truth + [heavier], rows):
        ev.clear_design_cache()
        fresh = ev.evaluate(base, str(ELEVATION), [unit])[0]
        assert fresh.keys() == shared.keys()
        assert all(fresh[k] == shared[k] or (fresh[k] != fresh[k] and shared[k] != shared[k]) for k in fresh)


def test_runs_from_rest_stack_with_the_others_and_fly_again_after_a_divergence():
    # two runs take off from rest; the 10 deg step runs away (0.1 rad limit), so the other two are
    # prepared (their take-off flown) and stacked again: every log is its single run's, take-off included
    cases = [(10.0, "rest", None), (2.0, "rest", None), (2.0, None, 1.6)]
    singles = [single_and_run(at_200_hz(*case), "serial") for case in cases]
    logs = simulate_many([s[2] for s in singles])
    assert [log.status for log in logs] == ["aborted: runaway state", "completed", "completed"]
    for (log, _, _), batched in zip(singles, logs):
        assert_same(batched, log)
        assert (batched.ascent is None) == (log.ascent is None)
        if log.ascent is not None:
            assert np.array_equal(batched.ascent.x, log.ascent.x, equal_nan=True)
            assert batched.meta["ascent"] == log.meta["ascent"]
    assert logs[0].ascent is not None and logs[1].ascent.seconds.max() > 0


def at_200_hz(step: float, initial: str | None, m_h: float | None):
    """A 2 s elevation step at 200 Hz (the take-off from rest runs tick by tick in Python), 0.1 rad limit."""
    doc = yaml.safe_load(ELEVATION.read_text())
    doc["run"].update(duration=2.0, control_rate=200, divergence_limit=0.1)
    doc["reference"]["elevation"][0]["step"]["magnitude"] = step
    if initial:
        doc["initial"] = initial
    if m_h:
        doc["fleet"][1]["params"] = {"set": "tandem3dof-liu2006", "m_h": m_h}
    return resolve_experiment(doc, ELEVATION)
