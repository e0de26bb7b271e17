"""``fleet report DIR`` rebuilds the report the run wrote: every section, ``closed_loop`` included."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def fleet(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fleet.cli", *args], capture_output=True, text=True, timeout=300)


def short_experiment(tmp_path: Path, name: str = "liu2006_elevation_step.yaml") -> Path:
    doc = yaml.safe_load((ROOT / "experiments" / name).read_text())
    doc["run"]["duration"] = 1.5
    doc.setdefault("outputs", {})["figures"] = False
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_a_rebuilt_run_report_equals_the_original(tmp_path):
    out = tmp_path / "run"
    proc = fleet("run", str(short_experiment(tmp_path)), "--strategy", "decentralized", "--out", str(out), "--quiet")
    assert proc.returncode == 0, proc.stderr
    original = json.loads((out / "report.json").read_text())
    assert "closed_loop" in original
    proc = fleet("report", str(out), "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert json.loads((out / "report.json").read_text()) == original


def test_a_rebuilt_comparison_equals_the_original(tmp_path):
    out = tmp_path / "cmp"
    assert fleet("compare", str(short_experiment(tmp_path)), "--out", str(out), "--quiet").returncode == 0
    original = json.loads((out / "compare.json").read_text())
    proc = fleet("report", str(out), "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert json.loads((out / "compare.json").read_text()) == original
    for name, report in original.items():
        assert json.loads((out / name / "report.json").read_text()) == report
