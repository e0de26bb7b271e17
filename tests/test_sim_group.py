"""A rig host's simulated plants in one :class:`fleet.bus.simgroup.SimGroup`: one compiled call per
advance, every vehicle bit for bit what it is alone, also when only some are due (misses)."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest

from fleet.bus.drivers import SimDriver
from fleet.bus.rigrun import RigRun
from fleet.bus.safety import SafetyConfig, SafetySupervisor
from fleet.bus.simgroup import SimGroup
from fleet.experiment import load_experiment
from fleet.pipeline import prepare

ROOT = Path(__file__).resolve().parents[1]


def test_grouped_plants_advance_together_and_equal_the_solo_ones_bit_for_bit():
    exp = load_experiment(ROOT / "experiments" / "mixed_fleet_elevation.yaml")  # two vehicle types
    prep = prepare(exp)
    everyone = list(range(exp.N))
    group = SimGroup(exp, everyone, prep.models)
    grouped = [SimDriver(exp, i, prep.models[i], group) for i in everyone]
    solo = [SimDriver(exp, i, prep.models[i]) for i in everyone]
    for d in grouped + solo:
        d.open()
    rng = np.random.default_rng(3)
    ticks, batches = 300, 0
    for k in range(ticks):
        due = everyone if k % 7 else [i for i in everyone if rng.random() < 0.5] or [0]  # misses: some later
        later = [i for i in everyone if i not in due]
        batches += 1 + bool(later)
        for batch in (due, later):
            with group.together():
                for i in batch:
                    u = solo[i].u0 * (1.0 + 0.05 * rng.standard_normal(solo[i].u0.size))
                    grouped[i].write_actuators(u)
                    solo[i].write_actuators(u)
                    grouped[i].step()
                    solo[i].step()
        for i in everyone:
            np.testing.assert_array_equal(grouped[i].truth(), solo[i].truth())
            np.testing.assert_array_equal(grouped[i].read_sensors(), solo[i].read_sensors())
    assert batches > ticks and group.calls == batches  # one call per batch: all at once, or the due ones, then the rest


def test_a_vehicle_that_is_not_due_keeps_its_state_while_the_others_advance():
    exp = load_experiment(ROOT / "experiments" / "liu2006_elevation_step.yaml")
    prep = prepare(exp)
    group = SimGroup(exp, [0, 1, 2], prep.models)
    drivers = [SimDriver(exp, i, prep.models[i], group) for i in range(3)]
    for d in drivers:
        d.open()
        d.write_actuators(d.u0 * 1.3)  # a climb: every state moves once advanced
    before = [d.truth() for d in drivers]
    with group.together():
        drivers[0].step()
        drivers[2].step()
        np.testing.assert_array_equal(drivers[0].truth(), before[0])  # deferred to the end of the block
    assert group.calls == 1
    assert not np.array_equal(drivers[0].truth(), before[0]) and not np.array_equal(drivers[2].truth(), before[2])
    np.testing.assert_array_equal(drivers[1].truth(), before[1])


def test_a_descent_on_another_thread_waits_for_the_block():
    """The rig's main thread steps a descending vehicle while the command callback holds a block:
    the step joins the block's call instead of racing it."""
    exp = load_experiment(ROOT / "experiments" / "liu2006_elevation_step.yaml")
    prep = prepare(exp)
    group = SimGroup(exp, [0, 1], prep.models)
    drivers = [SimDriver(exp, i, prep.models[i], group) for i in range(2)]
    for d in drivers:
        d.open()
    entered, release = threading.Event(), threading.Event()

    def callback():
        with group.together():
            drivers[0].step()
            entered.set()
            release.wait(5)

    t = threading.Thread(target=callback)
    t.start()
    entered.wait(5)
    stepper = threading.Thread(target=drivers[1].step)
    stepper.start()
    stepper.join(0.2)
    assert stepper.is_alive()  # blocked on the group's lock, not advancing under the block
    release.set()
    t.join(5)
    stepper.join(5)
    assert group.calls == 2 and not group.due.any()


def test_a_vehicle_stepped_twice_before_its_plant_advanced_is_an_error():
    exp = load_experiment(ROOT / "experiments" / "liu2006_elevation_step.yaml")
    prep = prepare(exp)
    group = SimGroup(exp, [0, 1], prep.models)
    driver = SimDriver(exp, 0, prep.models[0], group)
    driver.open()
    with pytest.raises(RuntimeError, match="stepped twice"):
        with group.together():
            driver.step()
            driver.step()


def test_a_runaway_in_a_grouped_plant_faults_its_run_when_the_tick_closes():
    """The runaway check of a rig host's plants (code 8) comes after the group's one call, at the
    tick's close; the other vehicle of the group flies on."""
    exp = load_experiment(ROOT / "experiments" / "liu2006_elevation_step.yaml")
    prep = prepare(exp)
    group = SimGroup(exp, [0, 1], prep.models)
    drivers = [SimDriver(exp, i, prep.models[i], group) for i in range(2)]
    runs = []
    for i, d in enumerate(drivers):
        d.open()
        vt = exp.vehicles[i].vtype
        safety = SafetySupervisor(SafetyConfig.for_vehicle(vt.name), vt, prep.models[i], exp.control_period)
        limit = 1e-9 if i == 0 else 1e6  # heli1: any motion is a runaway
        runs.append(RigRun(i, vt, d, safety, False, d.u0.copy(), prep.models[i].x0, limit))
    for run in runs:
        run.open_tick(0, jitter=0.0)
        run.pub_ns[0] = 1
    payload = np.concatenate([drivers[0].u0 * 1.5, np.zeros(2 * exp.vehicles[0].vtype.p)])
    with group.together():
        for run in runs:
            assert run.command(0, payload, 2) is None
            run.close_tick(check=False)
        assert runs[0].fault is None  # nothing has advanced inside the block
    for run in runs:
        run.check_tick()
    assert runs[0].fault_code == 8 and "runaway state at tick 0" in runs[0].fault
    assert runs[1].fault is None and group.calls == 1
