"""The mixed deployment of tests/test_bus_hosts.py with every host in a network namespace of its own.

A rig host of heli1 and heli2 (`fleet rig --id heli1 --id heli2`), heli3's rig started by hand on
its own (`fleet rig --id heli3`), one controller host (`fleet agent --all`), and a lab namespace
with `fleet router` and `fleet run --backend bus`; the four namespaces are joined by veth pairs to
a bridge in a fifth, with addresses 10.213.0.k/24 that exist only inside them (tests/netns.py).
Once on an open bus, once secured (mutual TLS with a router certificate for 10.213.0.1, an ACL
naming which identity speaks for which vehicle), as a lab would deploy it.
Real processes started with `ip netns exec` (which execs: each Popen PID is the process's own and
ends it), every wait bounded, every namespace deleted in the fixture's teardown. Skipped, with the
reason, where namespaces cannot be made (no `ip`, not root, `ip netns add` or veth refused).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import netns
import numpy as np
import pytest
import yaml
from certs import make_pki
from procs import safe_events, stop
from waits import wait_until
from test_bus_hosts import params_file
from test_bus_run import relative_difference, short_experiment

from fleet.output import resolved_document
from fleet.pipeline import prepare, run_strategy

pytestmark = pytest.mark.bus

IDS = ["heli1", "heli2", "heli3"]
HOSTS = ["lab", "righost", "rig3", "ctrl"]  # lab: router and supervisor; ctrl: the controller host
PORT = 7447  # the lab namespace's own port space: no other test or router can hold it


@pytest.fixture
def lab():
    """A :class:`netns.Lab` of :data:`HOSTS`, removed afterwards (then checked to be gone)."""
    reason = netns.available()
    if reason:
        pytest.skip(f"network namespaces unavailable: {reason}")
    lab = netns.Lab(HOSTS)
    try:
        lab.__enter__()  # removes what it made if a step fails
    except subprocess.CalledProcessError as exc:
        pytest.skip(f"network namespaces unavailable: '{' '.join(exc.cmd)}' failed: {exc.stderr.decode().strip()}")
    except subprocess.TimeoutExpired as exc:
        pytest.skip(f"network namespaces unavailable: '{' '.join(exc.cmd)}' did not finish in {exc.timeout:g} s")
    try:
        yield lab
    finally:
        lab.__exit__()
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, timeout=10, check=False).stdout
    assert not {line.split()[0] for line in listed.splitlines() if line.strip()} & set(lab.names())


def start(lab: netns.Lab, host: str, args: list[str], log: Path) -> subprocess.Popen:
    """``fleet ARGS`` in ``host``'s namespace, output into ``log``."""
    with open(log, "w") as out:
        return subprocess.Popen(lab.command(host, [sys.executable, "-m", "fleet.cli", *args]), stdout=out,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)


def wait_exec(proc: subprocess.Popen, timeout: float = 10.0) -> None:
    """Until ``ip netns exec`` has exec'd Python in process ``proc.pid`` (bounded)."""
    python = os.path.realpath(sys.executable)

    def started() -> bool:
        assert proc.poll() is None, f"{proc.args} exited with {proc.returncode} before it started Python"
        return os.path.realpath(f"/proc/{proc.pid}/exe") == python
    wait_until(started, timeout, f"{proc.args} starting Python", 0.02)


def wait_line(log: Path, text: str, proc: subprocess.Popen, timeout: float) -> None:
    """Until ``log`` holds ``text``; fails at once if ``proc`` exits first, either way with the log."""
    def written() -> bool:
        assert proc.poll() is None, f"{proc.args} exited with {proc.returncode}: {log.read_text()}"
        return text in log.read_text()
    wait_until(written, timeout, f"{text!r} in {log}", 0.1, log.read_text)


def wait_safe_in(logs: dict[str, Path], timeout: float) -> dict[str, dict[str, dict]]:
    """The ``safe_state`` events of each rig process's log, polled until every vehicle of
    :data:`IDS` landed in one of them; AssertionError naming what each log held after ``timeout`` s."""
    def events() -> dict[str, dict[str, dict]]:
        return {name: safe_events(Path(), [log]) for name, log in logs.items()}
    wait_until(lambda: set(IDS) <= {vid for found in events().values() for vid in found}, timeout,
               f"a safe_state event of each of {IDS}", 0.2,
               lambda: f"safe: { {name: sorted(found) for name, found in events().items()} }")
    return events()


def fleet_rigs(lab: netns.Lab, host: str, endpoint: str, fleet: str, security: list[str]) -> subprocess.CompletedProcess:
    """``fleet rigs --json`` from ``host``'s namespace (bounded)."""
    return subprocess.run(lab.command(host, [sys.executable, "-m", "fleet.cli", "rigs", "--connect", endpoint, "--fleet",
                                             fleet, "--timeout", "2", "--json", *security]),
                          capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL, check=False)


def host_addresses() -> str:
    """The IPv4 addresses of the host's own network namespace (``ip -o -4 addr``, read only)."""
    return subprocess.run(["ip", "-o", "-4", "addr", "show"], capture_output=True, text=True, timeout=10, check=False).stdout


def security_files(tmp_path: Path, lab: netns.Lab) -> dict[str, list[str]]:
    """A secured lab: mutual TLS (the router certificate names the lab namespace's address, not
    127.0.0.1) and an ACL under which the rig host alone speaks for heli1 and heli2, the single rig
    alone for heli3, and only 'controller' (the supervisor and the controller host) commands them.
    Returns the ``--security FILE`` arguments of each process by its name in the test."""
    make_pki(tmp_path / "certs", clients=("controller", "righost", "rig3"), router_ips=(lab.addr["lab"],))
    tls = {"ca": "certs/ca.pem", "mutual": True}
    docs = {"router": {"tls": {**tls, "cert": "certs/router.pem", "key": "certs/router.key"},
                       "acl": {"controllers": ["controller"], "fleets": ["*"],
                               "rigs": {"heli1": ["righost"], "heli2": ["righost"], "heli3": ["rig3"]}}}}
    for name in ("controller", "righost", "rig3"):
        docs[name] = {"tls": {**tls, "cert": f"certs/{name}.pem", "key": f"certs/{name}.key"}}
    files = {}
    for name, doc in docs.items():
        files[name] = tmp_path / f"{name}-security.yaml"
        files[name].write_text(yaml.safe_dump(doc))
    return {process: ["--security", str(files[name])] for process, name in
            (("router", "router"), ("host-rig", "righost"), ("heli3-rig", "rig3"), ("host-agent", "controller"),
             ("run", "controller"))}


@pytest.mark.parametrize("secured", [False, True], ids=["open", "mutual-tls-acl"])
def test_mixed_deployment_across_network_namespaces(tmp_path, lab, secured):
    """The lockstep run through `fleet router` at the lab namespace's 10.213.0.1 completes and equals
    the simulation bit for bit; both hand-started rig processes flew their vehicles and landed them;
    the router's links come from the other namespaces' addresses, which the host does not have.
    Secured: the same over mutual TLS with the ACL of :func:`security_files`."""
    endpoint = f"tcp/{lab.addr['lab']}:{PORT}"  # tls/... when the security file turns TLS on
    sec = security_files(tmp_path, lab) if secured else {}
    exp = short_experiment(tmp_path, duration=0.3)
    doc = resolved_document(exp)
    doc["backend"] = {"type": "bus", "mode": "lockstep", "connect": [endpoint], "remote_rigs": IDS,
                      "remote_agents": IDS, "rig_timeout": 60}
    if secured:
        doc["backend"]["security"] = sec["run"][1]
    path = tmp_path / "mixed.yaml"
    path.write_text(yaml.safe_dump(doc))
    p = {vid: str(params_file(tmp_path, exp, vid)) for vid in IDS}
    out, logs = tmp_path / "out", {name: tmp_path / f"{name}.log" for name in ("host-rig", "heli3-rig")}
    where = {"router": "lab", "host-rig": "righost", "heli3-rig": "rig3", "host-agent": "ctrl", "run": "lab"}
    procs: dict[str, subprocess.Popen] = {}
    try:
        procs["router"] = start(lab, "lab", ["router", "--listen", endpoint, *sec.get("router", [])], tmp_path / "router.log")
        wait_line(tmp_path / "router.log", "fleet router: listening on", procs["router"], 60)
        procs["host-rig"] = start(lab, "righost", ["rig", "--id", "heli1", "--id", "heli2", "--vehicle", "tandem3dof",
                                                   "--params", p["heli1"], "--params", p["heli2"], "--fleet", exp.name,
                                                   "--connect", endpoint, *sec.get("host-rig", [])],
                                   logs["host-rig"])
        procs["heli3-rig"] = start(lab, "rig3", ["rig", "--id", "heli3", "--vehicle", "tandem3dof", "--params",
                                                 p["heli3"], "--fleet", exp.name, "--connect", endpoint,
                                                 *sec.get("heli3-rig", [])],
                                   logs["heli3-rig"])
        procs["host-agent"] = start(lab, "ctrl", ["agent", "--all", "--fleet", exp.name, "--connect", endpoint,
                                              *sec.get("host-agent", [])],
                                    tmp_path / "host-agent.log")
        procs["run"] = start(lab, "lab", ["run", str(path), "--backend", "bus", "--strategy", "serial", "--out",
                                          str(out), "--quiet"], tmp_path / "run.log")
        for name, proc in procs.items():  # the PID each one is ended by is the fleet process's, in its namespace
            wait_exec(proc)
            assert netns.namespace_inode(proc.pid) == lab.inode(where[name]), name
        assert procs["run"].wait(timeout=120) == 0, (tmp_path / "run.log").read_text()
        assert all(procs[name].poll() is None for name in ("router", "host-rig", "heli3-rig", "host-agent"))
        peers = netns.established_peers(procs["router"].pid, PORT)  # the hand-started hosts stay joined
        events = wait_safe_in(logs, 30)
        listed = fleet_rigs(lab, "ctrl", endpoint, exp.name, sec.get("host-agent", []))
        bare = fleet_rigs(lab, "ctrl", endpoint, exp.name, []) if secured else None
        print(f"router links in {lab.ns['lab']} come from {sorted(peers)}")
    finally:
        for proc in reversed(procs.values()):
            stop(proc)

    assert {lab.addr[h] for h in ("righost", "rig3", "ctrl")} <= peers, peers
    assert listed.returncode == 0, listed.stderr
    assert sorted(r["id"] for r in json.loads(listed.stdout)) == IDS  # every rig's metadata, across namespaces
    if secured:  # the router speaks TLS only: a session without the lab's certificate is not let in
        assert f"listening on tls/{lab.addr['lab']}:{PORT}" in (tmp_path / "router.log").read_text()
        assert bare.returncode == 2 and "fleet rigs: error: no zenoh router let this client in" in bare.stderr \
            and "Traceback" not in bare.stderr, bare.stderr  # one line saying why, not zenoh's own text
    assert netns.namespace_inode(os.getpid()) not in {lab.inode(h) for h in HOSTS}
    assert "10.213.0." not in host_addresses()

    report = json.loads((out / "report.json").read_text())
    assert report["status"] == "completed", report["message"]
    assert [v["id"] for v in report["vehicles"]] == IDS
    sim_log, sim_report = run_strategy(exp, prepare(exp), "serial", progress=False)
    assert relative_difference(sim_report, report) <= 1e-9
    truth = np.load(out / "log.npz")
    np.testing.assert_array_equal(truth["x"], sim_log.x)  # every vehicle's true state at every tick
    np.testing.assert_array_equal(truth["u"], sim_log.u)

    ticks = round(exp.run.duration * exp.run.control_rate)
    assert set(events["host-rig"]) == {"heli1", "heli2"} and set(events["heli3-rig"]) == {"heli3"}, events
    for event in (*events["host-rig"].values(), *events["heli3-rig"].values()):
        assert event["reason"] == "run completed" and event["tick"] == ticks and event["landed"], event
