"""State estimation in the controllers: ``fleet[i].estimator: {type: kalman, ...}``.

The filter gain is checked against scipy's discrete Riccati solver on an independently discretised
model; the estimate against the truth of a simulated run; the bus agents against the simulator.
"""

from __future__ import annotations

import copy
import math
import os
import time
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
from scipy.ndimage import uniform_filter1d
import yaml

from fleet.bus.agent import needed_vehicles
from fleet.bus.backend import BusBackend
from fleet.bus.supervisor import BusPlan
from fleet.experiment import ExperimentError, resolve_experiment
from fleet.pipeline import gains, prepare, run_strategy
from fleet.sim.build import build_controller, build_plant_arrays, build_sensing
from fleet.sim.dispatch import plant_kernels
from fleet.sim.tick import FleetNoise

ROOT = Path(__file__).resolve().parents[1]
BASE = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())
OBSERVER = yaml.safe_load((ROOT / "experiments" / "liu2006_trajectory_observer.yaml").read_text())
KALMAN = {"type": "kalman", "input_noise": {"V_f": 0.5, "V_b": 0.5}}


def short_doc(estimator: dict | None = KALMAN, duration: float = 0.6) -> dict:
    """Three tandem3dof helicopters, elevation and travel steps, encoders, noisy rates."""
    doc = copy.deepcopy(BASE)
    doc["name"] = f"est-{os.getpid()}-{int(time.monotonic() * 1e3) % 100000}"
    doc["reference"] = {"elevation": [{"step": {"time": 0.05, "magnitude": 10.0}}],
                        "travel": [{"step": {"time": 0.1, "magnitude": 5.0}}]}
    doc["plant"] = {"model": "nonlinear", "noise": {"elevation": 0.02, "elevation_rate": 5.0, "pitch_rate": 5.0,
                                                    "travel_rate": 5.0}, "seed": 11, "encoder_counts": 4096}
    doc["run"] = {"duration": duration, "control_rate": 1000.0, "integration_step": 0.0005}
    if estimator is not None:
        for v in doc["fleet"]:
            v["estimator"] = copy.deepcopy(estimator)
    return doc


def controller_of(doc: dict, tmp_path: Path):
    exp = resolve_experiment(doc, tmp_path / "est.yaml")
    prep = prepare(exp)
    K, laws = gains(exp, prep, "serial", False)
    plant = build_plant_arrays(exp, prep.models)
    return exp, prep, build_controller(exp, K, prep.aug.Ce, prep.aug.De, plant, prep.models, laws)


def test_filter_gain_equals_scipy_riccati_on_an_independent_discretisation(tmp_path):
    estimator = {"type": "kalman", "measurement_noise": {"elevation": 0.05, "travel": 0.1},
                 "input_noise": {"V_f": 0.3, "V_b": 0.7}, "state_noise": {"pitch_rate": 2.0}}
    doc = short_doc(estimator)
    doc["fleet"][2].pop("estimator")
    exp, prep, ctrl = controller_of(doc, tmp_path)
    assert ctrl.est_on.tolist() == [True, True, False]
    Ts = 1e-3
    model = prep.models[1]
    n, m = model.n, model.m
    # ZOH by the matrix exponential of [[A, B], [0, 0]] Ts (Van Loan), not designs' own helper
    E = scipy.linalg.expm(np.block([[model.A, model.B], [np.zeros((m, n + m))]]) * Ts)
    Ad, Bd = E[:n, :n], E[:n, n:]
    C = np.eye(n)[[0, 1, 2]]  # tandem3dof encoders: elevation, pitch, travel
    q = 2 * math.pi / 4096
    deg = math.pi / 180
    # measurement sigmas: the stated ones (deg -> rad), pitch from plant.noise (none) -> quantisation only
    V = np.diag([(0.05 * deg) ** 2, 0.0, (0.1 * deg) ** 2]) + np.eye(3) * q * q / 12
    W = Bd @ np.diag([0.3 ** 2, 0.7 ** 2]) @ Bd.T + np.diag([0, 0, 0, 0, (2.0 * deg) ** 2, 0]) * Ts
    P = scipy.linalg.solve_discrete_are(Ad.T, C.T, W, V)
    M = P @ C.T @ np.linalg.inv(C @ P @ C.T + V)
    np.testing.assert_allclose(ctrl.est_Ad[1, :n, :n], Ad, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(ctrl.est_Bd[1, :n, :m], Bd, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(ctrl.est_M[1, :n, :3], M, rtol=1e-7, atol=1e-10)
    assert ctrl.est_meas[1].tolist() == [0, 1, 2] and ctrl.est_ny.tolist() == [3, 3, 0]
    assert np.all(np.abs(np.linalg.eigvals(Ad - Ad @ M @ C)) < 1)  # the error dynamics are stable
    assert not ctrl.est_M[2].any()  # the third vehicle has no filter


def rate_errors(doc: dict, tmp_path: Path, ticks: int) -> tuple[float, float]:
    """RMS over the run and every rate state of (filter estimate - truth) and (measured - truth), rad/s,
    stepping the simulator's own compiled chunk one tick at a time to read the filter's state."""
    exp, prep, ctrl = controller_of(doc, tmp_path)
    plant, sensing = build_plant_arrays(exp, prep.models), build_sensing(exp)
    layout = exp.layout
    n_total = int(layout.xoff[-1])
    rates = np.concatenate([layout.xoff[i] + np.arange(3, 6) for i in range(exp.N)])
    S = np.concatenate([plant.x0, plant.u0])
    xi = np.zeros(exp.N * layout.p)
    sensor = sensing.sensor(S, exp.control_period)
    noise_of = FleetNoise(3, sensing.sigma, layout.xoff)  # the simulator's own streams (seed 3)
    R = np.tile(np.radians([10.0, 5.0]), (ticks, 1))
    one = lambda w: np.full((1, w), np.nan)  # noqa: E731
    err_est, err_meas = [], []
    for k in range(ticks):
        noise = noise_of.take(1)
        truth = S[rates].copy()
        status, _ = plant_kernels().simulate_ticks(
            plant, ctrl, sensor, S, xi, k, k + 1, R[k : k + 1], noise, exp.control_period,
            exp.run.integration_step, exp.run.substeps, 1e3, 10 ** 9, one(1)[0], one(2), one(n_total),
            one(plant.u0.shape[0]), one(xi.shape[0]), one(xi.shape[0]), one(xi.shape[0]))
        assert status == 0
        err_meas.append(sensor.ybuf[0][rates] - truth)  # what tick k measured (no delay: one ring row), against the truth at k
        if k >= 200:  # past the filter's transient: est_x = xh[k+1|k] against the truth at k + 1
            err_est.append(ctrl.est_x[rates] + ctrl.x0[rates] - S[rates])
    return float(np.sqrt(np.mean(np.square(err_est)))), float(np.sqrt(np.mean(np.square(err_meas))))


def test_the_filter_estimates_rates_better_than_the_noisy_rate_sensors(tmp_path):
    est, meas = rate_errors(short_doc(), tmp_path, 1500)
    assert meas == pytest.approx(math.radians(5.0), rel=0.1)  # the simulated sensors: sigma 5 deg/s
    assert est < 0.2 * meas, (est, meas)


def input_noise(log) -> float:
    """rms of the inputs minus their centred 0.1 s moving average (V): what is faster than ~10 Hz."""
    return float(np.sqrt(np.nanmean((log.u - uniform_filter1d(log.u, 100, axis=0, mode="nearest")) ** 2)))


def test_the_filter_quietens_the_inputs_and_tracks_as_well(tmp_path):
    results = {}
    for name, estimator in (("measured", None), ("kalman", KALMAN)):
        exp = resolve_experiment(short_doc(estimator, duration=3.0), tmp_path / f"{name}.yaml")
        log, report = run_strategy(exp, prepare(exp), "serial", progress=False)
        assert report["status"] == "completed"
        results[name] = (input_noise(log), report["totals"]["elevation"])
    assert results["kalman"][0] < 0.1 * results["measured"][0], results
    assert results["kalman"][1] < 1.1 * results["measured"][1], results


def test_vehicles_without_a_filter_feed_back_the_measurement_bit_for_bit(tmp_path):
    """A fleet where only heli1 has a filter: heli1's inputs change, and a run without any filter is
    unchanged by the filter machinery (same arrays as a controller with no est_* entries used)."""
    doc = short_doc(None)
    exp = resolve_experiment(doc, tmp_path / "a.yaml")
    log_a, _ = run_strategy(exp, prepare(exp), "serial", progress=False)
    doc["fleet"][0]["estimator"] = copy.deepcopy(KALMAN)
    exp_b = resolve_experiment(doc, tmp_path / "b.yaml")
    log_b, _ = run_strategy(exp_b, prepare(exp_b), "serial", progress=False)
    assert not np.array_equal(log_a.u[:, 0], log_b.u[:, 0])
    # before the first difference reaches them through the chain, the followers fly identically
    first = int(np.argmax(np.any(log_a.u[:, 0] != log_b.u[:, 0], axis=1)))
    np.testing.assert_array_equal(log_a.u[: first + 1, 1:], log_b.u[: first + 1, 1:])


def test_an_agent_needs_the_inputs_of_the_estimated_vehicles_it_reads(tmp_path):
    exp, prep, ctrl = controller_of(short_doc(), tmp_path)
    K, _ = gains(exp, prep, "serial", False)
    layout = exp.layout
    assert needed_vehicles(layout, K, prep.aug.Ce, 2, layout.p) == {1, 2}
    # heli3 reads heli2's estimate, whose prediction needs heli2's inputs, which read heli1
    assert needed_vehicles(layout, K, prep.aug.Ce, 2, layout.p, frozenset({0, 1, 2})) == {0, 1, 2}
    assert needed_vehicles(layout, K, prep.aug.Ce, 0, layout.p, frozenset({0, 1, 2})) == {0}


@pytest.mark.bus
@pytest.mark.parametrize("strategy", ["serial", "centralized"])
def test_lockstep_bus_run_with_filters_equals_the_simulation(tmp_path, strategy):
    doc = short_doc()
    doc["fleet"][2].pop("estimator")  # a mixed fleet: the filters and the plain feedback side by side
    doc["backend"] = {"type": "bus"}
    exp = resolve_experiment(doc, tmp_path / "bus.yaml")
    prep = prepare(exp)
    sim_log, sim_report = run_strategy(exp, prep, strategy, progress=False)
    bus_log, bus_report = run_strategy(exp, prep, strategy, progress=False,
                                       backend=BusBackend(BusPlan(mode="lockstep"), tmp_path / "bus"))
    assert bus_report["status"] == "completed", bus_report["message"]
    np.testing.assert_array_equal(sim_log.x, bus_log.x)
    np.testing.assert_array_equal(sim_log.u, bus_log.u)
    assert not bus_log.meta["bus_drops"]


def message(mutate, build: bool = False) -> str:
    doc = short_doc()
    mutate(doc)
    with pytest.raises(ExperimentError if not build else ValueError) as info:
        exp = resolve_experiment(doc, Path("x.yaml"))
        if build:
            prep = prepare(exp)
            K, laws = gains(exp, prep, "serial", False)
            build_controller(exp, K, prep.aug.Ce, prep.aug.De, build_plant_arrays(exp, prep.models), prep.models, laws)
    return str(info.value)


@pytest.mark.parametrize("mutate, text", [
    (lambda d: d["fleet"][1]["estimator"].update(type="luenberger"), "x.yaml: fleet[1].estimator.type"),
    (lambda d: d["fleet"][1]["estimator"].update(gain=3), "x.yaml: fleet[1].estimator: unknown key 'gain'"),
    (lambda d: d["fleet"][0]["estimator"].update(measurement_noise={"elevaton": 0.1}),
     "x.yaml: fleet[0].estimator.measurement_noise.elevaton: unknown state 'elevaton' of tandem3dof; known: "
     "elevation, pitch, travel, elevation_rate, pitch_rate, travel_rate"),
    (lambda d: d["fleet"][0]["estimator"].update(measurement_noise={"travel_rate": 0.1}),
     "x.yaml: fleet[0].estimator.measurement_noise.travel_rate: not a measured state of the filter "
     "(measured: elevation, pitch, travel)"),
    (lambda d: d["fleet"][2]["estimator"].update(input_noise={"V_x": 1.0}),
     "x.yaml: fleet[2].estimator.input_noise.V_x: unknown input 'V_x' of tandem3dof; known: V_f, V_b"),
    (lambda d: d["fleet"][2]["estimator"].update(input_noise={"V_f": -1.0}),
     "x.yaml: fleet[2].estimator.input_noise.V_f: must be >= 0, got -1"),
    (lambda d: d["fleet"][0]["estimator"].pop("input_noise"),
     "x.yaml: fleet[0].estimator: the filter needs process noise: input_noise (per input) or state_noise"),
    (lambda d: d["fleet"][0]["estimator"].update(measured=["elevation", "travel_rate"]) or d["plant"].pop("noise"),
     "x.yaml: fleet[0].estimator.measurement_noise: travel_rate needs a positive noise level"),
    (lambda d: d["plant"].update(delay=0.003),
     "x.yaml: fleet[0].estimator: the filter assumes measurements without transport delay (plant.delay = 0.003 s)"),
])
def test_bad_estimator_sections_are_refused_with_the_yaml_path(mutate, text):
    assert text in message(mutate)


def test_an_unobservable_filter_is_refused_with_the_yaml_path():
    # pitch alone sees neither elevation nor travel
    text = message(lambda d: d["fleet"][1]["estimator"].update(measured=["pitch"]), build=True)
    assert text.startswith("x.yaml: fleet[1].estimator: heli2: Kalman filter Riccati equation has no stabilising")


def test_the_shipped_observer_experiment_flies_the_filter_on_every_vehicle():
    exp = resolve_experiment(copy.deepcopy(OBSERVER), ROOT / "experiments" / "liu2006_trajectory_observer.yaml")
    assert all(v.estimator is not None and v.estimator.measured == (0, 1, 2) for v in exp.vehicles)
    assert exp.vehicles[0].plant.noise["travel_rate"] == pytest.approx(17.9)  # encoder differences at 500 Hz
