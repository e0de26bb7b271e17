"""Vertical-stand controllers from the papers and mixed fleets, end to end."""

from __future__ import annotations

import copy
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from fleet.bus.backend import BusBackend
from fleet.bus.supervisor import BusPlan
from fleet.experiment import ExperimentError, load_experiment, resolve_experiment
from fleet.pipeline import prepare, run_strategy

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ROOT / "experiments"


def test_dzul_adaptive_law_removes_the_steady_state_error():
    """Dzul, Lozano & Castillo section IV: with k1 off its identified value the non-adaptive law
    settles with an altitude error, the adaptive one does not (and its estimate converges to k2/k1)."""
    exp = load_experiment(EXPERIMENTS / "dzul2003_adaptive_altitude.yaml")
    log, report = run_strategy(exp, prepare(exp), "own", progress=False)
    assert report["status"] == "completed"
    final = {v["id"]: v["outputs"]["altitude"]["final_error"] for v in report["vehicles"]}
    assert abs(final["adaptive"]) < 0.005  # m
    assert abs(final["fixed"]) > 0.1  # m: (theta0 - k2/k1) / alpha2 = 0.25 m
    hover = exp.vehicles[0].params["k2"] / exp.vehicles[0].params["k1"]
    assert log.u[-1, 0, 0] == pytest.approx(hover, rel=1e-3)  # adaptive: collective at the true hover value
    assert log.u[-1, 1, 0] == pytest.approx(1.6 + 0.08 * final["fixed"], rel=1e-3)  # fixed: theta0 - a2 (z - zd)
    yaw = [v["outputs"]["yaw"]["final_error"] for v in report["vehicles"]]
    assert max(abs(e) for e in yaw) < 0.5  # deg: the coupling is cancelled for both
    # the run starts from hover: at the altitude where u1 = theta0 - alpha2 (z - z_d) = k2/k1, at rest,
    # so nothing sags after t = 0 (it sagged 0.19 / 0.30 m when started at trim)
    before = log.t < 5.0  # the altitude step comes at 5 s
    z = log.z[before, :, 0]
    assert z[0] == pytest.approx([(1.6 - hover) / 0.08] * 2, abs=1e-4)
    assert np.ptp(z[:, 1]) < 1e-4  # fixed law: holds still
    assert z[:, 0].min() > z[0, 0] - 1e-4  # adaptive: only climbs towards its command
    # yaw: k7 = 0.45 with the paper's k8 = 0.1 (damping 0.71); the paper's k7 = 0.1 gave 61 % and 83 s
    for v in report["vehicles"]:
        step = v["outputs"]["yaw"]["step_response"]
        assert step["overshoot_percent"] < 6.0 and step["settling_time"] < 25.0


def test_pallett_regulators_fly_the_height_step_with_integer_commands():
    exp = load_experiment(EXPERIMENTS / "pallett_height_step.yaml")
    log, report = run_strategy(exp, prepare(exp), "own", progress=False)
    assert report["status"] == "completed"
    for v in report["vehicles"]:
        out = v["outputs"]["altitude"]
        assert abs(out["final_error"]) < 0.005  # m, 0.75 -> 1.20 m reached
        assert out["step_response"]["settling_time"] < 6.0
    assert np.array_equal(log.u, np.round(log.u))  # integer microseconds
    lo, hi = exp.vehicles[0].vtype.input_limits(exp.param_array([0]))
    assert np.all(log.u >= lo[0] - 1e-9) and np.all(log.u <= hi[0] + 1e-9)


def test_mixed_fleet_compares_all_three_strategies(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "fleet.cli", "compare", str(EXPERIMENTS / "mixed_fleet_elevation.yaml"),
                           "--out", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "ordering J_centralized <= J_decentralized <= J_serial checked for: serial, decentralized, centralized" \
        in proc.stdout
    data = json.loads((tmp_path / "compare.json").read_text())
    assert list(data) == ["serial", "decentralized", "centralized"]
    assert data["serial"]["units"]["elevation"] == ["deg*s^0.5", "m*s^0.5", "m*s^0.5"]
    for report in data.values():
        assert report["status"] == "completed"
        # the stands end on the scaled elevation: 10 deg -> 0.1745 m of altitude
        assert abs(report["vehicles"][1]["outputs"]["elevation"]["final_error"]) < 0.01
    cen, ser = data["centralized"]["errors"]["travel"], data["serial"]["errors"]["travel"]
    assert cen[1] + cen[2] < 0.5 * (ser[1] + ser[2])


def test_fleets_must_track_outputs_of_the_same_count(tmp_path):
    doc = yaml.safe_load((EXPERIMENTS / "mixed_fleet_elevation.yaml").read_text())
    doc["fleet"][2] = {"id": "stand2", "type": "vstand_rotor"}
    with pytest.raises(ExperimentError, match=r"fleet: vehicles must have the same number of performance outputs"):
        resolve_experiment(doc, tmp_path / "x.yaml")


@pytest.mark.parametrize("change, message", [
    ({"controller": {"type": "dzul", "adaptive": True}, "type": "tandem3dof"}, r"Dzul et al\. law is for vstand_yaw"),
    ({"controller": {"type": "tracker"}}, r"either every vehicle flies the coordinated tracker"),
])
def test_controller_choices_are_validated(tmp_path, change, message):
    doc = yaml.safe_load((EXPERIMENTS / "dzul2003_adaptive_altitude.yaml").read_text())
    doc["fleet"][1].update(change)
    doc["fleet"][1].pop("params") if "type" in change else None
    doc["fleet"][1].pop("design_params") if "type" in change else None
    doc["fleet"][1].pop("initial") if "type" in change else None  # a stand's altitude, not a tandem3dof state
    with pytest.raises(ExperimentError, match=message):
        resolve_experiment(doc, tmp_path / "x.yaml")


@pytest.mark.bus
def test_own_controllers_on_the_bus_equal_the_simulation(tmp_path):
    doc = copy.deepcopy(yaml.safe_load((EXPERIMENTS / "dzul2003_adaptive_altitude.yaml").read_text()))
    doc["name"] = "dzul-bus-test"
    doc["run"]["duration"] = 3.0
    exp = resolve_experiment(doc, tmp_path / "dzul.yaml")
    prep = prepare(exp)
    sim_log, _ = run_strategy(exp, prep, "own", progress=False)
    bus_log, bus_report = run_strategy(exp, prep, "own", progress=False, backend=BusBackend(BusPlan(), tmp_path / "bus"))
    assert bus_report["status"] == "completed", bus_report["message"]
    np.testing.assert_array_equal(sim_log.x, bus_log.x)
    np.testing.assert_array_equal(sim_log.u, bus_log.u)


def test_pallett_designs_place_the_stated_poles():
    """Pallett & Ahmad: pole placement -2, -2, -20, -20, -20 and LQ Q = 500 I, R = 0.25 I poles
    (-1.1022, -2.3708, -5.4129, -15.6686, -49.9868) within 1 % on the experiment's own models."""
    from designs import regulators

    from fleet.controllers import own_controllers

    exp = load_experiment(EXPERIMENTS / "pallett_height_step.yaml")
    prep = prepare(exp)
    K, _ = own_controllers(exp, prep.models)
    stated = {"pole_placement": [-2, -2, -20, -20, -20], "lq": [-1.1022, -2.3708, -5.4129, -15.6686, -49.9868]}
    for i, v in enumerate(exp.vehicles):
        Ki = K[2 * i : 2 * i + 2, 6 * i : 6 * i + 5]
        poles = np.sort(regulators.closed_loop_poles(prep.models[i], Ki).real)
        np.testing.assert_allclose(poles, np.sort(stated[v.id]), rtol=0.01)
    assert np.count_nonzero(K[0, :5]) == 1 and K[0, 2] == pytest.approx(20.0)  # throttle on rotor speed only


def test_the_dzul_registration_states_its_kernel_parameter_count():
    from fleet.laws import get_law, law_codes, law_params_width
    from fleet.laws.dzul_kernel import PARAMS

    assert get_law("dzul").kernel_params == PARAMS <= law_params_width()
    assert law_codes()["dzul"] >= 1 and get_law("state_feedback").kernel is None
