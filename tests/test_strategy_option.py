"""``--strategy`` takes any strategy the experiment names (also ``own``, its vehicles' own controllers),
and a name it does not know is refused before anything runs, with the experiment's strategies."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def fleet(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fleet.cli", *args], capture_output=True, text=True, timeout=300)


def short(tmp_path: Path, name: str, **design) -> Path:
    doc = yaml.safe_load((ROOT / "experiments" / name).read_text())
    doc["run"]["duration"] = 0.5
    doc.setdefault("outputs", {})["figures"] = False
    if design:
        doc["design"].update(design)
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc))
    return path


def test_run_flies_the_strategy_the_experiment_names_itself(tmp_path):
    proc = fleet("run", str(short(tmp_path, "dzul2003_adaptive_altitude.yaml")), "--strategy", "own",
                 "--out", str(tmp_path / "own"), "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "own" / "report.json").is_file()


def test_an_unknown_strategy_is_refused_with_the_experiments_strategies(tmp_path):
    path = short(tmp_path, "liu2006_elevation_step.yaml", strategies={"decentralized": None})
    for command in ("run", "design"):
        out = tmp_path / command
        proc = fleet(command, str(path), "--strategy", "centralized", "--out", str(out))
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.strip().endswith(f"--strategy centralized: not a strategy of {path}; "
                                            "its strategies: decentralized"), proc.stderr
        assert not (out / "experiment.yaml").exists()  # refused before anything is written


def test_design_takes_the_experiments_names(tmp_path):
    path = short(tmp_path, "liu2006_elevation_step.yaml", strategies={"serial": None, "decentralized": None})
    proc = fleet("design", str(path), "--strategy", "serial", "--out", str(tmp_path / "d"), "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert [p.name for p in (tmp_path / "d").iterdir()] == ["design-serial.json"]
