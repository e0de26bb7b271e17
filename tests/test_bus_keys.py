"""The bus key-expression scheme and name validation."""

from __future__ import annotations

import pytest
import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st

from fleet.bus.keys import (KeyNameError, check_name, check_vehicle, fleet_key, parse_rig_key, parse_vehicle_key,
                            rig_key, vehicle_key)

names = st.from_regex(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}", fullmatch=True).filter(lambda n: n not in {"ref", "control", "abort", "rigs"})


def test_key_scheme():
    assert vehicle_key("lab", "heli1", "state") == "helilab/lab/heli1/state"
    assert vehicle_key("lab", "*", "cmd") == "helilab/lab/*/cmd"
    assert fleet_key("lab", "ref") == "helilab/lab/ref"
    assert fleet_key("*", "control") == "helilab/*/control"
    assert rig_key("lab", "heli1") == "helilab/lab/rigs/heli1"
    assert parse_vehicle_key(zenoh.KeyExpr("helilab/lab/heli1/z")) == ("lab", "heli1", "z")
    assert parse_rig_key("helilab/lab/rigs/heli1") == ("lab", "heli1")


@settings(deadline=None)
@given(names, names, st.sampled_from(["state", "cmd", "z", "status", "meta"]))
def test_valid_names_make_valid_concrete_zenoh_keys(fleet: str, vehicle: str, topic: str):
    for key in (vehicle_key(fleet, vehicle, topic), rig_key(fleet, vehicle), fleet_key(fleet, "ref")):
        assert str(zenoh.KeyExpr(key)) == key
        assert "*" not in key
    assert parse_vehicle_key(vehicle_key(fleet, vehicle, topic)) == (fleet, vehicle, topic)
    assert parse_rig_key(rig_key(fleet, vehicle)) == (fleet, vehicle)


@settings(deadline=None)
@given(st.one_of(names, st.text(max_size=80)))
def test_accepted_names_are_one_concrete_zenoh_chunk(name: str):
    try:
        check_name(name)
    except KeyNameError:
        return
    key = zenoh.KeyExpr(f"helilab/{name}/x")  # raises ZError if zenoh disagrees
    assert zenoh.KeyExpr("helilab/*/x").includes(key)
    assert name == "other" or not key.intersects("helilab/other/x")


@pytest.mark.parametrize("name, message", [
    ("", "empty"),
    ("a/b", "single key chunk"),
    ("heli*", "'\\*'"),
    ("**", "wildcards"),
    ("$*", "wildcards"),
    ("a?b", "'\\?'"),
    ("a#b", "'#'"),
    ("a b", "' '"),
    ("héli", "'é'"),
    ("-heli", "start with a letter or digit"),
    ("x" * 65, "at most 64"),
])
def test_bad_names_have_clear_errors(name: str, message: str):
    with pytest.raises(KeyNameError, match=message):
        check_name(name, "fleet name")


@pytest.mark.parametrize("name", ["ref", "control", "abort", "rigs"])
def test_reserved_vehicle_names(name: str):
    with pytest.raises(KeyNameError, match="reserved"):
        check_vehicle(name)
    assert check_name(name) == name  # fine as a fleet name


def test_bad_topics_and_keys():
    with pytest.raises(KeyNameError, match="unknown vehicle topic"):
        vehicle_key("lab", "heli1", "ref")
    with pytest.raises(KeyNameError, match="unknown fleet topic"):
        fleet_key("lab", "state")
    with pytest.raises(KeyNameError, match="must be a string"):
        check_name(3)  # type: ignore[arg-type]
    for key in ("helilab/lab/heli1", "other/lab/heli1/state", "helilab/lab/*/state"):
        with pytest.raises(KeyNameError):
            parse_vehicle_key(key)
    with pytest.raises(KeyNameError):
        parse_rig_key("helilab/lab/heli1/meta")
