"""What a user who mistypes an experiment is told: the file, the YAML path and a helilab sentence, checked with the exact texts."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml

from fleet.config import ConfigError
from fleet.config.yamlfile import MAX_DEPTH, parse_yaml
from fleet.experiment import ExperimentError, load_experiment, resolve_experiment
from fleet.pipeline import prepare

ROOT = Path(__file__).resolve().parents[1]
BASE = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())


def message(mutate) -> str:
    doc = copy.deepcopy(BASE)
    mutate(doc)
    with pytest.raises(ExperimentError) as info:
        prepare(resolve_experiment(doc, Path("x.yaml")))
    return str(info.value)


@pytest.mark.parametrize("mutate, text", [
    (lambda d: d["fleet"][0].update(controller={"type": "pid"}),
     "x.yaml: fleet[0].controller: unknown controller type 'pid'; known: dzul, state_feedback, tracker"),
    (lambda d: d["fleet"][0].update(controller={"type": "state_feedback", "design": "lqr"}),
     "x.yaml: fleet[0].controller: state_feedback needs design: lq or pole_placement, got 'lqr'"),
    (lambda d: d["design"].update(strategies={"serial": None, "optimal": None}),
     "x.yaml: design.strategies: unknown strategy 'optimal'; known: serial, decentralized, centralized"),
    (lambda d: d.update(topology={"edges": [{"follower": "heli1", "source": "heli2"},
                                            {"follower": "heli2", "source": "heli1"},
                                            {"follower": "heli3", "source": "heli2"}]}),
     "x.yaml: topology: heli1, heli2, heli3 are not connected to the reference r through any chain of leaders"),
    (lambda d: d["run"].update(speed=3), "x.yaml: run: unknown key 'speed' (known: control_rate, duration, "
                                          "integration_step, divergence_limit)"),
    (lambda d: d["run"].update(duration=0), "x.yaml: run.duration: must be > 0, got 0"),
    (lambda d: d["run"].update(duration=float("inf")), "x.yaml: run.duration: must be a finite number, got inf"),
    (lambda d: d["run"].update(divergence_limit=float("nan")),
     "x.yaml: run.divergence_limit: must be a finite number, got nan"),
    (lambda d: d["run"].update(control_rate=1e12), "x.yaml: run.control_rate: must be <= 100000, got 1e+12"),
    (lambda d: d["run"].update(integration_step=1e-300),
     "x.yaml: run.integration_step: at most 10000 RK4 steps per control period (1e-07 s), got 1e-300"),
    (lambda d: d.update(outputs={"log_every": 0}), "x.yaml: outputs.log_every: must be >= 1, got 0"),
    (lambda d: d["plant"].update(delay=1e9), "x.yaml: plant.delay: 1e+09 s is not shorter than the run (20 s)"),
    (lambda d: d["plant"].update(motor_lag=1e-9),
     "x.yaml: plant.motor_lag: 1e-09 s is too short for RK4 at run.integration_step = 0.001 s "
     "(at least 0.0004 s, or 0 for no lag)"),
    (lambda d: d["reference"]["elevation"][0]["step"].update(magnitude=float("-inf")),
     "x.yaml: reference.elevation[0].step.magnitude: must be a finite number, got -inf"),
    (lambda d: d["reference"].update(elevation=[{"stepp": {}}]),
     "x.yaml: reference.elevation[0]: a reference segment is a mapping with one key: step, sine, waypoints, prbs, multisine"),
    (lambda d: d["design"].update(strategies=[]), "x.yaml: design.strategies: must not be empty"),
    (lambda d: d["fleet"][0].update(params={"set": "tandem3dof-liu2006", "m_h": float("nan")}),
     "x.yaml: fleet[0].params: m_h: expected a finite number, got nan"),
    (lambda d: d.update(fleet=[dict(d["fleet"][0], id=f"h{i}") for i in range(1000)]),
     "x.yaml: fleet: allows at most 200 items, got 1000"),
])
def test_messages_name_the_path_in_helilab_words(mutate, text):
    assert message(mutate) == text


def test_a_run_too_large_is_refused_with_its_estimate():
    text = message(lambda d: d["run"].update(duration=5000))
    assert text.startswith("x.yaml: run: this run would need about 1.8 GiB") and "the limit is 1 GiB" in text
    text = message(lambda d: d["run"].update(duration=1e6))
    assert text.startswith("x.yaml: run: 1,000,000,001 ticks of 3 vehicles are more than the limit")


def test_integration_step_null_means_the_control_period():
    doc = copy.deepcopy(BASE)
    doc["run"]["integration_step"] = None
    exp = resolve_experiment(doc, Path("x.yaml"))
    assert exp.run.integration_step == pytest.approx(1e-3) and exp.run.substeps == 1


def test_empty_file_syntax_error_and_csv_with_a_header(tmp_path):
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    with pytest.raises(ExperimentError, match=r"^.*empty\.yaml: the file is empty$"):
        load_experiment(empty)
    broken = tmp_path / "broken.yaml"
    broken.write_text("name: x\nfleet: [unclosed\n")
    with pytest.raises(ExperimentError, match=r"broken\.yaml: not valid YAML \(line 3, column 1\)"):
        load_experiment(broken)
    (tmp_path / "path.csv").write_text("time_s,travel_deg\n0,0\n2,10\n")
    doc = copy.deepcopy(BASE)
    doc["reference"] = {"travel": [{"waypoints": {"csv": "path.csv"}}]}
    (tmp_path / "exp.yaml").write_text(yaml.safe_dump(doc))
    assert load_experiment(tmp_path / "exp.yaml").reference["travel"][0]["waypoints"]["points"] == [[0, 0], [2, 10]]


def test_yaml_bombs_and_deep_nesting_are_refused_before_validation():
    bomb = "a: &a [x, x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{chr(98 + k)}: &{chr(98 + k)} [{', '.join(['*' + chr(97 + k)] * 10)}]\n" for k in range(7))
    with pytest.raises(ConfigError, match=r"f\.yaml: the document expands to more than 1,000,000 values"):
        parse_yaml(bomb, "f.yaml")
    with pytest.raises(ConfigError, match=rf"f\.yaml: nested more than {MAX_DEPTH} levels deep"):
        parse_yaml("[" * 5000 + "]" * 5000, "f.yaml")
