"""The rig safety supervisor on its own: envelope, watchdog, and the descent to the safe state
for every vehicle type (with the simulated driver)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from fleet.bus.drivers import SimDriver
from fleet.bus.safety import SafetyConfig, SafetyConfigError, SafetySupervisor
from vehicles import get_type
from fleet.experiment import resolve_experiment
from fleet.pipeline import prepare

ROOT = Path(__file__).resolve().parents[1]


def experiment(vehicle: str, tmp_path: Path):
    doc = {"name": f"safe-{vehicle}", "fleet": [{"id": "v1", "type": vehicle, "controller": {"type": "tracker"}}],
           "design": {"Q": [1.0] * 20, "R": [1.0, 1.0]}, "reference": {}, "run": {"duration": 1.0, "control_rate": 100}}
    from vehicles import get_type

    vt = get_type(vehicle)
    doc["design"] = {"Q": [1.0] * (vt.n + vt.p), "R": [1.0] * vt.m}
    doc["reference"] = {vt.outputs[0].name: [{"step": {"time": 0.5, "magnitude": 0.0}}]}
    return resolve_experiment(doc, tmp_path / "safe.yaml")


@pytest.mark.parametrize("vehicle", ["tandem3dof", "vstand_yaw", "vstand_rotor"])
def test_descent_lands_every_vehicle_type_and_switches_the_motors_off(tmp_path, vehicle):
    exp = experiment(vehicle, tmp_path)
    prep = prepare(exp)
    driver = SimDriver(exp, 0, prep.models[0])
    driver.open()
    cfg = SafetyConfig.for_vehicle(vehicle)
    safety = SafetySupervisor(cfg, exp.vehicles[0].vtype, prep.models[0], exp.control_period)
    outcome = safety.descend(driver, wall_clock=False)
    assert outcome["landed"], outcome
    assert outcome["output"] == pytest.approx(get_type(vehicle).safety_defaults["landing"], abs=0.02 * abs(get_type(vehicle).safety_defaults["landing"]) + 0.3)
    np.testing.assert_array_equal(driver.u, get_type(vehicle).safety_defaults["off_inputs"])  # motors off


def test_envelope_and_watchdog(tmp_path):
    exp = experiment("tandem3dof", tmp_path)
    prep = prepare(exp)
    safety = SafetySupervisor(SafetyConfig.for_vehicle("tandem3dof"), exp.vehicles[0].vtype, prep.models[0], 0.002)
    y = np.zeros(6)
    assert safety.check_state(y) is None
    y[0] = np.radians(50.0)
    assert "elevation 50 outside [-40, 45]" in safety.check_state(y)
    assert "commanded V_f 7 outside" in safety.check_input(np.array([7.0, 0.5]))
    # before the first command the rig waits startup_grace (5 s = 2500 ticks), then the watchdog (0.25 s)
    assert all(safety.command(False) is None for _ in range(2499))
    assert "no first command" in safety.command(False)
    safety.command(True)
    assert all(safety.command(False) is None for _ in range(124))
    assert "no fresh command for 125 periods (250 ms)" in safety.command(False)


def test_rig_configuration_overrides_and_is_validated(tmp_path):
    rig = tmp_path / "rig.yaml"
    rig.write_text(yaml.safe_dump({"safety": {"watchdog_periods": 10, "landing": -20.0}}))
    cfg = SafetyConfig.for_vehicle("tandem3dof", rig)
    assert cfg.periods(0.001) == 10 and cfg.landing == -20.0 and cfg.descent_rate == 15.0
    rig.write_text(yaml.safe_dump({"safety": {"watchdog": 3}}))
    with pytest.raises(SafetyConfigError, match=r"rig\.yaml: safety: unknown key 'watchdog' \(did you mean 'watchdog_time'\?\)$"):
        SafetyConfig.for_vehicle("tandem3dof", rig)
    rig.write_text(yaml.safe_dump({"safety": {"descent_rate": 0}}))
    with pytest.raises(SafetyConfigError, match=r"rig\.yaml: safety\.descent_rate: must be > 0, got 0$"):
        SafetyConfig.for_vehicle("tandem3dof", rig)


def test_the_descent_command_is_clamped_to_the_actuator_limits(tmp_path):
    """Far from the descent's reference (pitched 50 deg, climbing at 100 deg/s) the regulator's
    u0 - K (y - x_ref) asks for more than the motors can give: what is written stays within
    the actuator limits (V_min, V_max of the parameters, within the input envelope)."""
    exp = experiment("tandem3dof", tmp_path)
    prep = prepare(exp)
    driver = SimDriver(exp, 0, prep.models[0])
    driver.open()
    driver.x[1], driver.x[3] = np.radians(50.0), np.radians(100.0)
    driver.ybuf[:] = driver.x
    safety = SafetySupervisor(SafetyConfig.for_vehicle("tandem3dof"), exp.vehicles[0].vtype, prep.models[0],
                              exp.control_period)
    y = driver.read_sensors()
    unclamped = prep.models[0].u0 - safety.K @ (y - prep.models[0].x0)
    assert np.max(np.abs(unclamped)) > 5.0, unclamped  # the case this test is about
    written = []
    write = driver.write_actuators
    driver.write_actuators = lambda u: (written.append(np.array(u, dtype=float)), write(u))
    safety.descend(driver, wall_clock=False)
    written = np.array(written[:-1])  # the last write: the motors off
    params = prep.models[0].params
    assert written.size and np.all(written >= params["V_min"]) and np.all(written <= params["V_max"])
