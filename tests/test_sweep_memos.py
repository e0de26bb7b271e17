"""The per-process memos of a sweep (fleet.memo) give what a cold computation gives, scenario by scenario:
a warm memo never hands one scenario's controller limits, vehicle truth or reference to another."""

from __future__ import annotations

import copy
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from fleet.experiment import resolve_experiment
from fleet.limits import input_limits
from fleet.memo import Memo, clear_all
from fleet.reference import reference_signal, sampled
from fleet.sim.build import controller_input_limits
from fleet.sweep import evaluate as ev
from fleet.sweep.scenarios import base_document
from fleet.vehicle_truth import vehicle_truth

ROOT = Path(__file__).resolve().parents[1]
ELEVATION = ROOT / "experiments" / "liu2006_elevation_step.yaml"


def experiment(duration: float = 1.5, **params):
    """The shipped elevation step; ``params``: truth parameters of the second vehicle."""
    doc = yaml.safe_load(ELEVATION.read_text())
    doc["run"]["duration"] = duration
    if params:
        doc["fleet"][1]["params"] = {"set": "tandem3dof-liu2006", **params}
    return resolve_experiment(copy.deepcopy(doc), ELEVATION)


def same_rows(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(a[k] == b[k] or (isinstance(a[k], float) and math.isnan(a[k])
                                                          and math.isnan(b[k])) for k in a)


def test_a_memo_keeps_its_newest_keys_and_forgets_an_exception():
    memo = Memo(2)
    calls = []
    for key in ("a", "b", "a", "c"):  # "b" is the least recently used when "c" arrives
        memo.get(key, lambda key=key: calls.append(key) or key.upper())
    assert calls == ["a", "b", "c"] and len(memo) == 2
    assert memo.get("b", lambda: "again") == "again"
    with pytest.raises(ZeroDivisionError):
        memo.get("x", lambda: 1 / 0)
    assert memo.get("x", lambda: "made") == "made"
    clear_all()
    assert len(memo) == 0


def test_controller_limits_follow_each_scenarios_drawn_limits():
    clear_all()
    wide, narrow = experiment(), experiment(V_max=4.0)
    limits = [controller_input_limits(e) for e in (wide, narrow, wide, narrow)]  # warm from the second call on
    for exp, (lo, hi) in zip((wide, narrow, wide, narrow), limits):
        expected = input_limits(exp)
        assert np.array_equal(lo, expected[0]) and np.array_equal(hi, expected[1])
    assert limits[1][1][2] == 4.0 and limits[0][1][2] == 5.0  # vehicle 2's first motor
    limits[0][1][:] = 0.0  # the caller's own copy
    assert controller_input_limits(wide)[1][2] == 5.0


def test_vehicle_truths_follow_the_parameters_and_are_read_only():
    clear_all()
    vtype = experiment().vehicles[0].vtype
    base = experiment().vehicles[0].params
    light, heavy = vehicle_truth(vtype, base, "a"), vehicle_truth(vtype, {**base, "m_h": 1.6}, "b")
    assert heavy.u0[0] > light.u0[0]  # a heavier rig hovers at a higher voltage
    assert vehicle_truth(vtype, dict(base), "c") is light
    with pytest.raises(ValueError):
        light.u0[0] = 0.0


def test_sampled_references_follow_the_segments_and_are_the_callers_own():
    clear_all()
    exp = experiment()
    higher = replace(exp, reference={"elevation": [{"step": {"time": 1.0, "magnitude": 20.0}}]})
    first, other, again = sampled(exp), sampled(higher), sampled(exp)
    t = np.arange(exp.run.ticks) * exp.control_period
    units = [s.unit for s in exp.vehicles[0].vtype.outputs]
    for e, r in ((exp, first), (higher, other), (exp, again)):
        assert np.array_equal(r, reference_signal(e.reference, e.channels, units, t, exp.control_period))
    assert not np.array_equal(first, other)
    first[:] = 1.0
    assert not np.array_equal(sampled(exp), first)


def test_scenarios_drawn_in_one_task_give_the_rows_of_a_fresh_worker():
    exp = experiment()
    base = base_document(exp)
    draws = [{"m_h": 1.44, "V_max": 5.0}, {"m_h": 1.6, "V_max": 4.0}, {"m_h": 1.5, "V_max": 4.5}]
    units = [ev.Unit(f"s{k}", strategy, [(("fleet", 1, "params", name), value) for name, value in d.items()])
             for k, d in enumerate(draws) for strategy in ("serial", "decentralized")]
    ev.clear_design_cache()
    warm = ev.evaluate(base, str(ELEVATION), units)
    assert all(r["status"] == "completed" for r in warm)
    for unit, row in zip(units, warm):
        ev.clear_design_cache()
        assert same_rows(ev.evaluate(base, str(ELEVATION), [unit])[0], row), unit
    heli2 = [k for k in warm[0] if k.startswith("peak.heli2.")]  # the drawn rig's inputs
    assert heli2 and all(warm[0][k] != warm[2][k] for k in heli2) and warm[0]["input_use"] != warm[2]["input_use"]


def test_references_that_differ_deep_inside_a_long_array_are_kept_apart():
    clear_all()
    exp = experiment()
    points = np.column_stack([np.linspace(0.0, 1.5, 2000), np.zeros(2000)])  # numpy abbreviates this repr
    moved = points.copy()
    moved[1000, 1] = 5.0
    first, second = (sampled(replace(exp, reference={"elevation": [{"waypoints": {"points": p}}]}))
                     for p in (points, moved))
    assert not np.array_equal(first, second)
