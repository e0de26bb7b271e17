"""Bad sweep files get one clear error naming the file and the YAML path."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from fleet.cli import main
from fleet.sweep.run import plan
from fleet.sweep.spec import SweepError

ROOT = Path(__file__).resolve().parents[1]
ELEVATION = ROOT / "experiments" / "liu2006_elevation_step.yaml"


def sweep_file(tmp_path: Path, doc) -> Path:
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False) if not isinstance(doc, str) else doc)
    return path


@pytest.mark.parametrize("doc, expected", [
    ({"parameters": {"mass": {"target": "params.mass", "values": [1.0]}}},
     "parameters.mass.target: unknown parameter 'mass' of tandem3dof (vehicle heli1); known: g, m_h"),
    ({"parameters": {"x": {"target": "plant.speed", "values": [1.0]}}},
     "parameters.x.target: unknown parameter 'plant.speed'; known: plant.delay"),
    ({"parameters": {"x": {"target": "reference.travel[0].step.magnitude", "values": [1.0]}}},
     "parameters.x.target: unknown parameter 'reference.travel[0].step.magnitude': not in the experiment document"),
    ({"parameters": {"m": {"target": "params.m_h", "low": 2.0, "high": 1.0, "steps": 3}}},
     "parameters.m: empty range: low (2) must be below high (1)"),
    ({"parameters": {"m": {"target": "params.m_h", "values": []}}},
     "parameters.m.values: List should have at least 1 item"),
    ({"parameters": {"m": {"target": "params.m_h", "low": 1.0, "high": 2.0}}},
     "parameters.m: a grid sweep needs values, or low, high and steps"),
    ({"parameters": {"m": {"target": "params.m_h", "values": [1.5], "speed": 3}}},
     "parameters.m.speed: unknown key"),
    ({"mode": "random", "parameters": {"m": {"target": "params.m_h", "values": [1.5]}}},
     "(top level): mode random needs samples"),
    ({"parameters": {"m": {"target": "params.m_h", "vehicles": ["heli9"], "values": [1.5]}}},
     "parameters.m.vehicles: no vehicle 'heli9'"),
    ({"parameters": {"d": {"target": "plant.delay", "vehicles": ["heli2"], "values": [0.01]}}},
     "parameters.d.vehicles: plant.delay is fleet-wide"),
    ({"strategies": ["serial", "pid"], "parameters": {"m": {"target": "params.m_h", "values": [1.5]}}},
     "strategies[1]: Input should be 'serial', 'decentralized' or 'centralized'"),
    ({"parameters": {"m_h": {"target": "params.m_h", "vehicles": ["heli2"], "values": [1.6, 1.2]}}},
     "parameters.m_h: scenario s00001 (m_h = 1.2) is not a valid experiment: fleet[1].params.m_w: counterweight moment"),
    ({"mode": "random", "samples": 50, "seed": 1, "parameters": {
        "K_f": {"target": "params.K_f", "distribution": "normal", "mean": 0.1, "std": 0.3}}},
     "parameters.K_f: scenario s0000"),
    ("parameters: [1, 2", "not valid YAML"),
    ("- 1\n- 2\n", "(top level): expected a mapping"),
])
def test_bad_sweep_files(tmp_path, doc, expected):
    path = sweep_file(tmp_path, doc)
    with pytest.raises(SweepError) as err:
        plan(ELEVATION, path)
    assert str(err.value).startswith(f"{path}: ")
    assert expected in str(err.value), str(err.value)


def test_cli_prints_one_line_not_a_traceback(tmp_path, capsys):
    path = sweep_file(tmp_path, {"parameters": {"mass": {"target": "params.mass", "values": [1.0]}}})
    assert main(["sweep", str(ELEVATION), "--over", str(path), "--out", str(tmp_path / "o"), "--engine", "serial"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("fleet sweep: error: ") and "parameters.mass.target" in err[0]


def test_grid_and_random_scenarios(tmp_path):
    grid = sweep_file(tmp_path, {"parameters": {
        "step": {"target": "reference.elevation[0].step.magnitude", "values": [5.0, 10.0]},
        "K_f": {"target": "params.K_f", "vehicles": ["heli2"], "low": 0.9, "high": 1.1, "steps": 3, "relative": True}}})
    _, _, _, scenarios, strategies = plan(ELEVATION, grid)
    assert strategies == ["serial", "decentralized", "centralized"]
    assert [s.inputs for s in scenarios][:2] == [{"step": 5.0, "K_f": 0.9}, {"step": 5.0, "K_f": 1.0}]
    assert len(scenarios) == 6
    assert scenarios[0].assignments == [(("reference", "elevation", 0, "step", "magnitude"), 5.0),
                                        (("fleet", 1, "params", "K_f"), pytest.approx(0.9 * 0.625))]
    rand = sweep_file(tmp_path, {"mode": "random", "samples": 5, "seed": 3, "strategies": ["centralized"],
                                 "parameters": {"lag": {"target": "plant.motor_lag", "distribution": "log_uniform",
                                                        "low": 0.001, "high": 0.1},
                                                "seed": {"target": "plant.seed", "values": [1, 2, 3]}}})
    _, _, _, first, strategies = plan(ELEVATION, rand)
    _, _, _, again, _ = plan(ELEVATION, rand)
    assert strategies == ["centralized"] and len(first) == 5
    assert [s.inputs for s in first] == [s.inputs for s in again]  # seeded
    assert all(0.001 <= s.inputs["lag"] <= 0.1 for s in first)
    assert all(isinstance(dict(s.assignments)[("plant", "seed")], int) for s in first)
