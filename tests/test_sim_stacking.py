"""The kernels' records stack field by field (fleet.sim.stacking): every field has a rule, and the stack of
two fleets' records is the record of the fleet made of both (block-diagonal gains)."""

from __future__ import annotations

import copy
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla
import yaml

from fleet.experiment import resolve_experiment
from fleet.pipeline import prepare
from fleet.reference import reference_signal, sampled
from fleet.sim.build import build_controller, build_plant_arrays, build_sensing, extent
from fleet.sim.kernels import Controller, Plant, Sensor
from fleet.sim.stacking import Extent, Rule, stack

ROOT = Path(__file__).resolve().parents[1]
# a mixed fleet (padding: the stands have fewer states than the helicopter) and one with a Kalman filter,
# friction, encoders and differenced rates (est_* fields, fric and the sensor's index fields)
FLEETS = ("mixed_fleet_elevation", "liu2006_trajectory_observer")


@pytest.mark.parametrize("record", [Plant, Controller, Sensor])
def test_every_field_of_a_record_has_a_stacking_rule(record):
    assert tuple(record.stacking) == record._fields
    assert all(isinstance(rule, Rule) for rule in record.stacking.values())


def experiment(name: str):
    path = ROOT / "experiments" / f"{name}.yaml"
    doc = yaml.safe_load(path.read_text())
    doc["run"] = {"duration": 1.0, "control_rate": 500}
    if name == FLEETS[1]:
        doc["plant"].update(rates="difference", noise={"elevation": 0.05})
    return resolve_experiment(copy.deepcopy(doc), path)


@pytest.fixture(scope="module")
def fleets():
    rng = np.random.default_rng(3)
    out = []
    for name in FLEETS:
        exp = experiment(name)
        lay = exp.layout
        m, n_aug, Np = int(lay.uoff[-1]), int(lay.aoff[-1]), exp.N * lay.p
        sparse = lambda shape: rng.standard_normal(shape) * (rng.random(shape) < 0.5)  # noqa: E731
        out.append((exp, prepare(exp).models, sparse((m, n_aug)), sparse((Np, n_aug)), sparse((Np, lay.p))))
    return out


def assert_same_record(stacked, whole):
    assert type(stacked) is type(whole)
    for name in whole._fields:
        a, b = getattr(stacked, name), getattr(whole, name)
        assert np.asarray(a).dtype == np.asarray(b).dtype, name
        assert np.array_equal(a, b, equal_nan=True), name


def test_the_stack_of_two_fleets_is_the_fleet_of_both(fleets):
    (a, ma, Ka, Cea, Dea), (b, mb, Kb, Ceb, Deb) = fleets
    both = replace(a, vehicles=a.vehicles + b.vehicles, edges=[])
    models = ma + mb
    plants = [build_plant_arrays(a, ma), build_plant_arrays(b, mb)]
    whole_plant = build_plant_arrays(both, models)
    extents = [extent(a), extent(b)]
    assert_same_record(stack(plants, extents), whole_plant)

    ctrls = [build_controller(a, Ka, Cea, Dea, plants[0], ma), build_controller(b, Kb, Ceb, Deb, plants[1], mb)]
    whole = build_controller(both, sla.block_diag(Ka, Kb), sla.block_diag(Cea, Ceb), sla.block_diag(Dea, Deb),
                             whole_plant, models)
    assert whole.est_on.any() and np.isnan(whole_plant.fric).sum() == 0 and (whole_plant.fric[:, 0] >= 0).any()
    assert_same_record(stack(ctrls, extents), whole)

    S = [np.concatenate([p.x0, p.u0]) for p in plants]
    sensors = [build_sensing(e).sensor(s, a.control_period) for e, s in zip((a, b), S)]
    n = [e.x for e in extents]
    S_both = np.concatenate([S[0][: n[0]], S[1][: n[1]], S[0][n[0]:], S[1][n[1]:]])
    whole_sensor = build_sensing(both).sensor(S_both, a.control_period)
    assert whole_sensor.diff_rate.size > 0
    assert_same_record(stack(sensors, extents), whole_sensor)


def test_a_field_that_must_agree_is_refused_when_it_differs(fleets):
    (a, ma, *_), _ = fleets
    sensing = build_sensing(a)
    S = np.zeros(int(a.layout.xoff[-1]))
    one, other = sensing.sensor(S, 0.002), sensing.sensor(S, 0.001)
    with pytest.raises(ValueError, match="must be equal"):
        stack([one, other], [extent(a), extent(a)])


def test_a_single_record_stacks_to_itself(fleets):
    (a, ma, *_), _ = fleets
    plant = build_plant_arrays(a, ma)
    assert stack([plant], [extent(a)]) is plant
    with pytest.raises(ValueError):
        stack([plant], [])
    with pytest.raises(ValueError, match="index space"):
        from fleet.sim.stacking import Index

        Index("states")
    assert Extent(x=1, r=2).plus(Extent(x=3, u=1)) == Extent(x=4, u=1, r=2)


def test_the_reference_is_sampled_on_the_whole_run_grid():
    path = ROOT / "experiments" / "liu2006_trajectory.yaml"
    exp = resolve_experiment(yaml.safe_load(path.read_text()), path)
    Ts, ticks = exp.control_period, exp.run.ticks
    units = [s.unit for s in exp.vehicles[0].vtype.outputs]
    full = sampled(exp)
    assert full.shape == (ticks, len(exp.channels))
    assert np.array_equal(full, reference_signal(exp.reference, exp.channels, units, np.arange(ticks) * Ts, Ts))
    thinned = sampled(exp, 10)
    assert np.array_equal(thinned, reference_signal(exp.reference, exp.channels, units,
                                                    np.arange(0, ticks, 10) * Ts, 10 * Ts))
    # smoothed waypoints: a shorter grid is not the first rows of the run's (what a cut log must keep)
    kept = ticks // 3
    shorter = reference_signal(exp.reference, exp.channels, units, np.arange(kept) * Ts, Ts)
    assert not np.array_equal(shorter, full[:kept])
