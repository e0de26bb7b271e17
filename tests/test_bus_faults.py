"""Faults on the bus: processes killed mid-run, the recorder killed, bad and stale samples.

Every test runs `fleet run --backend bus` as a real process with real rig and agent processes
on loopback; PIDs come from DIR/bus/pids.json and every process is ended by its PID.
Expected behaviour (asserted): the affected rig reaches its safe state within the stated bound
(watchdog + descent ramp + settle time), the other rigs reach safe state too because the run
cannot continue, the run ends marked aborted with the reason, and the log up to the fault is
complete and readable (`fleet report DIR` rebuilds the report from the crash-safe chunks).
"""

from __future__ import annotations

import copy
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from procs import fleet_process, kill_pid, safe_events, wait_safe
from waits import wait_until

from fleet.bus.backend import BusBackend
from fleet.bus.safety import SafetyConfig
from vehicles import get_type

pytestmark = pytest.mark.bus

ROOT = Path(__file__).resolve().parents[1]
BASE = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())


def write_experiment(tmp_path: Path, mode: str = "realtime", duration: float = 8.0, rate: float = 500.0,
                     **backend) -> Path:
    doc = copy.deepcopy(BASE)
    doc["name"] = f"faults-{os.getpid()}-{int(time.monotonic() * 1e3) % 100000}"
    doc["design"]["strategies"] = ["serial"]
    doc["reference"] = {"elevation": [{"step": {"time": 0.2, "magnitude": 10.0}}]}
    doc["run"] = {"duration": duration, "control_rate": rate}
    # a 1 s watchdog: long enough that a loaded CI machine does not trip it by itself
    doc["backend"] = {"type": "bus", "mode": mode, "safety": {"watchdog_time": WATCHDOG}, **backend}
    path = tmp_path / "faults.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def start_run(path: Path, out: Path) -> subprocess.Popen:
    log = open(out.parent / f"{out.name}-run.log", "w")
    return subprocess.Popen([sys.executable, "-m", "fleet.cli", "run", str(path), "--out", str(out), "--quiet"],
                            stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)


def wait_running(out: Path, ticks: int, timeout: float = 90.0) -> dict:
    """PIDs of the run's processes once the recorder has stored ``ticks`` ticks (bounded wait)."""
    chunks = out / "bus" / "truth.chunks"
    from fleet.chunks import read_chunks

    wait_until(lambda: chunks.is_file() and len(read_chunks(chunks)[0]) >= ticks, timeout,
               f"the run going ({ticks} ticks recorded)", 0.1)
    return json.loads((out / "bus" / "pids.json").read_text())


WATCHDOG = 1.0  # s, the rigs' command watchdog in these tests


def bound(rate: float) -> float:
    """Stated bound on fault -> safe state for a tandem3dof rig: watchdog + ramp + settle + 1 s."""
    d = get_type("tandem3dof").safety_defaults
    ramp = (45.0 - d["landing"]) / d["descent_rate"]  # from the top of the envelope
    return WATCHDOG + ramp + SafetyConfig().settle + 1.0


def finish(proc: subprocess.Popen, pids: dict, timeout: float = 60.0) -> int:
    try:
        return proc.wait(timeout=timeout)
    finally:
        if proc.poll() is None:
            kill_pid(proc.pid)
        for pid in pids.values():
            kill_pid(pid)


def rig_config(tmp_path: Path) -> Path:
    """The safety section hand-started rigs get in these tests (the same watchdog as spawned ones)."""
    path = tmp_path / "rig-config.yaml"
    path.write_text(yaml.safe_dump({"safety": {"watchdog_time": WATCHDOG}}))
    return path


def hand_started(args: list[str], log: Path) -> subprocess.Popen:
    return fleet_process(*args, log=log)


def check_aborted_run(out: Path, t_fault: float, faulty: str, faulty_reason: str) -> dict:
    """Every rig safe within the bound, the run marked aborted, the log up to the fault readable."""
    events = safe_events(out)
    assert set(events) == {"heli1", "heli2", "heli3"}, events
    assert events[faulty]["reason"].startswith(faulty_reason), events[faulty]
    for vid, event in events.items():
        print(f"MEASURED {faulty} fault: {vid} safe after {event['t_safe'] - t_fault:.2f} s ({event['reason']})")
        assert event["t_safe"] - t_fault < bound(500.0) + (0 if vid == faulty else 1.0), (vid, event)
        assert event["landed"] and abs(event["output"] - get_type("tandem3dof").safety_defaults["landing"]) < 1.0
    report = json.loads((out / "report.json").read_text())
    assert report["status"].startswith("aborted")
    with np.load(out / "log.npz") as log:
        assert log["t"].size > 50 and np.all(np.isfinite(log["x"][:, :, :6]))
    rebuilt = subprocess.run([sys.executable, "-m", "fleet.cli", "report", str(out)], capture_output=True, text=True,
                             timeout=120)
    assert rebuilt.returncode == 0 and "aborted" in rebuilt.stdout
    return {"events": events, "report": report}


def test_killed_agent_trips_the_rigs_watchdog(tmp_path):
    """An agent on another host dies: its rig's command watchdog brings it down; the run aborts."""
    from fleet.bus.session import free_tcp_port, tcp_endpoint

    endpoint = tcp_endpoint(free_tcp_port())
    path = write_experiment(tmp_path, connect=[endpoint], remote_agents=["heli2"])
    fleet = yaml.safe_load(path.read_text())["name"]
    router = hand_started(["router", "--listen", endpoint], tmp_path / "router.log")
    agent = hand_started(["agent", "--id", "heli2", "--fleet", fleet, "--connect", endpoint, "--once"],
                         tmp_path / "agent.log")
    out = tmp_path / "out"
    proc = start_run(path, out)
    pids = {"router": router.pid, "agent": agent.pid}
    try:
        pids.update(wait_running(out, ticks=60))
        t_fault = time.time()
        os.kill(agent.pid, signal.SIGKILL)
        assert finish(proc, {}) != 0
    finally:
        finish(proc, pids, timeout=1)
    # heli2's watchdog trips; on a loaded machine another rig's watchdog may trip first and the
    # supervisor's abort lands heli2 instead: either way every rig is safe within the bound
    result = check_aborted_run(out, t_fault, "heli2", ("watchdog", "emergency stop"))
    assert "watchdog" in result["report"]["status"]


def test_killed_local_agent_or_rig_aborts_the_run(tmp_path):
    """A process the supervisor started dies: every rig goes to its safe state at once."""
    for victim in ("heli2-agent", "heli3-rig"):
        out = tmp_path / victim
        proc = start_run(write_experiment(tmp_path, layout="per-vehicle"), out)
        pids = {}
        try:
            pids = wait_running(out, ticks=60)
            t_fault = time.time()
            os.kill(pids[victim], signal.SIGKILL)
            assert finish(proc, {}) != 0
        finally:
            finish(proc, pids, timeout=1)
        survivors = {"heli1", "heli2", "heli3"} - ({"heli3"} if victim == "heli3-rig" else set())
        events = wait_safe(out, survivors, bound(500.0) + 10)
        assert survivors <= set(events), events
        for vid in survivors:
            print(f"MEASURED {victim} killed: {vid} safe after {events[vid]['t_safe'] - t_fault:.2f} s "
                  f"({events[vid]['reason']})")
            assert events[vid]["t_safe"] - t_fault < bound(500.0) + 1.0 and events[vid]["landed"]
        report = json.loads((out / "report.json").read_text())
        assert report["status"].startswith("aborted") and victim.split("-")[0] in report["status"]


def test_killed_recorder_leaves_a_readable_log_and_rigs_land(tmp_path):
    """SIGKILL on `fleet run` (supervisor, router and recorder in one process): the rigs lose their
    commands and land by their watchdog; the crash-safe chunks still give a report."""
    out = tmp_path / "out"
    proc = start_run(write_experiment(tmp_path), out)
    pids = {}
    try:
        pids = wait_running(out, ticks=100)
        t_fault = time.time()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        events = wait_safe(out, {"heli1", "heli2", "heli3"}, bound(500.0) + 10)
    finally:
        finish(proc, pids, timeout=1)
    assert set(events) == {"heli1", "heli2", "heli3"}
    for event in events.values():
        print(f"MEASURED recorder killed: {event['vehicle']} safe after {event['t_safe'] - t_fault:.2f} s")
        # its own supervisor lands it: the watchdog, or the envelope first when the input it holds drives it out
        # (or, told by the supervisor's vanished liveliness token, at once)
        assert event["reason"].startswith(("watchdog", "envelope", "emergency stop: the supervisor left")) \
            and event["t_safe"] - t_fault < bound(500.0)
    rebuilt = subprocess.run([sys.executable, "-m", "fleet.cli", "report", str(out)], capture_output=True, text=True,
                             timeout=120)
    assert rebuilt.returncode == 0, rebuilt.stderr
    assert "incomplete" in rebuilt.stdout
    report = json.loads((out / "report.json").read_text())
    assert report["status"] == "incomplete" and report["duration"] > 0.1
    assert all(np.isfinite(e) for e in report["errors"]["elevation"])


def test_garbage_stale_and_duplicate_samples_are_dropped_and_counted(tmp_path):
    """Malformed, truncated, oversized, wrong-version and stale samples on the command, control and
    measurement keys of a live lockstep run change nothing: the report equals the simulation's."""
    import random
    import struct

    from fleet import wire
    from fleet.bus.session import free_tcp_port, open_client, tcp_endpoint
    from fleet.experiment import load_experiment
    from fleet.pipeline import prepare, run_strategy

    endpoint = tcp_endpoint(free_tcp_port())
    path = write_experiment(tmp_path, mode="lockstep", duration=1.0, rate=500.0, connect=[endpoint])
    fleet = yaml.safe_load(path.read_text())["name"]
    router = hand_started(["router", "--listen", endpoint], tmp_path / "router.log")
    out = tmp_path / "out"
    pids = {"router": router.pid}
    proc = None
    rng = random.Random(7)
    good = wire.encode(wire.Message(wire.Kind.CMD, np.zeros(6), vehicle=0, seq=1, tick=0))
    bad_version = good[:4] + bytes([wire.VERSION + 1]) + good[5:]
    samples = [good[: rng.randrange(len(good))] for _ in range(20)]  # truncated
    samples += [bytes(rng.randrange(256) for _ in range(rng.randrange(1, 200))) for _ in range(40)]  # noise
    samples += [bad_version, good + b"\0" * 8, b"\0" * (wire.MAX_MESSAGE + 8), struct.pack("<d", float("nan"))]
    stale = [wire.encode(wire.Message(wire.Kind.CMD, np.full(6, 9.0), vehicle=0, seq=s, tick=0)) for s in range(5)]
    try:
        with open_client([endpoint], timeout=30) as session:
            proc = start_run(path, out)
            pids.update(wait_running(out, ticks=3))
            deadline = time.monotonic() + 20
            sent = 0
            while proc.poll() is None and time.monotonic() < deadline and sent < 4000:
                for key in ("heli1/cmd", "heli2/state", "heli3/z", "heli2/cmd"):
                    session.put(f"helilab/{fleet}/{key}", samples[sent % len(samples)])
                session.put(f"helilab/{fleet}/control", samples[(sent * 7) % len(samples)])
                session.put(f"helilab/{fleet}/heli1/cmd", stale[sent % len(stale)])  # stale: tick 0, replayed
                sent += 1
                time.sleep(0.002)
        assert finish(proc, {}, timeout=120) == 0, (out.parent / "out-run.log").read_text()
    finally:
        if proc is not None:
            finish(proc, pids, timeout=1)
        kill_pid(router.pid)
    bus_report = json.loads((out / "report.json").read_text())
    exp = load_experiment(out / "experiment.yaml")
    _, sim_report = run_strategy(exp, prepare(exp), "serial", progress=False)
    for output in sim_report["errors"]:
        np.testing.assert_allclose(bus_report["errors"][output], sim_report["errors"][output], rtol=1e-9, atol=0)
    messages = " ".join(bus_report.get("bus_messages", []))
    assert "rig heli1: dropped samples" in messages and "stale" in messages


def test_two_rigs_claiming_one_id_are_refused(tmp_path):
    from fleet.bus.session import free_tcp_port, tcp_endpoint

    endpoint = tcp_endpoint(free_tcp_port())
    path = write_experiment(tmp_path, mode="lockstep", duration=0.2, connect=[endpoint], remote_rigs=["heli1"],
                            rig_timeout=15)
    doc = yaml.safe_load(path.read_text())
    params = tmp_path / "heli1.yaml"
    from fleet.experiment import load_experiment

    exp = load_experiment(path)
    params.write_text(yaml.safe_dump({"vehicle": "tandem3dof", "params": exp.vehicles[0].params}))
    procs = [hand_started(["router", "--listen", endpoint], tmp_path / "router.log")]
    for k in range(2):
        procs.append(hand_started(["rig", "--vehicle", "tandem3dof", "--id", "heli1", "--params", str(params),
                                   "--fleet", doc["name"], "--connect", endpoint], tmp_path / f"rig{k}.log"))
    try:
        run = subprocess.run([sys.executable, "-m", "fleet.cli", "run", str(path), "--out", str(tmp_path / "out"),
                              "--quiet"], capture_output=True, text=True, timeout=180)
    finally:
        for p in procs:
            kill_pid(p.pid)
    assert run.returncode != 0
    assert "announced by more than one process: heli1" in run.stderr


def relayed_run(tmp_path: Path, mode: str, duration: float) -> tuple[Path, object, float]:
    """heli2's rig reaches the router through a relay adding 20 ms delay and 5 % loss."""
    import relay as relay_module

    from fleet.bus.session import free_tcp_port, tcp_endpoint
    from fleet.experiment import load_experiment

    port, relay_port = free_tcp_port(), free_tcp_port()
    endpoint = tcp_endpoint(port)
    path = write_experiment(tmp_path, mode=mode, duration=duration, connect=[endpoint], remote_rigs=["heli2"],
                            rig_timeout=30)
    exp = load_experiment(path)
    params = tmp_path / "heli2.yaml"
    params.write_text(yaml.safe_dump({"vehicle": "tandem3dof", "params": exp.vehicles[1].params}))
    router = hand_started(["router", "--listen", endpoint], tmp_path / "router.log")
    relay = relay_module.Relay(relay_port, port, delay=0.02, loss=0.05)
    rig = hand_started(["rig", "--vehicle", "tandem3dof", "--id", "heli2", "--params", str(params), "--fleet",
                        exp.name, "--connect", tcp_endpoint(relay_port), "--once",
                        "--rig-config", str(rig_config(tmp_path))], tmp_path / "rig.log")
    out = tmp_path / "out"
    t0 = time.time()
    try:
        run = subprocess.run([sys.executable, "-m", "fleet.cli", "run", str(path), "--out", str(out), "--quiet"],
                             capture_output=True, text=True, timeout=300)
        try:  # a rig in its safe state finishes its descent, then exits (--once)
            rig.wait(timeout=bound(500.0) + 10)
        except subprocess.TimeoutExpired:
            pass
    finally:
        for p in (rig, router):
            kill_pid(p.pid)
        relay.close()
    return out, run, t0, relay


def test_delay_and_loss_on_a_link_in_lockstep_change_nothing_but_time(tmp_path):
    from fleet.experiment import load_experiment
    from fleet.pipeline import prepare, run_strategy

    out, run, _, relay = relayed_run(tmp_path, "lockstep", 0.3)
    assert run.returncode == 0, run.stderr
    assert relay.chunks > 100 and relay.retransmitted > 0
    bus_report = json.loads((out / "report.json").read_text())
    exp = load_experiment(out / "experiment.yaml")
    _, sim_report = run_strategy(exp, prepare(exp), "serial", progress=False)
    for output in sim_report["errors"]:
        np.testing.assert_allclose(bus_report["errors"][output], sim_report["errors"][output], rtol=1e-9, atol=0)


def test_delay_and_loss_on_a_link_in_realtime_land_the_rig(tmp_path):
    """At 500 Hz a 40 ms round trip misses every deadline: heli2's watchdog lands it, the run aborts."""
    out, run, t0, _ = relayed_run(tmp_path, "realtime", 6.0)
    assert run.returncode != 0
    events = safe_events(out, [tmp_path / "rig.log"])["heli2"]
    print(f"MEASURED 20 ms + 5 % loss link: heli2 safe after {events['t_safe'] - events['t_trigger']:.2f} s "
          f"from its watchdog trip at tick {events['tick']}")
    assert events["reason"].startswith("watchdog") and events["landed"]
    report = json.loads((out / "report.json").read_text())
    # heli2's commands, and heli3's (its agent needs heli2's outputs), come too late: watchdogs trip
    assert report["status"].startswith("aborted") and "watchdog" in report["status"]
    others = safe_events(out)
    assert {"heli1", "heli3"} <= set(others)


def test_router_restart_lands_the_rigs_and_they_rejoin(tmp_path):
    """The lab router dies mid-run: every rig lands by its own supervisor, without the network (its
    watchdog, or its envelope first when the input it holds drives it out during the step's
    transient); after the router comes back the hand-started rigs rejoin the bus and fly the next run."""
    from fleet.bus.session import free_tcp_port, tcp_endpoint
    from fleet.experiment import load_experiment

    endpoint = tcp_endpoint(free_tcp_port())
    ids = ["heli1", "heli2", "heli3"]
    path = write_experiment(tmp_path, duration=8.0, connect=[endpoint], remote_rigs=ids, rig_timeout=40)
    exp = load_experiment(path)
    router = hand_started(["router", "--listen", endpoint], tmp_path / "router1.log")
    rigs = []
    for i, vid in enumerate(ids):
        params = tmp_path / f"{vid}.yaml"
        params.write_text(yaml.safe_dump({"vehicle": "tandem3dof", "params": exp.vehicles[i].params}))
        rigs.append(hand_started(["rig", "--vehicle", "tandem3dof", "--id", vid, "--params", str(params),
                                  "--fleet", exp.name, "--connect", endpoint, "--rig-config", str(rig_config(tmp_path))],
                                 tmp_path / f"{vid}-rig.log"))
    out = tmp_path / "out"
    proc = start_run(path, out)
    pids = {}
    try:
        pids = wait_running(out, ticks=60)
        t_fault = time.time()
        os.kill(router.pid, signal.SIGKILL)
        router.wait(timeout=10)
        events = wait_safe(out, set(ids), bound(500.0) + 10, [tmp_path / f"{vid}-rig.log" for vid in ids])
        assert set(events) == set(ids)
        for event in events.values():
            print(f"MEASURED router killed: {event['vehicle']} safe after {event['t_safe'] - t_fault:.2f} s")
            assert event["reason"].startswith(("watchdog", "envelope", "emergency stop: the supervisor left")), event
            assert event["t_safe"] - t_fault < bound(500.0)
        finish(proc, {}, timeout=60)
        router = hand_started(["router", "--listen", endpoint], tmp_path / "router2.log")
        again = subprocess.run([sys.executable, "-m", "fleet.cli", "run", str(path), "--out", str(tmp_path / "again"),
                                "--quiet", "--mode", "lockstep"], capture_output=True, text=True, timeout=300)
        assert again.returncode == 0, again.stderr
        assert json.loads((tmp_path / "again" / "report.json").read_text())["status"] == "completed"
    finally:
        finish(proc, pids, timeout=1)
        for p in (*rigs, router):
            kill_pid(p.pid)


@pytest.mark.parametrize("signame, mode", [("SIGINT", "realtime"), ("SIGTERM", "lockstep")])
def test_a_signal_to_fleet_run_aborts_and_lands_every_rig(tmp_path, signame, mode):
    """SIGINT/SIGTERM to `fleet run` alone: it publishes ABORT, every rig flies its descent (the
    supervisor waits for it before ending the processes by PID), the report says where the run
    was interrupted, and the command ends with exit code 130 and one line, no traceback."""
    out = tmp_path / "out"
    proc = start_run(write_experiment(tmp_path, mode=mode), out)
    pids = {}
    try:
        pids = wait_running(out, ticks=60)
        t_fault = time.time()
        os.kill(proc.pid, getattr(signal, signame))
        code = proc.wait(timeout=bound(500.0) + 60)
    finally:
        finish(proc, pids, timeout=1)
    console = (out.parent / "out-run.log").read_text()
    assert code == 130, console
    lines = console.strip().splitlines()  # what it is still doing, then the one error line
    assert "Traceback" not in console and len(lines) == 2, console
    assert lines[0].startswith("fleet run: interrupted: writing report.json, log.npz") and "interrupted at t = " in lines[1]
    report = json.loads((out / "report.json").read_text())
    assert report["status"].startswith("interrupted at t = "), report["status"]
    events = safe_events(out)
    assert set(events) == {"heli1", "heli2", "heli3"}, events
    for vid, event in events.items():
        print(f"MEASURED {signame} to fleet run ({mode}): {vid} safe after {event['t_safe'] - t_fault:.2f} s")
        assert event["reason"].startswith("emergency stop") and event["landed"], event
        assert event["t_safe"] - t_fault < bound(500.0)
    for name, pid in pids.items():  # every process of the run has ended
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    with np.load(out / "log.npz") as log:
        assert log["t"].size > 50 and np.all(np.isfinite(log["x"][:, :, :6]))


def test_an_exception_while_following_the_run_aborts_and_lands_every_rig(tmp_path, monkeypatch):
    """The supervisor fails while it follows a realtime run (here: an error raised from inside
    its follow loop once the run is going): ABORT goes out before anything else, every rig lands
    by emergency stop (not by a watchdog, not by flying the run out unsupervised)."""
    from fleet.bus.supervisor import Supervisor
    from fleet.bus.backend import bus_plan
    from fleet.experiment import load_experiment
    from fleet.pipeline import prepare, run_strategy

    real_follow = Supervisor.follow
    failed_at = []

    def failing_follow(self, recorder, ids, progress):
        deadline = time.monotonic() + 60
        while recorder.progress() < 100 and time.monotonic() < deadline:
            time.sleep(0.02)
        failed_at.append(time.time())
        raise RuntimeError("injected failure while following the run")

    monkeypatch.setattr(Supervisor, "follow", failing_follow)
    exp = load_experiment(write_experiment(tmp_path))
    out = tmp_path / "out"
    args = type("Args", (), {"mode": None, "connect": None, "lowlatency": None, "security": None,
                             "recorder_sync": None})()
    with pytest.raises(RuntimeError, match="injected"):
        run_strategy(exp, prepare(exp), "serial", progress=False, backend=BusBackend(bus_plan(exp, args), out / "bus"))
    assert real_follow is not Supervisor.follow and failed_at
    events = safe_events(out)
    assert set(events) == {"heli1", "heli2", "heli3"}, events
    for vid, event in events.items():
        print(f"MEASURED exception in the supervisor: {vid} safe after {event['t_safe'] - failed_at[0]:.2f} s")
        assert event["reason"].startswith("emergency stop") and event["landed"], event
        assert event["t_safe"] - failed_at[0] < bound(500.0)
