"""Actuator limits belong to the truth plant; the controller clamps with its design model's limits."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fleet.experiment import load_experiment
from fleet.pipeline import prepare
from fleet.bus.drivers import SimDriver
from fleet.sim.build import build_controller, build_plant

ROOT = Path(__file__).resolve().parents[1]


def _experiment(**plant):
    exp = load_experiment(ROOT / "experiments" / "liu2006_elevation_step.yaml")
    for v in exp.vehicles:
        v.plant = v.plant.model_copy(update=plant)
    return exp


def _fly(exp, prep, u, ticks=50):
    driver = SimDriver(exp, 0, prep.models[0])
    driver.open()
    for _ in range(ticks):
        driver.read_sensors()
        driver.write_actuators(u)
        driver.step()
    return driver.truth()


def test_simulated_rig_applies_its_limit_whatever_it_is_sent():
    exp = _experiment()
    prep = prepare(exp)
    vt = exp.vehicles[0].vtype
    lo, hi = vt.input_limits(vt.make_params([exp.vehicles[0].params]))
    out_of_range = _fly(exp, prep, np.array([1e3, -1e3]))
    at_limit = _fly(exp, prep, np.array([hi[0][0], lo[0][1]]))
    np.testing.assert_array_equal(out_of_range, at_limit)
    inside = _fly(exp, prep, np.array([hi[0][0] * 0.5, lo[0][1] * 0.5]))
    assert not np.array_equal(inside, at_limit)


def test_plant_saturation_off_means_the_plant_only():
    exp = _experiment(saturation=False)
    prep = prepare(exp)
    plant = build_plant(exp, prep.models)[0]
    assert np.all(np.isinf(plant.lo)) and np.all(np.isinf(plant.hi))
    K = np.zeros((plant.u0.size, prep.aug.A.shape[0]))
    ctrl = build_controller(exp, K, prep.aug.Ce, prep.aug.De, plant, prep.models)
    vt = exp.vehicles[0].vtype
    lo, hi = vt.input_limits(vt.make_params([exp.vehicles[0].design_params]))
    np.testing.assert_array_equal(ctrl.lo[:2], lo[0])
    np.testing.assert_array_equal(ctrl.hi[:2], hi[0])
    assert np.all(np.isfinite(ctrl.lo)) and np.all(np.isfinite(ctrl.hi))
