"""Multi-process bus runs on loopback: real Zenoh sessions, real rig and agent processes.

Every process a test starts is ended by its PID; every wait is bounded.
"""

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

from procs import fleet_process, stop
from waits import wait_router, wait_until

from fleet.bus.backend import BusBackend
from fleet.bus.session import free_tcp_port, tcp_endpoint
from fleet.bus.supervisor import BusPlan, BusRunError
from fleet.experiment import resolve_experiment
from fleet.output import resolved_document
from fleet.pipeline import prepare, run_strategy


pytestmark = pytest.mark.bus

ROOT = Path(__file__).resolve().parents[1]
BASE = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())


def short_experiment(tmp_path: Path, duration: float = 0.6, rate: float = 1000.0, **backend):
    doc = copy.deepcopy(BASE)
    doc["name"] = f"bus-{os.getpid()}-{int(time.monotonic() * 1e3) % 100000}"
    doc["reference"] = {"elevation": [{"step": {"time": 0.05, "magnitude": 10.0}}],
                        "travel": [{"step": {"time": 0.1, "magnitude": 5.0}}]}
    doc["plant"] = {"model": "nonlinear", "noise": {"elevation": 0.02, "travel_rate": 0.05}, "seed": 11,
                    "encoder_counts": 4096, "delay": 0.003}
    doc["run"] = {"duration": duration, "control_rate": rate, "integration_step": 0.0005}
    if backend:
        doc["backend"] = {"type": "bus", **backend}
    return resolve_experiment(doc, tmp_path / "bus.yaml")


def relative_difference(a: dict, b: dict) -> float:
    worst = 0.0
    for output in a["errors"]:
        for x, y in zip(a["errors"][output], b["errors"][output]):
            worst = max(worst, abs(x - y) / max(abs(x), abs(y), 1e-300))
    return worst


@pytest.mark.parametrize("layout", ["hosts", "per-vehicle"])
@pytest.mark.parametrize("strategy", ["serial", "decentralized", "centralized"])
def test_lockstep_bus_run_equals_the_simulation(tmp_path, strategy, layout):
    exp = short_experiment(tmp_path)
    prep = prepare(exp)
    sim_log, sim_report = run_strategy(exp, prep, strategy, progress=False)
    plan = BusPlan(mode="lockstep", layout=layout)
    bus_log, bus_report = run_strategy(exp, prep, strategy, progress=False, backend=BusBackend(plan, tmp_path / "bus"))
    started = json.loads((tmp_path / "bus" / "pids.json").read_text())
    assert set(started) == ({"host-rig", "host-agent"} if layout == "hosts" else
                            {f"heli{i}-{role}" for i in (1, 2, 3) for role in ("rig", "agent")})
    assert bus_report["status"] == "completed", bus_report["message"]
    assert relative_difference(sim_report, bus_report) <= 1e-9
    np.testing.assert_array_equal(sim_log.x, bus_log.x)
    np.testing.assert_array_equal(sim_log.u, bus_log.u)
    assert bus_report["timing"]["latency_us"]["p50"] > 0
    # the rig host sends one state bundle per tick, the controller host one command bundle (fleet.bus.bundles)
    assert bus_report["timing"]["bundles"] == ({"heli1": ["heli1", "heli2", "heli3"]} if layout == "hosts" else {})
    assert not bus_log.meta["bus_drops"]


def test_realtime_run_at_500_hz_reports_latency(tmp_path):
    exp = short_experiment(tmp_path, duration=2.0, rate=500.0)
    prep = prepare(exp)
    # this test is about timing statistics, not the watchdog: a loaded CI machine may stall 0.25 s
    plan = BusPlan(mode="realtime", safety={"watchdog_time": 2.0})
    log, report = run_strategy(exp, prep, "serial", progress=False, backend=BusBackend(plan, tmp_path / "bus"))
    assert report["status"] == "completed", report["message"]
    timing = report["timing"]
    assert timing["mode"] == "realtime" and timing["samples"] > 0.5 * 3 * 1001
    assert 0 < timing["latency_us"]["p50"] < 2e6
    # a command that never came (within two periods) is counted as lost and as infinitely late:
    # statistics that fall on lost commands are unknown (None), the others finite
    lost_share = timing["lost"] / (3 * 1001)
    assert timing["lost"] <= timing["deadline_misses"] and timing["late"] <= timing["deadline_misses"]
    assert (timing["latency_us"]["max"] is None) == (timing["lost"] > 0)
    p99 = timing["latency_us"]["p99"]
    assert (p99 is None and lost_share > 0.009) or (0 < p99 < 2e6 and lost_share < 0.011)
    assert timing["jitter_us"]["p50"] >= 0 and 0 <= timing["miss_percent"] < 50
    # the loop flies like the simulation despite the wall clock (misses hold the previous input;
    # a host that stalls the rigs for tens of ms makes them fly open loop that long: 2 deg of 10)
    sim_log, _ = run_strategy(exp, prep, "serial", progress=False)
    assert np.max(np.abs(np.degrees(log.z - sim_log.z))) < 2.0


def test_rig_started_by_hand_joins_a_run_through_a_router(tmp_path):
    port = free_tcp_port()
    endpoint = tcp_endpoint(port)
    exp = short_experiment(tmp_path, duration=0.3, remote_rigs=["heli2"], connect=[endpoint])
    params = tmp_path / "heli2.yaml"
    params.write_text(yaml.safe_dump({"vehicle": "tandem3dof", "params": exp.vehicles[1].params}))
    router = fleet_process("router", "--listen", endpoint, log=tmp_path / "router.log")
    rig = None
    try:
        wait_router(endpoint)
        rig = fleet_process("rig", "--vehicle", "tandem3dof", "--id", "heli2", "--params", str(params),
                            "--fleet", exp.name, "--connect", endpoint, log=tmp_path / "rig.log")
        def listed() -> str:
            return subprocess.run([sys.executable, "-m", "fleet.cli", "rigs", "--connect", endpoint, "--json",
                                   "--timeout", "1"], capture_output=True, text=True, timeout=60).stdout
        rigs = json.loads(wait_until(lambda: exp.name in (out := listed()) and out, 20, "heli2 listed by fleet rigs",
                                     0.5, lambda: (tmp_path / "rig.log").read_text()))
        assert any(r["id"] == "heli2" and r["meta"]["type"] == "tandem3dof" for r in rigs)
        prep = prepare(exp)
        plan = BusPlan(mode="lockstep", connect=[endpoint], remote_rigs=["heli2"])
        _, bus_report = run_strategy(exp, prep, "centralized", progress=False, backend=BusBackend(plan, tmp_path / "bus"))
        _, sim_report = run_strategy(exp, prep, "centralized", progress=False)
        assert bus_report["status"] == "completed", bus_report["message"]
        assert relative_difference(sim_report, bus_report) <= 1e-9
        assert rig.poll() is None  # a hand-started rig serves further runs
    finally:
        if rig is not None:
            stop(rig)
        stop(router)


def test_missing_remote_rig_is_named(tmp_path):
    exp = short_experiment(tmp_path, duration=0.2)
    plan = BusPlan(mode="lockstep", remote_rigs=["heli3"], rig_timeout=3.0)
    with pytest.raises(BusRunError, match=r"missing heli3"):
        run_strategy(exp, prepare(exp), "serial", progress=False, backend=BusBackend(plan, tmp_path / "bus"))


def test_rig_refuses_an_experiment_with_other_parameters(tmp_path):
    port = free_tcp_port()
    endpoint = tcp_endpoint(port)
    exp = short_experiment(tmp_path, duration=0.2, remote_rigs=["heli1"], connect=[endpoint])
    params = tmp_path / "heli1.yaml"
    params.write_text(yaml.safe_dump({"vehicle": "tandem3dof", "params": {**exp.vehicles[0].params, "m_h": 1.6}}))
    router = fleet_process("router", "--listen", endpoint, log=tmp_path / "router.log")
    rig = fleet_process("rig", "--vehicle", "tandem3dof", "--id", "heli1", "--params", str(params),
                        "--fleet", exp.name, "--connect", endpoint, log=tmp_path / "rig.log")
    try:
        plan = BusPlan(mode="lockstep", connect=[endpoint], remote_rigs=["heli1"], rig_timeout=20.0)
        with pytest.raises(BusRunError, match=r"parameter m_h of heli1 is 1.44, this rig has 1.6"):
            run_strategy(exp, prepare(exp), "serial", progress=False, backend=BusBackend(plan, tmp_path / "bus"))
    finally:
        stop(rig)
        stop(router)


def test_router_rigs_and_agents_in_separate_network_namespaces(tmp_path):
    import netns

    reason = netns.available()
    if reason:
        pytest.skip(f"network namespaces unavailable: {reason}")
    exp = short_experiment(tmp_path, duration=0.3)
    ids = [v.id for v in exp.vehicles]
    with netns.Lab(["router", "rigs", "agents"]) as lab:
        endpoint = f"tcp/{lab.addr['router']}:7447"
        doc = resolved_document(exp)
        doc["backend"] = {"type": "bus", "mode": "lockstep", "connect": [endpoint], "remote_rigs": ids,
                          "remote_agents": ids, "rig_timeout": 60}
        path = tmp_path / "netns.yaml"
        path.write_text(yaml.safe_dump(doc))
        procs = []
        try:
            with open(tmp_path / "router.log", "w") as log:
                procs.append(subprocess.Popen(lab.command("router", [sys.executable, "-m", "fleet.cli", "router",
                                              "--listen", endpoint]), stdout=log, stderr=subprocess.STDOUT))
            for v in exp.vehicles:
                params = tmp_path / f"{v.id}.yaml"
                params.write_text(yaml.safe_dump({"vehicle": v.vtype.name, "params": v.params}))
                for role, host, extra in (("rig", "rigs", ["--vehicle", v.vtype.name, "--params", str(params)]),
                                          ("agent", "agents", [])):
                    with open(tmp_path / f"{v.id}-{role}.log", "w") as log:
                        procs.append(subprocess.Popen(lab.command(host, [
                            sys.executable, "-m", "fleet.cli", role, "--id", v.id, "--fleet", exp.name,
                            "--connect", endpoint, "--once", *extra]), stdout=log, stderr=subprocess.STDOUT))
            run = subprocess.run(lab.command("router", [sys.executable, "-m", "fleet.cli", "run", str(path),
                                 "--backend", "bus", "--strategy", "decentralized", "--out", str(tmp_path / "out"),
                                 "--quiet"]), capture_output=True, text=True, timeout=300)
            assert run.returncode == 0, run.stderr + run.stdout
        finally:
            for proc in procs:
                stop(proc)
    bus_report = json.loads((tmp_path / "out" / "report.json").read_text())
    _, sim_report = run_strategy(exp, prepare(exp), "decentralized", progress=False)
    assert relative_difference(sim_report, bus_report) <= 1e-9
