"""Rough edges a new user meets at the command line: ``fleet --version``, a
closed pipe (``| head``), ``fleet report`` on a compare directory, ``fleet router --listen foo``."""

from __future__ import annotations

import json
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def fleet(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fleet.cli", *args], capture_output=True, text=True, timeout=timeout)


def test_version():
    proc = fleet("--version")
    assert proc.returncode == 0
    assert proc.stdout.strip() == f"helilab {version('helilab')}"


def test_closed_pipe_is_quiet():
    """The reader is gone before the command writes (as `| head -c 10` after its bytes): no error text."""
    proc = subprocess.Popen([sys.executable, "-m", "fleet.cli", "model", "tandem3dof", "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # long before the child has imported anything
    try:
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)
    assert err.decode() == ""
    assert proc.returncode == 141


def test_run_failures_have_the_command_prefix(tmp_path):
    proc = fleet("report", str(tmp_path), timeout=60)
    assert proc.returncode == 1
    assert proc.stderr == (f"fleet report: error: {tmp_path}: no experiment.yaml (is this an output directory of "
                           "fleet run or fleet compare?)\n")


def test_router_endpoint_is_a_sentence():
    proc = fleet("router", "--listen", "foo", timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip() == ("fleet router: error: listen/endpoints: 'foo' is not an endpoint of the form "
                                   "<protocol>/<address>, e.g. tcp/127.0.0.1:7447 or tls/lab-router:7447")


def test_zenoh_debug_structures_become_their_message():
    from fleet.bus.session import zenoh_message

    raw = ('Json5Err(Message { msg: "Endpoints must be of the form <protocol>/<address>: foo", '
           'location: Some(Location { line: 1, column: 1 }) })')
    assert zenoh_message(ValueError(raw)) == "Endpoints must be of the form <protocol>/<address>: foo"


def test_report_understands_a_compare_directory(tmp_path):
    doc = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())
    doc["run"]["duration"] = 1.5
    doc.setdefault("outputs", {})["figures"] = False
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(doc))
    out = tmp_path / "cmp"
    assert fleet("compare", str(path), "--out", str(out), "--quiet").returncode == 0
    before = json.loads((out / "compare.json").read_text())
    for name in before:
        (out / name / "report.json").unlink()
    (out / "compare.json").unlink()
    proc = fleet("report", str(out))
    assert proc.returncode == 0, proc.stderr
    after = json.loads((out / "compare.json").read_text())
    assert list(after) == ["serial", "decentralized", "centralized"]
    for name in before:
        assert after[name]["totals"] == before[name]["totals"]
        assert json.loads((out / name / "report.json").read_text())["totals"] == before[name]["totals"]
    assert "decentralized" in proc.stdout and "centralized" in proc.stdout
