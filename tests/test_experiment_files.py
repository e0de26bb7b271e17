"""Experiment files are validated before anything runs; errors name file and YAML path."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml

from fleet.experiment import ExperimentError, load_experiment, resolve_experiment
from fleet.reference import reference_signal

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted((ROOT / "experiments").glob("*.yaml"))
BASE = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())


def resolve(doc, tmp_path=None):
    return resolve_experiment(doc, (tmp_path or ROOT / "experiments") / "test.yaml")


def edited(**changes):
    doc = copy.deepcopy(BASE)
    for dotted, value in changes.items():
        node = doc
        *parents, last = dotted.split("__")
        for key in parents:
            node = node[int(key)] if key.isdigit() else node[key]
        node[int(last) if last.isdigit() else last] = value
    return doc


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_shipped_experiments_load(path):
    exp = load_experiment(path)
    assert exp.N >= 1 and exp.strategies


def test_negative_mass_names_the_yaml_path():
    doc = edited(fleet__2__params={"set": "tandem3dof-liu2006", "m_h": -1.4})
    with pytest.raises(ExperimentError, match=r"test\.yaml: fleet\[2\]\.params\.m_h: must be > 0, got -1\.4"):
        resolve(doc)


@pytest.mark.parametrize("changes, pattern", [
    ({"run__speed": 3}, r"test\.yaml: run: unknown key 'speed' \(known: control_rate, duration, "
                        r"integration_step, divergence_limit\)$"),
    ({"run__duration": "long"}, r"run\.duration: expected a number, got 'long'$"),
    ({"run__duration": -1}, r"run\.duration: must be > 0, got -1$"),
    ({"fleet__1__type": "quadcopter"}, r"fleet\[1\]\.type: unknown vehicle type 'quadcopter'"),
    ({"fleet__0__params": {"set": "tandem3dof-liu2006", "mass": 2}}, r"fleet\[0\]\.params\.mass: unknown parameter"),
    ({"fleet__0__params": "no-such-set"}, r"fleet\[0\]\.params: parameter set 'no-such-set'"),
    ({"fleet__1__id": "heli1"}, r"fleet\[1\]\.id: duplicate vehicle id 'heli1'"),
    ({"fleet__0__initial": {"yaw": 3}}, r"fleet\[0\]\.initial\.yaw: unknown state of tandem3dof"),
    ({"reference": {"altitude": [{"step": {"time": 1, "magnitude": 1}}]}}, r"reference\.altitude: not a performance output"),
    ({"design__Q": [1, 2, 3]}, r"design\.Q: expected 8 diagonal weights"),
    ({"design__R": [[1, 0], [0, 1], [0, 0]]}, r"design\.R: expected a 2x2 matrix"),
    ({"design__strategies": ["serial", "optimal"]}, r"design\.strategies"),
    ({"run__integration_step": 0.0007}, r"run\.integration_step: must divide the control period"),
    ({"design__sample_period": 0.01}, r"design\.sample_period: a discrete design must use the control period"),
    ({"topology": {"edges": [{"follower": "heli9", "source": "reference"}]}}, r"topology\.edges\[0\]\.follower: no vehicle 'heli9'"),
    ({"plant__friction": {"static": -1}}, r"plant\.friction\.static: must be >= 0, got -1$"),
    ({"plant__noise": {"heading": 0.1}}, r"plant\.noise\.heading: unknown state"),
])
def test_bad_files_are_refused_with_their_yaml_path(changes, pattern):
    with pytest.raises(ExperimentError, match=pattern):
        resolve(edited(**changes))


def test_unreadable_and_invalid_yaml(tmp_path):
    with pytest.raises(ExperimentError, match="cannot read experiment file"):
        load_experiment(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(ExperimentError, match=r"bad\.yaml: not valid YAML"):
        load_experiment(bad)


def test_reference_segments_in_display_units(tmp_path):
    (tmp_path / "path.csv").write_text("# t, elevation deg\n0, 0\n2, 10\n4, 10\n")
    doc = edited(reference={
        "elevation": [{"step": {"time": 1.0, "magnitude": 10.0}}],
        "travel": [{"sine": {"amplitude": 20.0, "frequency": 0.5, "start": 1.0, "stop": 3.0}},
                   {"waypoints": {"csv": "path.csv", "smoothing": 0.2}}],
    })
    exp = resolve(doc, tmp_path)
    t = np.arange(0, 5, 0.001)
    r = reference_signal(exp.reference, exp.channels, ["rad", "rad"], t, 0.001)
    assert r[999, 0] == 0.0 and r[1000, 0] == pytest.approx(np.radians(10.0))
    sine_peak = np.radians(20.0) * np.sin(2 * np.pi * 0.5 * 0.5)  # at t = 1.5 s
    ramp = np.radians(7.5)  # waypoint path at t = 1.5 s (linear part, smoothing negligible)
    assert r[1500, 1] == pytest.approx(sine_peak + ramp, abs=1e-4)
    assert r[-1, 1] == pytest.approx(np.radians(10.0), abs=1e-9)  # sine stopped, path held
    path_only = reference_signal({"travel": exp.reference["travel"][1:]}, ("travel",), ["rad"], t, 0.001)
    assert np.max(np.abs(np.diff(path_only[:, 0], 2))) < 1e-6  # smoothed waypoints: no kinks


def test_waypoint_times_must_increase():
    doc = edited(reference={"travel": [{"waypoints": {"points": [[0, 0], [2, 1], [1, 3]]}}]})
    with pytest.raises(ExperimentError, match=r"reference\.travel\[0\]\.waypoints\.points: times must be strictly"):
        resolve(doc)
