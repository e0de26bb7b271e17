"""One limits chain (fleet/limits.py): vehicle, controller, truth-plant, envelope and DAC x amplifier limits
checked against each other when an experiment or a rig configuration loads, each contradiction refused
naming both sides; the controller's anti-windup acts on the narrowest limit that applies; the shipped
tandem3dof-quanser set fits the tandem3dof safety defaults."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml

from fleet.config.safety import SafetyConfig
from fleet.experiment import ExperimentError, resolve_experiment
from fleet.limits import LimitsError, check_rig, rig_hardware
from fleet.pipeline import prepare, run_strategy
from vehicles import get_type, load_param_set

ROOT = Path(__file__).resolve().parents[1]
BASE = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())
VT = get_type("tandem3dof")


def doc(**changes) -> dict:
    d = copy.deepcopy(BASE)
    d["design"]["strategies"] = ["serial"]
    d["run"] = {"duration": 2.0, "control_rate": 200}
    d.update(changes)
    return d


@pytest.mark.parametrize("change, sides", [
    # the rig's envelope (backend.safety) leaves no room to hover: names it and the parameter set
    ({"backend": {"type": "bus", "safety": {"inputs": {"V_f": [-1.0, 0.5]}}}},
     [r"^\S*x\.yaml: fleet\[0\] \(heli1\): V_f: the rig's input envelope \[-1, 0\.5\] V \(\S*x\.yaml: backend\.safety\.inputs\.V_f\)",
      r"hover input 0\.6887 V of \S*x\.yaml: fleet\[0\]\.params"]),
    # the controller's limits (design_params) below what the heavier truth needs to hover
    ({"fleet": [{"id": "heli1", "type": "tandem3dof", "params": {"set": "tandem3dof-liu2006", "m_h": 1.6},
                 "design_params": {"set": "tandem3dof-liu2006", "V_max": 0.8}}]},
     [r"V_f: the controller's limits \[-5, 0\.8\] V \(\S*x\.yaml: fleet\[0\]\.design_params\.V_min/V_max\)",
      r"hover input 1\.943 V of \S*x\.yaml: fleet\[0\]\.params"]),
    # the design model's hover outside the truth plant's limits (the controller's feedforward cannot be applied)
    ({"fleet": [{"id": "heli1", "type": "tandem3dof", "params": {"set": "tandem3dof-liu2006", "V_max": 0.9},
                 "design_params": {"set": "tandem3dof-liu2006", "m_h": 1.7}}]},
     [r"V_f: the vehicle's actuator limits \[-5, 0\.9\] V \(\S*x\.yaml: fleet\[0\]\.params\.V_min/V_max\)",
      r"hover input \d\.\d+ V of \S*x\.yaml: fleet\[0\]\.design_params"]),
    # motors-off inputs the actuators cannot take
    ({"backend": {"type": "bus", "safety": {"off_inputs": [-6.0, 0.0]}}},
     [r"V_f: the motors-off input -6 V \(\S*x\.yaml: backend\.safety\.off_inputs\)",
      r"the vehicle's actuator limits \[-5, 5\] V \(\S*x\.yaml: fleet\[0\]\.params\.V_min/V_max\)"]),
])
def test_contradictions_are_refused_when_the_experiment_loads(change, sides):
    d = doc(**change)
    if "fleet" not in change:
        d["fleet"] = d["fleet"][:1]
    with pytest.raises(ExperimentError) as info:
        resolve_experiment(d, ROOT / "x.yaml")
    for side in sides:
        assert __import__("re").search(side, str(info.value)), str(info.value)


def rig_file(tmp_path: Path, **keys) -> Path:
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(keys))
    return path


QUANSER = load_param_set("tandem3dof-quanser", VT)
LIU = load_param_set("tandem3dof-liu2006", VT)


def test_a_parameter_set_beyond_the_dac_and_amplifier_is_refused(tmp_path):
    rig = rig_file(tmp_path, amplifier_gain=3.0, dac_limits=[-5.0, 5.0])
    with pytest.raises(LimitsError) as info:
        check_rig(VT, QUANSER, SafetyConfig.for_vehicle("tandem3dof", rig), rig, rig_hardware(VT, rig))
    text = str(info.value)
    assert "the vehicle's actuator limits [-24, 24] V (the rig's parameters (--params): V_min/V_max)" in text
    assert f"the DAC range [-5.0, 5.0] V x amplifier gain 3 [-15, 15] V ({rig}: dac_limits x amplifier_gain)" in text
    # Quanser's own set-up (VoltPAQ gain 3, DAC at +-8 V = the amplifier's 24 V) fits the shipped set
    rig = rig_file(tmp_path, amplifier_gain=3.0, dac_limits=[-8.0, 8.0])
    check_rig(VT, QUANSER, SafetyConfig.for_vehicle("tandem3dof", rig), rig, rig_hardware(VT, rig))


def test_motors_off_outside_the_actuators_is_refused(tmp_path):
    rig = rig_file(tmp_path, amplifier_gain=1.0, dac_limits=[0.5, 5.0], safety={"off_inputs": [0.0, 0.0]})
    params = {**LIU, "V_min": 0.5}  # a unipolar amplifier: the motors cannot be switched off by 0 V
    with pytest.raises(LimitsError, match=rf"V_f: the motors-off input 0 V \({rig}: safety\.off_inputs\) is outside "
                                          r"the vehicle's actuator limits \[0\.5, 5\] V \(the rig's parameters"):
        check_rig(VT, params, SafetyConfig.for_vehicle("tandem3dof", rig), rig, rig_hardware(VT, rig))


def test_a_controller_the_rig_would_fault_on_is_refused_at_arming(tmp_path):
    """The experiment's controller may command +-5 V; this rig's configuration allows +-3 V: refused, naming
    the experiment's limit and the rig's; with backend.safety.inputs narrowing the controller it arms."""
    rig = rig_file(tmp_path, safety={"inputs": {"V_f": [-3.0, 3.0], "V_b": [-3.0, 3.0]}})
    cfg = SafetyConfig.for_vehicle("tandem3dof", rig)
    exp = resolve_experiment(doc(), ROOT / "x.yaml")
    with pytest.raises(LimitsError) as info:
        check_rig(VT, LIU, cfg, rig, None, exp, 0)
    text = str(info.value)
    assert "the experiment's controller may command -5 V" in text and "x.yaml: fleet[0].params.V_min/V_max" in text
    assert f"the rig's input envelope [-3, 3] V ({rig}: safety.inputs.V_f)" in text
    narrowed = resolve_experiment(doc(backend={"type": "bus", "safety": {"inputs": {"V_f": [-3, 3], "V_b": [-3, 3]}}}),
                                  ROOT / "x.yaml")
    check_rig(VT, LIU, cfg, rig, None, narrowed, 0)


def test_the_shipped_quanser_set_fits_the_safety_defaults():
    cfg = SafetyConfig.for_vehicle("tandem3dof")
    assert cfg.input_envelope(VT, QUANSER) == ([-24.0, -24.0], [24.0, 24.0])
    assert cfg.input_envelope(VT, LIU) == ([-5.0, -5.0], [5.0, 5.0])
    d = doc(backend={"type": "bus"})
    for v in d["fleet"]:
        v["params"] = "tandem3dof-quanser"
    resolve_experiment(d, ROOT / "x.yaml")  # no contradiction between the set and the rigs' defaults
    check_rig(VT, QUANSER, cfg, None, None)


@pytest.mark.parametrize("narrower", ["truth", "envelope"])
def test_anti_windup_acts_on_the_narrowest_limit(narrower):
    """An elevation step that needs more than 0.9 V: the truth plant saturates there (params V_max 0.9
    under a +-5 V design) or the rigs' envelope stops there (backend.safety): the controller clamps at
    0.9 V and freezes its integrators while clamped, so they stay bounded."""
    d = doc()
    d["reference"] = {"elevation": [{"step": {"time": 0.1, "magnitude": 20.0}}]}
    if narrower == "truth":
        for v in d["fleet"]:
            v["params"], v["design_params"] = {"set": "tandem3dof-liu2006", "V_max": 0.9}, "tandem3dof-liu2006"
    else:
        d["backend"] = {"type": "sim", "safety": {"inputs": {"V_f": [-5, 0.9], "V_b": [-5, 0.9]}}}
    exp = resolve_experiment(d, ROOT / "x.yaml")
    log, report = run_strategy(exp, prepare(exp), "serial", progress=False)
    u, xi = log.u[:, 0, :2], log.xi[:, 0, 0]
    assert u.max() <= 0.9 + 1e-12  # never beyond the narrowest limit (a rig's envelope would fault there)
    clamped = np.flatnonzero(np.isclose(u, 0.9).any(axis=1))[:-1]
    assert clamped.size > 10
    np.testing.assert_array_equal(xi[clamped + 1], xi[clamped])  # integrators frozen while clamped
    assert np.abs(xi).max() < 0.35  # rad s: bounded (not wound up over the saturated climb)
