"""Every end of a run lands the vehicle before the motors go off: a run that completes normally
flies the controlled descent on simulated rigs (a Quanser rig's: tests/test_quanser_rig.py). Real
`fleet` processes on loopback, each ended by its PID."""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from procs import safe_events

from vehicles import get_type

pytestmark = pytest.mark.bus

ROOT = Path(__file__).resolve().parents[1]
BASE = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())
LANDING = get_type("tandem3dof").safety_defaults["landing"]  # deg


def experiment(tmp_path: Path, duration: float, rate: float, **backend) -> Path:
    doc = copy.deepcopy(BASE)
    doc["name"] = f"land-{os.getpid()}-{int(time.monotonic() * 1e3) % 100000}"
    doc["design"]["strategies"] = ["serial"]
    doc["reference"] = {"elevation": [{"step": {"time": 0.2, "magnitude": 10.0}}]}
    doc["run"] = {"duration": duration, "control_rate": rate}
    doc["backend"] = {"type": "bus", "mode": "lockstep", **backend}
    path = tmp_path / "land.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def check_descent(event: dict, start_deg: float) -> None:
    """A completed run's descent: from where the vehicle was down the ramp to the landing angle."""
    assert event["reason"] == "run completed" and event["landed"], event
    out = np.array([row[1] for row in event["trajectory"]])
    u = np.array([row[2:] for row in event["trajectory"]])
    assert abs(out[0] - start_deg) < 3.0, (out[0], start_deg)
    top = int(np.argmax(out))  # a vehicle still climbing when the run ends carries on by its momentum only
    assert out[top] - out[0] < 2.0, out
    assert np.all(np.diff(out[top:]) < 0.5), out  # then it ramps down (no climb beyond noise)
    assert abs(event["output"] - LANDING) < 1.0
    assert np.all(np.abs(u) <= 5.0 + 1e-12)  # clamped to the actuator limits


def test_a_completed_run_lands_every_simulated_rig(tmp_path):
    path = experiment(tmp_path, duration=1.5, rate=500.0)
    out = tmp_path / "out"
    run = subprocess.run([sys.executable, "-m", "fleet.cli", "run", str(path), "--out", str(out), "--quiet"],
                         capture_output=True, text=True, timeout=240)
    assert run.returncode == 0, run.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["status"] == "completed"
    events = safe_events(out)
    assert set(events) == {"heli1", "heli2", "heli3"}, events
    typed = report["safety_events"]  # the same, typed, from the rigs' event keys
    assert set(typed) == {"heli1", "heli2", "heli3"}, typed
    for vid, kinds in typed.items():
        assert kinds["landing"]["reason"] == kinds["safe_state"]["reason"] == "run completed"
        assert kinds["safe_state"]["landed"] and kinds["safe_state"]["output"] == pytest.approx(events[vid]["output"])
    assert not any("safe state reached" in line for line in report.get("bus_messages", []))
    with np.load(out / "log.npz") as log:
        final = np.degrees(log["x"][-1, :, 0])
    for i, vid in enumerate(("heli1", "heli2", "heli3")):
        print(f"MEASURED completed run: {vid} landed after {events[vid]['descent_s']:.2f} s (simulated)")
        check_descent(events[vid], final[i])
