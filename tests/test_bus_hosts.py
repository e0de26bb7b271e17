"""The hosts layout: one rig host (several vehicles in one tick loop) and one controller host (one
control step for every vehicle), alone or mixed with rigs started by hand; faults of a host.

Real `fleet` processes and zenoh sessions on loopback; every process ended by its PID, every wait
bounded. (The lockstep equality with the simulator in both layouts is in tests/test_bus_run.py.)
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from procs import fleet_process, kill_pid, safe_events, stop, wait_safe
from waits import wait_router
from test_bus_faults import (
    bound,
    finish,
    rig_config,
    start_run,
    wait_running,
    write_experiment,
)
from test_bus_run import relative_difference, short_experiment

from fleet.bus.backend import BusBackend
from fleet.bus.session import free_tcp_port, tcp_endpoint
from fleet.bus.supervisor import BusPlan
from fleet.experiment import load_experiment
from fleet.pipeline import prepare, run_strategy

pytestmark = pytest.mark.bus

IDS = ["heli1", "heli2", "heli3"]


def params_file(tmp_path: Path, exp, vid: str) -> Path:
    path = tmp_path / f"{vid}-params.yaml"
    v = exp.vehicles[[x.id for x in exp.vehicles].index(vid)]
    path.write_text(yaml.safe_dump({"vehicle": v.vtype.name, "params": dict(v.params)}))
    return path


def lockstep_equals_simulation(tmp_path: Path, exp, endpoint: str) -> dict:
    """Fly ``exp`` in lockstep through the router at ``endpoint``, every rig and controller joining
    from elsewhere; check that it completes equal to the simulation and return its report."""
    plan = BusPlan(mode="lockstep", connect=[endpoint], remote_rigs=IDS, remote_agents=IDS, rig_timeout=60.0)
    _, bus_report = run_strategy(exp, prepare(exp), "serial", progress=False, backend=BusBackend(plan, tmp_path / "bus"))
    assert bus_report["status"] == "completed", bus_report["message"]
    _, sim_report = run_strategy(exp, prepare(exp), "serial", progress=False)
    assert relative_difference(sim_report, bus_report) <= 1e-9
    return bus_report


def test_realtime_1khz_three_vehicles_in_the_hosts_layout_completes_with_timing(tmp_path):
    exp = short_experiment(tmp_path, duration=2.0, rate=1000.0)
    prep = prepare(exp)
    # timing statistics, not the watchdog: a loaded machine may stall a host for tenths of a second
    plan = BusPlan(mode="realtime", layout="hosts", safety={"watchdog_time": 2.0})
    _, report = run_strategy(exp, prep, "centralized", progress=False, backend=BusBackend(plan, tmp_path / "bus"))
    assert report["status"] == "completed", report["message"]
    assert set(json.loads((tmp_path / "bus" / "pids.json").read_text())) == {"host-rig", "host-agent"}
    timing = report["timing"]
    print(f"MEASURED hosts 1 kHz N=3: misses {timing['miss_percent']:.2f} %, latency {timing['latency_us']}")
    assert timing["mode"] == "realtime" and timing["samples"] > 0.5 * 3 * 2001
    assert timing["latency_us"]["p50"] > 0 and 0 <= timing["miss_percent"] < 100
    assert "host_tuning" in timing


def test_mixed_deployment_rig_host_hand_started_rig_and_controller_host_through_a_router(tmp_path):
    """heli1 and heli2 in a rig host started by hand (`fleet rig --id heli1 --id heli2`), heli3 in a
    rig of its own started by hand, every controller in one controller host (`fleet agent --all`),
    all through `fleet router`: the lockstep run equals the simulation."""
    endpoint = tcp_endpoint(free_tcp_port())
    exp = short_experiment(tmp_path, duration=0.3, remote_rigs=IDS, remote_agents=IDS, connect=[endpoint])
    p = {vid: str(params_file(tmp_path, exp, vid)) for vid in IDS}
    router = fleet_process("router", "--listen", endpoint, log=tmp_path / "router.log")
    procs = [router]
    try:
        wait_router(endpoint)
        procs.append(fleet_process("rig", "--id", "heli1", "--id", "heli2", "--vehicle", "tandem3dof",
                                   "--params", p["heli1"], "--params", p["heli2"], "--fleet", exp.name,
                                   "--connect", endpoint, log=tmp_path / "host-rig.log"))
        procs.append(fleet_process("rig", "--id", "heli3", "--vehicle", "tandem3dof", "--params", p["heli3"],
                                   "--fleet", exp.name, "--connect", endpoint, log=tmp_path / "heli3-rig.log"))
        procs.append(fleet_process("agent", "--all", "--fleet", exp.name, "--connect", endpoint,
                                   log=tmp_path / "host-agent.log"))
        bus_report = lockstep_equals_simulation(tmp_path, exp, endpoint)
        assert bus_report["timing"]["bundles"] == {"heli1": ["heli1", "heli2"]}  # heli3 keeps its own keys
        assert all(proc.poll() is None for proc in procs)  # hand-started hosts serve further runs
        events = wait_safe(tmp_path, set(IDS), 30, [tmp_path / "host-rig.log", tmp_path / "heli3-rig.log"])
        assert set(events) == set(IDS) and all(e["reason"] == "run completed" for e in events.values())
    finally:
        for proc in reversed(procs):
            stop(proc)


def test_killed_controller_host_lands_every_rig_by_its_watchdog(tmp_path):
    """SIGKILL on the controller host of every vehicle: every rig of the rig host lands by its own
    command watchdog (or the envelope first), each within the stated bound."""
    out = tmp_path / "out"
    proc = start_run(write_experiment(tmp_path, layout="hosts"), out)
    pids = {}
    try:
        pids = wait_running(out, ticks=60)
        assert set(pids) == {"host-rig", "host-agent"}
        t_fault = time.time()
        os.kill(pids["host-agent"], signal.SIGKILL)
        assert finish(proc, {}) != 0
        events = wait_safe(out, set(IDS), bound(500.0) + 10)
    finally:
        finish(proc, pids, timeout=1)
    assert set(events) == set(IDS), events
    for vid, event in events.items():
        print(f"MEASURED controller host killed: {vid} safe after {event['t_safe'] - t_fault:.2f} s "
              f"({event['reason']})")
        assert event["reason"].startswith(("watchdog", "envelope", "emergency stop")), event
        assert event["t_safe"] - t_fault < bound(500.0) + 1.0 and event["landed"]
    report = json.loads((out / "report.json").read_text())
    assert report["status"].startswith("aborted") and "controller host" in report["status"]


def test_killed_rig_host_aborts_the_run_and_the_other_rig_lands(tmp_path):
    """SIGKILL on the rig host of heli1 and heli2: the run aborts, heli3 (a rig started by hand)
    lands within the bound."""
    endpoint = tcp_endpoint(free_tcp_port())
    path = write_experiment(tmp_path, layout="hosts", connect=[endpoint], remote_rigs=["heli3"], rig_timeout=60)
    exp = load_experiment(path)
    router = fleet_process("router", "--listen", endpoint, log=tmp_path / "router.log")
    rig3 = fleet_process("rig", "--id", "heli3", "--vehicle", "tandem3dof", "--params",
                         str(params_file(tmp_path, exp, "heli3")), "--fleet", exp.name, "--connect", endpoint,
                         "--once", "--rig-config", str(rig_config(tmp_path)), log=tmp_path / "heli3-rig.log")
    out = tmp_path / "out"
    proc = start_run(path, out)
    pids = {"router": router.pid, "heli3": rig3.pid}
    try:
        pids.update(wait_running(out, ticks=60))
        t_fault = time.time()
        os.kill(pids["host-rig"], signal.SIGKILL)
        assert finish(proc, {}) != 0
        events = wait_safe(out, {"heli3"}, bound(500.0) + 10, [tmp_path / "heli3-rig.log"])
    finally:
        finish(proc, pids, timeout=1)
    assert "heli3" in events, events
    event = events["heli3"]
    print(f"MEASURED rig host killed: heli3 safe after {event['t_safe'] - t_fault:.2f} s ({event['reason']})")
    assert event["t_safe"] - t_fault < bound(500.0) + 1.0 and event["landed"]
    report = json.loads((out / "report.json").read_text())
    assert report["status"].startswith("aborted")
    assert "rig host heli1+heli2" in report["status"] or "left the bus" in report["status"]


@pytest.mark.parametrize("args, message", [
    (["--id", "heli1", "--id", "heli2", "--vehicle", "tandem3dof", "--params", "a", "--params", "b", "--params", "c"],
     "--params given 3 times for 2 --id (heli1, heli2)"),
    (["--id", "heli1", "--id", "heli1", "--vehicle", "tandem3dof"], "each vehicle at most once"),
    (["--id", "heli1", "--id", "heli2", "--vehicle", "tandem3dof", "--driver", "sim", "--driver", "quanser"],
     "rig heli2: --driver quanser needs --rig-config FILE"),
    (["--id", "heli1"], "--vehicle TYPE is required"),
])
def test_fleet_rig_with_several_ids_says_what_is_wrong(tmp_path, args, message):
    run = subprocess.run([sys.executable, "-m", "fleet.cli", "rig", *args, "--fleet", "lab", "--connect",
                          "tcp/127.0.0.1:1"], capture_output=True, text=True, timeout=60)
    assert run.returncode != 0 and message in run.stderr and "Traceback" not in run.stderr, run.stderr


@pytest.mark.parametrize("doc, message", [
    ({"vehicles": []}, "vehicles"),
    ({"vehicles": [{"id": "heli1", "vehicle": "tandem3dof", "driver": "mars"}]}, "vehicles[0].driver"),
    ({"vehicles": [{"id": "heli1", "vehicle": "tandem3dof"}, {"id": "heli1", "vehicle": "tandem3dof"}]},
     "heli1 more than once"),
    ({"vehicles": [{"id": "heli/1", "vehicle": "tandem3dof"}]}, "vehicles[0].id"),
    ({"vehicles": [{"id": "heli1", "vehicle": "tandem3dof", "rig_config": "nowhere.yaml"}]},
     "vehicles[0].rig_config: no file"),
    ({"vehicles": [{"id": "heli1", "vehicle": "nosuchtype"}]}, "rig heli1"),
])
def test_a_bad_rig_host_file_is_named_with_its_yaml_path(tmp_path, doc, message):
    host = tmp_path / "rig-host.yaml"
    host.write_text(yaml.safe_dump(doc))
    run = subprocess.run([sys.executable, "-m", "fleet.cli", "rig", "--host", str(host), "--fleet", "lab",
                          "--connect", "tcp/127.0.0.1:1"], capture_output=True, text=True, timeout=60)
    assert run.returncode != 0 and message in run.stderr and "Traceback" not in run.stderr, run.stderr
    assert str(host) in run.stderr or "rig heli1" in run.stderr


def test_a_rig_host_file_flies_its_vehicles(tmp_path):
    """`fleet rig --host FILE` (relative parameter files) serves a lockstep run like separate rigs."""
    endpoint = tcp_endpoint(free_tcp_port())
    exp = short_experiment(tmp_path, duration=0.2, remote_rigs=IDS, connect=[endpoint])
    for vid in IDS:
        params_file(tmp_path, exp, vid)
    host = tmp_path / "rig-host.yaml"
    host.write_text(yaml.safe_dump({"vehicles": [{"id": vid, "vehicle": "tandem3dof", "params": f"{vid}-params.yaml"}
                                                 for vid in IDS]}))
    router = fleet_process("router", "--listen", endpoint, log=tmp_path / "router.log")
    rig = fleet_process("rig", "--host", str(host), "--fleet", exp.name, "--connect", endpoint, "--once",
                        log=tmp_path / "host-rig.log")
    try:
        plan = BusPlan(mode="lockstep", connect=[endpoint], remote_rigs=IDS, rig_timeout=60.0)
        _, bus_report = run_strategy(exp, prepare(exp), "decentralized", progress=False,
                                     backend=BusBackend(plan, tmp_path / "bus"))
        _, sim_report = run_strategy(exp, prepare(exp), "decentralized", progress=False)
        assert bus_report["status"] == "completed", bus_report["message"]
        assert relative_difference(sim_report, bus_report) <= 1e-9
        assert rig.wait(timeout=60) == 0  # --once: it exits after the run, every vehicle landed
        assert set(safe_events(tmp_path, [tmp_path / "host-rig.log"])) == set(IDS)
    finally:
        kill_pid(rig.pid)
        stop(router)
