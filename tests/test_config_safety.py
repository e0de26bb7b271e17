"""Rig safety settings: merged key by key onto the vehicle type's defaults, refused when unusable, and checked before anything runs (``backend.safety`` at experiment load)."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml

from fleet.bus.safety import SafetyConfig, SafetyConfigError
from fleet.experiment import ExperimentError, resolve_experiment
from vehicles import get_type, load_param_set

ROOT = Path(__file__).resolve().parents[1]
BASE = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())


def rig_file(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "rig.yaml"
    path.write_text(text)
    return path


def test_an_envelope_naming_one_state_keeps_the_other_limits(tmp_path):
    cfg = SafetyConfig.for_vehicle("tandem3dof", rig_file(tmp_path, "safety: {envelope: {elevation: [-30, 40]}}"))
    assert cfg.envelope["elevation"] == [-30.0, 40.0]
    for name, limits in get_type("tandem3dof").safety_defaults["envelope"].items():
        if name != "elevation":
            assert cfg.envelope[name] == limits
    cfg = SafetyConfig.for_vehicle("tandem3dof", rig_file(tmp_path, "safety: {inputs: {V_f: [-3, 3]}}"))
    assert cfg.inputs == {"V_f": [-3.0, 3.0]}
    # an input the section does not name keeps the actuator limits of the vehicle's parameter set
    vt = get_type("tandem3dof")
    assert cfg.input_envelope(vt, load_param_set("tandem3dof-quanser", vt)) == ([-3.0, -24.0], [3.0, 24.0])


@pytest.mark.parametrize("text, message", [
    ("safety: {envelope: {elevaton: [-30, 40]}}",
     r"rig\.yaml: safety\.envelope\.elevaton: unknown state of tandem3dof; known: elevation, pitch"),
    ("safety: {inputs: {V_x: [0, 1]}}", r"safety\.inputs\.V_x: unknown input of tandem3dof"),
    ("safety: {descent_rate: .nan}", r"safety\.descent_rate: must be a finite number, got nan"),
    ("safety: {descent_rate: .inf}", r"safety\.descent_rate: must be a finite number, got inf"),
    ("safety: {landing: .nan}", r"safety\.landing: must be a finite number"),
    ("safety: {envelope: {elevation: [40, -30]}}", r"safety\.envelope: elevation: the lower limit must be below"),
    ("safety: {envelope: {elevation: [-30]}}", r"safety\.envelope\.elevation: needs at least 2 items"),
    ("safety: {landing: -60}", r"safety\.landing: -60 is outside the elevation envelope \[-40, 45\]"),
    ("safety: {off_inputs: [0]}", r"safety\.off_inputs: expected 2 values \(V_f, V_b\), got 1"),
    ("safety: {watchdog_time: 0}", r"safety\.watchdog_time: must be > 0, got 0"),
    ("safety: [1, 2]", r"rig\.yaml: safety: expected a mapping, got a list"),
    ("safety: {x: &a [*a]}", r"rig\.yaml: not valid YAML|refused"),
])
def test_unusable_safety_settings_are_refused_with_file_and_key(tmp_path, text, message):
    with pytest.raises(SafetyConfigError, match=message):
        SafetyConfig.for_vehicle("tandem3dof", rig_file(tmp_path, text))


def test_backend_safety_is_checked_when_the_experiment_loads():
    doc = copy.deepcopy(BASE)
    doc["backend"] = {"type": "bus", "safety": {"envelope": {"elevaton": [-30, 40]}}}
    with pytest.raises(ExperimentError, match=r"x\.yaml: backend\.safety\.envelope\.elevaton: unknown state"):
        resolve_experiment(doc, ROOT / "x.yaml")
    doc["backend"] = {"type": "bus", "safety": {"descent_rate": float("nan")}}
    with pytest.raises(ExperimentError, match=r"backend\.safety\.descent_rate: must be a finite number"):
        resolve_experiment(doc, ROOT / "x.yaml")
