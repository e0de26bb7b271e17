"""Sanity warnings before a run: a reference outside the vehicle's safety
envelope or a segment after the end of the run is warned about on stderr, and refused with --strict."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from fleet.experiment import load_experiment
from fleet.sanity import sanity_warnings

ROOT = Path(__file__).resolve().parents[1]


def variant(tmp_path: Path, reference: dict, duration: float = 2.0, name: str = "liu2006_elevation_step") -> Path:
    doc = yaml.safe_load((ROOT / "experiments" / f"{name}.yaml").read_text())
    doc["reference"] = reference
    doc["run"]["duration"] = duration
    doc["design"]["strategies"] = {"serial": None}
    path = tmp_path / "variant.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def fleet(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fleet.cli", *args], capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("path", sorted((ROOT / "experiments").glob("*.yaml")), ids=lambda p: p.stem)
def test_shipped_experiments_are_plausible(path):
    assert sanity_warnings(load_experiment(path)) == []


def test_envelope_of_every_follower(tmp_path):
    # tandem3dof elevation envelope [-40, 45] deg around trim 0: an 80 deg step takes all three out
    found = sanity_warnings(load_experiment(variant(tmp_path, {"elevation": [{"step": {"time": 1.0, "magnitude": 80.0}}]})))
    assert [w for w, _ in found] == ["reference.elevation"] * 3
    assert found[0][1].startswith("heli1 would be commanded to elevation = 80 deg (absolute, trim 0 deg) at t = 1 s, "
                                  "outside the tandem3dof safety envelope [-40, 45] deg")
    assert "heli3" in found[2][1]
    # 40 deg is inside; the sum of two segments is what counts
    assert sanity_warnings(load_experiment(variant(tmp_path, {"elevation": [{"step": {"time": 1.0, "magnitude": 40.0}}]}))) == []
    two = {"elevation": [{"step": {"time": 0.5, "magnitude": 30.0}}, {"step": {"time": 1.0, "magnitude": 20.0}}]}
    assert len(sanity_warnings(load_experiment(variant(tmp_path, two)))) == 3


def test_segment_after_the_run(tmp_path):
    found = sanity_warnings(load_experiment(variant(tmp_path, {"elevation": [{"step": {"time": 1.0, "magnitude": 5.0}},
                                                                            {"step": {"time": 30.0, "magnitude": 5.0}}]})))
    assert found == [("reference.elevation[1].step", "starts at t = 30 s, at or after the end of the run "
                      "(run.duration = 2 s): it is never flown")]


def test_cli_warns_and_strict_refuses(tmp_path):
    path = variant(tmp_path, {"elevation": [{"step": {"time": 0.1, "magnitude": 80.0}}]}, duration=0.2)
    warned = fleet("run", str(path), "--out", str(tmp_path / "warned"), "--quiet")
    lines = warned.stderr.splitlines()
    assert sum(ln.startswith(f"fleet run: warning: {path}: reference.elevation: heli") for ln in lines) == 3, warned.stderr
    assert (tmp_path / "warned" / "report.json").is_file()
    strict = fleet("compare", str(path), "--out", str(tmp_path / "strict"), "--quiet", "--strict")
    assert strict.returncode == 2
    assert strict.stderr.strip().splitlines() == [
        f"fleet compare: error: {path}: reference.elevation: heli1 would be commanded to elevation = 80 deg (absolute, "
        "trim 0 deg) at t = 0.1 s, outside the tandem3dof safety envelope [-40, 45] deg: a rig lands there and the linear "
        "design does not hold (and 2 more warnings); refused because of --strict"]
    assert not (tmp_path / "strict" / "compare.json").exists()
