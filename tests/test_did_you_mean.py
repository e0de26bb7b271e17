"""A mistyped key is named as the typo it is, first, with the closest key its section knows: in
experiment files, rig configurations, security files and sweep files."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml

from fleet.config import ConfigError
from fleet.experiment import resolve_experiment

ROOT = Path(__file__).resolve().parents[1]
BASE = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())


def experiment_message(mutate) -> str:
    doc = copy.deepcopy(BASE)
    mutate(doc)
    with pytest.raises(ConfigError) as info:
        resolve_experiment(doc, Path("x.yaml"))
    return str(info.value)


def test_a_typo_in_a_required_key_is_reported_as_the_unknown_key_with_the_closest_known_one():
    def typo(doc):
        doc["run"]["durationn"] = doc["run"].pop("duration")
    assert experiment_message(typo) == "x.yaml: run: unknown key 'durationn' (did you mean 'duration'?)"


@pytest.mark.parametrize("mutate, text", [
    (lambda d: d.update(referense=d.pop("reference")), "x.yaml: (top level): unknown key 'referense' "
                                                        "(did you mean 'reference'?)"),
    (lambda d: d["fleet"][0].update(paramz={}), "x.yaml: fleet[0]: unknown key 'paramz' (did you mean 'params'?)"),
    (lambda d: d["design"].update(strategys=d["design"]["strategies"]),
     "x.yaml: design: unknown key 'strategys' (did you mean 'strategies'?)"),
])
def test_experiment_typos_get_the_closest_key_of_their_own_section(mutate, text):
    assert experiment_message(mutate) == text


def test_rig_configuration_typo(tmp_path):
    from fleet.config.safety import SafetyConfig, SafetyConfigError

    rig = tmp_path / "rig.yaml"
    rig.write_text(yaml.safe_dump({"safety": {"descent_rat": 3}}))
    with pytest.raises(SafetyConfigError, match=r"rig\.yaml: safety: unknown key 'descent_rat' "
                                                r"\(did you mean 'descent_rate'\?\)$"):
        SafetyConfig.for_vehicle("tandem3dof", rig)


def test_security_file_typo(tmp_path):
    from fleet.bus.security.file import SecurityConfigError, security_from_mapping

    with pytest.raises(SecurityConfigError, match=r"unknown key 'tsl' \(did you mean 'tls'\?\)$"):
        security_from_mapping({"tsl": {"ca": "ca.pem"}}, tmp_path / "lab.yaml")


def test_sweep_file_typos(tmp_path):
    from fleet.sweep.spec import SweepError, load_sweep

    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump({"parameters": {"d": {"targt": "delay", "values": [0, 0.01]}}}))
    with pytest.raises(SweepError, match=r"parameters\.d\.targt: unknown key \(did you mean 'target'\?\)$"):
        load_sweep(path)
    path.write_text(yaml.safe_dump({"mdoe": "grid", "parameters": {"d": {"target": "delay", "values": [0]}}}))
    with pytest.raises(SweepError, match=r"mdoe: unknown key \(did you mean 'mode'\?\)$"):
        load_sweep(path)
