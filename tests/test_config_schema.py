"""The JSON schema that editors use is generated from the typed models and agrees with them."""

from __future__ import annotations

import copy
from pathlib import Path

import jsonschema
import pytest
import yaml

from fleet.commands.schema import schema

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted((ROOT / "experiments").glob("*.yaml"))


@pytest.fixture(scope="module")
def validator():
    return jsonschema.Draft202012Validator(schema("experiment"))


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_every_shipped_experiment_is_valid_under_the_generated_schema(validator, path):
    assert list(validator.iter_errors(yaml.safe_load(path.read_text()))) == []


@pytest.mark.parametrize("edit", [
    lambda d: d["run"].update(speed=3),
    lambda d: d["run"].update(duration=-1),
    lambda d: d["fleet"][0].update(controller={"type": "dzul"}),
    lambda d: d.update(backend={"type": "bus", "mode": "fast"}),
])
def test_the_schema_refuses_what_the_models_refuse(validator, edit):
    doc = copy.deepcopy(yaml.safe_load(SHIPPED[0].read_text()))
    edit(doc)
    assert list(validator.iter_errors(doc))


def test_rig_configuration_schema():
    v = jsonschema.Draft202012Validator(schema("rig"))
    assert not list(v.iter_errors({"safety": {"envelope": {"elevation": [-30, 40]}, "descent_rate": 10}}))
    assert list(v.iter_errors({"safety": {"watchdog": 3}}))
