"""Direct peer links (``--direct``): two peers the router's gossip introduces link to each other and
exchange samples from the first one on; a direct controller host that cannot reach its rigs refuses
to arm, so a run whose controller would receive nothing never reports ``completed``.

Real zenoh sessions and ``fleet`` processes on loopback; every wait bounded, every process ended by
its PID. (Zenoh's default, both peers dialling each other at once, broke the lowlatency link in about
one start in three: benchmarks/bench_bus_direct.py measures it.)
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import yaml
from procs import fleet_process, stop
from waits import wait_router
from test_bus_hosts import IDS, lockstep_equals_simulation, params_file
from test_bus_run import short_experiment

from fleet import wire
from fleet.bus.backend import BusBackend
from fleet.truth import TruthTable
from fleet.bus.session import GOSSIP, free_tcp_port, open_session, tcp_endpoint
from fleet.bus.supervisor import BusPlan, BusRunError
from fleet.pipeline import prepare, run_strategy

pytestmark = pytest.mark.bus

#: one side of the exchange: ``echo`` answers every sample; ``rig`` sends SAMPLES samples, one at a
#: time, each waiting (at most 2 s) for its answer, and prints "linked <0|1> answered <n> first <k>"
PEER = textwrap.dedent("""
    import sys, threading, time
    from fleet.bus.session import open_peer
    role, endpoint, samples = sys.argv[1], sys.argv[2], int(sys.argv[3])
    with open_peer([endpoint], lowlatency=True) as session:
        if role == "echo":
            pub = session.declare_publisher("direct/cmd")
            with session.declare_subscriber("direct/state", lambda s: pub.put(s.payload)):
                print("ready", flush=True)
                sys.stdin.read()  # until the test closes our stdin
            sys.exit(0)
        got = threading.Semaphore(0)
        pub = session.declare_publisher("direct/state")
        sub = session.declare_subscriber("direct/cmd", lambda s: got.release())
        deadline = time.monotonic() + 5.0
        while not session.info.peers_zid() and time.monotonic() < deadline:
            time.sleep(0.01)
        linked = int(bool(session.info.peers_zid()))
        while not pub.matching_status.matching and time.monotonic() < deadline:  # the echo's subscriber is known
            time.sleep(0.01)
        answered, first = 0, -1
        for k in range(samples):
            pub.put(k.to_bytes(4, "little"))
            if got.acquire(timeout=2.0):
                answered += 1
                first = k if first < 0 else first
            elif answered == 0 and k >= 2:
                break  # nothing comes back: no need to wait 2 s per sample
        print(f"linked {linked} answered {answered} first {first}", flush=True)
""")
STARTS = 6
SAMPLES = 100
#: a member of a mesh of direct peers: prints how many of the others it is linked to after 5 s at most
MEMBER = textwrap.dedent("""
    import sys, time
    from fleet.bus.session import open_peer
    endpoint, others = sys.argv[1], int(sys.argv[2])
    with open_peer([endpoint], lowlatency=True) as session:
        deadline = time.monotonic() + 5.0
        while len(session.info.peers_zid()) < others and time.monotonic() < deadline:
            time.sleep(0.01)
        # a link broken by a second one (both ends dialling) goes within milliseconds and leaves no message
        # to wait for: a bounded look once every link is up is the only check there is
        time.sleep(0.5)
        print(len(session.info.peers_zid()), flush=True)
        sys.stdin.read()  # stay in the mesh until the test closes our stdin
""")
MESH = 4  # six links per start: the old race (both ends dialling) broke some link in 3 of 4 tries of 3 starts
MESH_STARTS = 5


def exchange(endpoint: str, env: dict) -> str:
    """One echo and one rig process, both direct peers of the router at ``endpoint``; the rig's line."""
    echo = subprocess.Popen([sys.executable, "-c", PEER, "echo", endpoint, "0"], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert echo.stdout.readline().strip() == "ready", "the echo peer did not start"
        rig = subprocess.run([sys.executable, "-c", PEER, "rig", endpoint, str(SAMPLES)], capture_output=True,
                             text=True, timeout=60, env=env, check=False)
        assert rig.returncode == 0, rig.stderr[-2000:]
        return rig.stdout.strip()
    finally:
        if echo.poll() is None:
            echo.stdin.close()
            try:
                echo.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.kill(echo.pid, signal.SIGKILL)
                echo.wait()


def peer_env() -> dict[str, str]:
    """The environment of a peer process: this checkout's fleet first on its path."""
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).resolve().parents[1]),
                                                         os.environ.get("PYTHONPATH", "")])}


@pytest.mark.zenoh
def test_two_direct_peers_link_and_exchange_every_sample_from_the_first_on():
    """Router with gossip (as ``fleet run`` hosts it) and two ``open_peer`` processes, started
    :data:`STARTS` times: every time they link, and every sample is answered, from the first on."""
    env = peer_env()
    lines = []
    for _ in range(STARTS):
        endpoint = tcp_endpoint(free_tcp_port())
        with open_session(listen=[endpoint], mode="router", lowlatency=True, extra=GOSSIP):
            lines.append(exchange(endpoint, env))
    assert lines == [f"linked 1 answered {SAMPLES} first 0"] * STARTS, lines


@pytest.mark.zenoh
def test_every_pair_of_a_mesh_of_direct_peers_links():
    """:data:`MESH` direct peer processes join a router with gossip at once, :data:`MESH_STARTS` times: each one
    ends up linked to every other (a link that never comes up carries nothing at all)."""
    env = peer_env()
    counts = []
    for _ in range(MESH_STARTS):
        endpoint = tcp_endpoint(free_tcp_port())
        with open_session(listen=[endpoint], mode="router", lowlatency=True, extra=GOSSIP):
            members = [subprocess.Popen([sys.executable, "-c", MEMBER, endpoint, str(MESH - 1)], stdin=subprocess.PIPE,
                                        stdout=subprocess.PIPE, text=True, env=env) for _ in range(MESH)]
            try:
                counts.append([m.stdout.readline().strip() for m in members])
            finally:
                for m in members:
                    m.stdin.close()
                for m in members:
                    try:
                        m.wait(timeout=10)
                    except subprocess.TimeoutExpired:
                        os.kill(m.pid, signal.SIGKILL)
                        m.wait()
    assert counts == [[str(MESH - 1)] * MESH] * MESH_STARTS, counts


def hosts(tmp_path: Path, exp, endpoint: str, rig_config: Path | None = None) -> list[subprocess.Popen]:
    """A rig host of every vehicle and a controller host of all, both started by hand with --direct."""
    p = [a for vid in IDS for a in ("--params", str(params_file(tmp_path, exp, vid)))]
    ids = [a for vid in IDS for a in ("--id", vid)]
    extra = ["--rig-config", str(rig_config)] if rig_config else []
    common = ["--fleet", exp.name, "--connect", endpoint, "--direct", "--once"]
    return [fleet_process("rig", *ids, "--vehicle", "tandem3dof", *p, *extra, *common, log=tmp_path / "host-rig.log"),
            fleet_process("agent", "--all", *common, log=tmp_path / "host-agent.log")]


def test_direct_hosts_fly_a_lockstep_run_equal_to_the_simulation(tmp_path):
    """Rig host and controller host as direct peers of a router with gossip: states and commands
    only flow over their own link (a router does not forward between peers), and the lockstep run
    equals the simulation."""
    endpoint = tcp_endpoint(free_tcp_port())
    exp = short_experiment(tmp_path, duration=0.3, remote_rigs=IDS, remote_agents=IDS, connect=[endpoint])
    with open_session(listen=[endpoint], mode="router", lowlatency=True, extra=GOSSIP):
        procs = hosts(tmp_path, exp, endpoint)
        try:
            lockstep_equals_simulation(tmp_path, exp, endpoint)
        finally:
            for proc in reversed(procs):
                stop(proc)


def test_a_direct_controller_host_that_cannot_reach_its_rigs_refuses_and_the_run_does_not_complete(tmp_path):
    """Direct hosts on ``fleet router`` (no gossip: the peers are never introduced, and the router
    does not forward between peers, so no state would reach the controller). Realtime, with the
    rigs' watchdog relaxed so that nothing else ends the run: before the fix the controller armed,
    received nothing, and the run reported ``completed``; now the controller host refuses to arm."""
    endpoint = tcp_endpoint(free_tcp_port())
    exp = short_experiment(tmp_path, duration=1.0, rate=200.0, remote_rigs=IDS, remote_agents=IDS,
                           connect=[endpoint])
    relaxed = tmp_path / "rig-config.yaml"
    relaxed.write_text(yaml.safe_dump({"safety": {"watchdog_time": 30.0, "startup_grace": 30.0}}))
    router = fleet_process("router", "--listen", endpoint, log=tmp_path / "router.log")
    procs = [router]
    try:
        wait_router(endpoint)
        procs += hosts(tmp_path, exp, endpoint, relaxed)
        plan = BusPlan(mode="realtime", connect=[endpoint], remote_rigs=IDS, remote_agents=IDS, rig_timeout=60.0)
        with pytest.raises(BusRunError) as err:
            _, report = run_strategy(exp, prepare(exp), "serial", progress=False,
                                     backend=BusBackend(plan, tmp_path / "bus"))
            pytest.fail(f"the run ended {report['status']!r} although the controller reached no rig")
        assert "refused to arm" in str(err.value) and "direct peer link" in str(err.value), str(err.value)
        assert all(vid in str(err.value) for vid in IDS), str(err.value)
    finally:
        for proc in reversed(procs):
            stop(proc)


def test_the_recorder_names_a_vehicle_that_no_command_reached_in_any_tick():
    """What makes the supervisor report such a run aborted rather than completed: latency -1 (no
    command within two periods) in every recorded tick of that vehicle."""
    exp = short_experiment(Path("."), duration=0.05, rate=100.0)
    table = TruthTable(exp, [np.zeros(6)] * exp.N)
    n, m, p = 6, 2, exp.vehicles[0].vtype.p
    for i in range(exp.N):
        rows = np.zeros((exp.run.ticks, n + m + 2 * p + 3))
        rows[:, -3] = -1.0 if i == 1 else 2e-4  # heli2: never a command in time
        if i == 2:
            rows[3, -3] = -1.0  # heli3: one late command is a miss, not a vehicle out of control
        assert table.ingest(wire.Message(wire.Kind.STATE, rows.ravel(), vehicle=i, tick=0))
    assert table.uncommanded() == [1]
