"""``plant.rates: difference``: rates measured as backward differences of the measured angles.

One implementation (:func:`fleet.sim.kernels.sense`) serves the in-process simulator and the
simulated rig (:class:`fleet.bus.drivers.SimDriver`); the lockstep bus run stays equal to the
simulation bit for bit.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from fleet.bus.drivers import SimDriver
from fleet.experiment import ExperimentError, resolve_experiment
from fleet.pipeline import design_strategies, prepare, run_strategy
from fleet.sim.build import build_controller, build_plant_arrays
from fleet.sim.dispatch import plant_kernels
from fleet.sim.kernels import control_workspace
from fleet.sim.tick import FleetNoise, NoiseStream

ROOT = Path(__file__).resolve().parents[1]
BASE = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())


def experiment(tmp_path: Path, plant: dict, duration: float = 0.5):
    doc = copy.deepcopy(BASE)
    doc["reference"] = {"elevation": [{"step": {"time": 0.05, "magnitude": 10.0}}],
                        "travel": [{"step": {"time": 0.1, "magnitude": 5.0}}]}
    doc["plant"] = {"model": "nonlinear", "seed": 11, **plant}
    doc["run"] = {"duration": duration, "control_rate": 1000.0, "integration_step": 0.0005}
    return resolve_experiment(doc, tmp_path / "rates.yaml")


def quantised(x: np.ndarray, step: float) -> np.ndarray:
    return np.round(x / step) * step


def test_without_noise_the_measured_rate_is_the_difference_quotient_of_the_quantised_angles(tmp_path):
    exp = experiment(tmp_path, {"encoder_counts": 512, "rates": "difference"})
    prep = prepare(exp)
    driver = SimDriver(exp, 0, prep.models[0])
    driver.open()
    step, Ts = 2 * math.pi / 512, exp.control_period
    u = prep.models[0].u0 + np.array([1.5, 0.5])  # climbs and pitches: the angles cross encoder counts
    previous = quantised(driver.truth()[:3], step)
    crossings = 0
    for _ in range(600):
        truth = driver.truth()
        y = driver.read_sensors()
        assert np.array_equal(y, driver.read_sensors())  # reading twice in one tick changes nothing
        angles = quantised(truth[:3], step)
        np.testing.assert_array_equal(y[:3], angles)
        np.testing.assert_array_equal(y[3:], (angles - previous) / Ts)  # exactly the difference quotient
        crossings += int(np.any(angles != previous))
        previous = angles
        driver.write_actuators(u)
        driver.step()
    assert crossings > 10  # the rates were not all zero


def test_differenced_rates_follow_the_delayed_noisy_angles(tmp_path):
    """With noise on the angles and a transport delay, y[k] holds the rate of tick k - d: the difference of the
    noisy, quantised angles of ticks k - d and k - d - 1 (before the run: the rig at rest, rate 0)."""
    exp = experiment(tmp_path, {"encoder_counts": 4096, "rates": "difference", "delay": 0.003,
                                "noise": {"elevation": 0.05, "travel": 0.05}})
    prep = prepare(exp)
    driver = SimDriver(exp, 0, prep.models[0])
    driver.open()
    sigma = driver.sensing.sigma
    noise = NoiseStream(exp.plant_seed, 0, sigma)
    step, Ts, d = 2 * math.pi / 4096, exp.control_period, 3
    undelayed, out = [], []
    for _ in range(40):
        angles = quantised(driver.truth()[:3] + noise.next_row()[:3], step)
        undelayed.append(angles)
        out.append(driver.read_sensors())
        driver.write_actuators(prep.models[0].u0 + 0.5)
        driver.step()
    for k in range(d, 40):
        np.testing.assert_array_equal(out[k][:3], undelayed[k - d])
        before = undelayed[k - d - 1] if k > d else out[0][:3]  # tick 0's predecessor: the reset row
        np.testing.assert_array_equal(out[k][3:], (undelayed[k - d] - before) / Ts)
    np.testing.assert_array_equal(out[0][3:], 0.0)


def test_noise_streams_do_not_depend_on_how_many_ticks_are_drawn_at_once():
    sigma = np.array([0.1, 0.0, 2.0, 0.5])
    whole = NoiseStream(5, 2, sigma).take(1000)
    parts = NoiseStream(5, 2, sigma)
    pieces = [parts.take(7), np.array([parts.next_row() for _ in range(300)]), parts.take(693)]
    np.testing.assert_array_equal(whole, np.concatenate(pieces))
    np.testing.assert_array_equal(whole, np.random.default_rng([5, 2]).standard_normal((1000, 4)) * sigma)
    fleet = FleetNoise(5, np.concatenate([np.zeros(2), sigma]), np.array([0, 2, 6]))
    both = fleet.take(1000)
    np.testing.assert_array_equal(both[:, :2], 0.0)
    np.testing.assert_array_equal(both[:, 2:], np.random.default_rng([5, 1]).standard_normal((1000, 4)) * sigma)


def test_simulated_rigs_composed_tick_by_tick_equal_the_simulation(tmp_path):
    """The tick's pieces composed as a lockstep bus run composes them (one SimDriver per vehicle, the fleet's
    controller) give the simulator's log bit for bit, with differenced rates, angle noise and delay."""
    exp = experiment(tmp_path, {"encoder_counts": 4096, "rates": "difference", "delay": 0.002,
                                "noise": {"elevation": 0.02, "pitch": 0.02, "travel": 0.02}}, duration=0.4)
    prep = prepare(exp)
    assert exp.outputs.log_every == 1
    log, report = run_strategy(exp, prep, "centralized", progress=False)
    assert report["status"] == "completed"
    K = design_strategies(exp, prep, ["centralized"])["centralized"].K
    ctrl = build_controller(exp, K, prep.aug.Ce, prep.aug.De, build_plant_arrays(exp, prep.models), prep.models)
    layout = exp.layout
    drivers = [SimDriver(exp, i, prep.models[i]) for i in range(exp.N)]
    for d in drivers:
        d.open()
    from fleet.reference import sampled

    Ts = exp.control_period
    R = sampled(exp)
    nz = exp.N * layout.p
    xi, xi_before = np.zeros(nz), np.empty(nz)
    u, z, c = np.empty(int(layout.uoff[-1])), np.empty(nz), np.empty(nz)
    sat, work = np.zeros(exp.N, dtype=np.bool_), control_workspace(ctrl)
    control_tick = plant_kernels().control_tick
    for k in range(exp.run.ticks):
        Y = np.concatenate([d.read_sensors() for d in drivers])
        control_tick(ctrl, Y, R[k], xi, Ts, u, z, c, sat, work, xi_before)
        for i, d in enumerate(drivers):
            np.testing.assert_array_equal(d.truth(), log.x[k, i, : d.n])
            d.write_actuators(u[layout.uoff[i] : layout.uoff[i + 1]])
            d.step()
        np.testing.assert_array_equal(u, log.u[k].reshape(-1)[: u.shape[0]])
        np.testing.assert_array_equal(xi_before, log.xi[k].reshape(-1))


def test_a_vehicle_type_without_rate_of_refuses_difference(tmp_path):
    doc = yaml.safe_load((ROOT / "experiments" / "vstand_rotor_height_step.yaml").read_text())
    doc.setdefault("plant", {})["rates"] = "difference"
    with pytest.raises(ExperimentError, match=r"rates\.yaml: plant\.rates: difference needs to know which states are "
                                              r"rates of which: vstand_rotor \(vehicle \w+\) declares no rate_of; "
                                              r"use measured$"):
        resolve_experiment(doc, tmp_path / "rates.yaml")


def test_noise_on_a_differenced_rate_is_refused(tmp_path):
    with pytest.raises(ExperimentError, match=r"plant\.noise\.travel_rate: with plant\.rates: difference travel_rate "
                                              r"is the difference of the measured travel"):
        experiment(tmp_path, {"rates": "difference", "noise": {"travel_rate": 1.0}})


@pytest.mark.bus
def test_lockstep_bus_run_with_differenced_rates_equals_the_simulation(tmp_path):
    from fleet.bus.backend import BusBackend
    from fleet.bus.supervisor import BusPlan

    # one encoder count per tick is 88 deg/s at 1 kHz: the angle noise stays small, else the rig's supervisor
    # (rate envelope +-150 deg/s on the measured rates) lands it, as it would a real encoder-only rig
    exp = experiment(tmp_path, {"encoder_counts": 4096, "rates": "difference", "delay": 0.003,
                                "noise": {"elevation": 0.002, "travel": 0.002}}, duration=0.6)
    prep = prepare(exp)
    sim_log, sim_report = run_strategy(exp, prep, "decentralized", progress=False)
    bus_log, bus_report = run_strategy(exp, prep, "decentralized", progress=False,
                                       backend=BusBackend(BusPlan(mode="lockstep"), tmp_path / "bus"))
    assert bus_report["status"] == "completed", bus_report["message"]
    np.testing.assert_array_equal(sim_log.x, bus_log.x)
    np.testing.assert_array_equal(sim_log.u, bus_log.u)


def test_a_kalman_filter_corrected_by_the_angles_flies_the_same_whichever_way_the_rates_are_measured(tmp_path):
    path = ROOT / "experiments" / "liu2006_trajectory_observer.yaml"
    doc = yaml.safe_load(path.read_text())
    doc["run"]["duration"] = 1.0
    differenced = copy.deepcopy(doc)
    differenced["plant"]["noise"] = {}
    differenced["plant"]["rates"] = "difference"
    logs = []
    for d in (doc, differenced):
        exp = resolve_experiment(d, path)
        logs.append(run_strategy(exp, prepare(exp), "serial", progress=False)[0])
    np.testing.assert_array_equal(logs[0].u, logs[1].u)
    np.testing.assert_array_equal(logs[0].x, logs[1].x)
