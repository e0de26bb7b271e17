"""Every end of a run lands the vehicle before the motors go off: a run that completes normally
flies the controlled descent, on simulated rigs and on a rig with the Quanser driver whose HIL
board is a stand-in wired to a simulated helicopter (``tests/quanser_standin``). Real `fleet`
processes on loopback, each ended by its PID."""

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
from procs import fleet_process, kill_pid, safe_events, stop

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


def test_a_completed_run_lands_a_quanser_rig_before_its_motors_go_off(tmp_path):
    """heli1 flies on the Quanser driver (HIL stand-in); at the end of the run its DAC ramps down
    with the descent and goes to 0 V only once the helicopter is at the landing angle."""
    from fleet.bus.session import free_tcp_port, tcp_endpoint
    from fleet.experiment import load_experiment

    rate = 200.0
    endpoint = tcp_endpoint(free_tcp_port())
    path = experiment(tmp_path, duration=2.0, rate=rate, connect=[endpoint], remote_rigs=["heli1"], rig_timeout=60)
    exp = load_experiment(path)
    params = tmp_path / "heli1.yaml"
    params.write_text(yaml.safe_dump({"vehicle": "tandem3dof", "params": exp.vehicles[0].params}))
    board = {"counts_per_rev": [2.0**20] * 3, "encoder_sign": [1, 1, 1], "encoder_offset": [0.0, 0.0, 0.0],
             "amplifier_gain": 3.0}
    rig_config = tmp_path / "quanser.yaml"
    rig_config.write_text(yaml.safe_dump({"board_type": "q8_usb", "encoder_channels": [0, 1, 2],
                                          "analog_channels": [0, 1], "dac_limits": [-5.0, 5.0],
                                          "rate_filter": 0.01, "watchdog": 0.5, **board}))
    dac_log = tmp_path / "dac.jsonl"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "tests" / "quanser_standin"),
                                                        os.environ.get("PYTHONPATH", str(ROOT))]),
           "HELILAB_STANDIN": json.dumps({**board, "params": exp.vehicles[0].params, "period": 1 / rate,
                                          "log": str(dac_log)})}
    router = fleet_process("router", "--listen", endpoint, log=tmp_path / "router.log")
    with open(tmp_path / "heli1-rig.log", "w") as log:
        rig = subprocess.Popen([sys.executable, "-m", "fleet.cli", "rig", "--vehicle", "tandem3dof", "--id", "heli1",
                                "--params", str(params), "--driver", "quanser", "--rig-config", str(rig_config),
                                "--fleet", exp.name, "--connect", endpoint, "--once"],
                               stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env)
    try:
        run = subprocess.run([sys.executable, "-m", "fleet.cli", "run", str(path), "--out", str(tmp_path / "out"),
                              "--quiet"], capture_output=True, text=True, timeout=240)
        assert run.returncode == 0, run.stderr + (tmp_path / "heli1-rig.log").read_text()
        rig.wait(timeout=30)  # --once: it exits after landing
    finally:
        for proc in (rig, router):
            stop(proc)
            kill_pid(proc.pid)
    event = safe_events(tmp_path / "out", [tmp_path / "heli1-rig.log"])["heli1"]
    rows = np.array([json.loads(line) for line in dac_log.read_text().splitlines()])
    elevation, volts = np.degrees(rows[:, 1]), rows[:, 2:]
    flying = np.nonzero(np.any(volts != 0.0, axis=1))[0]
    assert flying.size > 2 * rate and np.all(volts[flying[-1] + 1 :] == 0.0)
    off = flying[-1] + 1  # the write that switched the motors off
    jump = np.max(np.abs(volts[off] - volts[off - 1]))
    steps = np.max(np.abs(np.diff(volts[flying[-1] - int(rate) : off + 1], axis=0)))
    print(f"MEASURED Quanser stand-in: motors off at elevation {elevation[off]:.2f} deg with a last DAC step of "
          f"{jump:.3f} V; largest DAC step in the last second {steps:.3f} V; descent {event['descent_s']:.2f} s")
    assert abs(elevation[off] - LANDING) < 1.5, elevation[off]  # not in flight where the run ended (10 deg)
    assert steps < 0.35
    with np.load(tmp_path / "out" / "log.npz") as log:  # a real rig's truth is its measurement
        check_descent(event, float(np.degrees(log["x"][-1, 0, 0])))
