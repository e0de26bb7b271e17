"""Zenoh sessions on loopback: explicit configuration, wire messages over pub/sub, the router.

Every session listens/connects on 127.0.0.1 (or ::1) only, with multicast and gossip
scouting off; every child process is ended by its PID.
"""

from __future__ import annotations

import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest
import zenoh

from waits import wait_until

from fleet import wire
from fleet.bus.keys import vehicle_key
from fleet.bus.session import (BusConfigError, free_tcp_port, make_config, open_session, tcp_endpoint,
                               zenoh_message)


pytestmark = [pytest.mark.bus, pytest.mark.zenoh]

def read_line(proc: subprocess.Popen, timeout: float) -> str:
    """One line of the child's stdout, waiting at most ``timeout`` seconds."""
    ready, _, _ = select.select([proc.stdout], [], [], timeout)
    return proc.stdout.readline() if ready else ""


def end_process(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=5)


def listening_ports() -> set[int]:
    """TCP ports this process listens on (Linux /proc)."""
    inodes = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    ports = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if os.path.exists(table):
            with open(table) as f:
                for line in f.readlines()[1:]:
                    fields = line.split()
                    if fields[3] == "0A" and fields[9] in inodes:  # 0A: LISTEN
                        ports.add(int(fields[1].rsplit(":", 1)[1], 16))
    return ports


@pytest.fixture
def listener() -> Iterator[tuple[zenoh.Session, str]]:
    endpoint = tcp_endpoint(free_tcp_port())
    session = open_session(listen=[endpoint])
    try:
        yield session, endpoint
    finally:
        session.close()


def test_config_is_explicit_and_loopback():
    config = make_config(connect=["tcp/127.0.0.1:7447"])
    assert config.get_json("mode") == '"peer"'
    assert config.get_json("listen/endpoints") == "[]"  # not zenoh's peer default tcp/[::]:0
    assert config.get_json("connect/endpoints") == '["tcp/127.0.0.1:7447"]'
    assert config.get_json("scouting/multicast/enabled") == "false"
    assert config.get_json("scouting/gossip/enabled") == "false"
    extra = make_config(extra={"transport/link/tx/queue/batching/enabled": False, "queries_default_timeout": 2000})
    assert extra.get_json("transport/link/tx/queue/batching/enabled") == "false"
    assert extra.get_json("queries_default_timeout") == "2000"


def test_arguments_override_the_config_file(tmp_path):
    path = tmp_path / "zenoh.json5"
    path.write_text('{ mode: "client", listen: { endpoints: ["tcp/0.0.0.0:7447"] }, '
                    'transport: { link: { tx: { lease: 5000 } } } }')
    config = make_config(listen=["tcp/127.0.0.1:7447"], mode="router", config_file=path)
    assert config.get_json("mode") == '"router"'
    assert config.get_json("listen/endpoints") == '["tcp/127.0.0.1:7447"]'
    assert config.get_json("transport/link/tx/lease") == "5000"


@pytest.mark.parametrize("kwargs, message", [
    (dict(mode="server"), "mode 'server'"),
    (dict(connect="tcp/127.0.0.1:7447"), "list of strings"),
    (dict(listen=["127.0.0.1:7447"]), "listen/endpoints"),
    (dict(extra={"no/such/key": 1}), "no/such/key"),
    (dict(extra={"transport/link/tx/lease": float("nan")}), "not plain JSON"),
    (dict(extra={"mode": '"; listen: {endpoints: ["tcp/0.0.0.0:1"]}'}), "mode"),
    (dict(config_file="/nonexistent/zenoh.json5"), "nonexistent"),
])
def test_bad_config_raises_bus_config_error(kwargs, message):
    with pytest.raises(BusConfigError, match=message) as info:
        make_config(**kwargs)
    assert ".rs:" not in str(info.value)  # Rust source locations stripped


def test_client_without_router_fails_fast():
    t0 = time.monotonic()
    with pytest.raises(ConnectionError, match="cannot open zenoh client session"):
        open_session(connect=[tcp_endpoint(free_tcp_port())], mode="client")
    assert time.monotonic() - t0 < 5


def test_zenoh_message_strips_rust_locations():
    assert zenoh_message(zenoh.ZError("bad thing at /x/y/src/lib.rs:12.")) == "bad thing"


@pytest.mark.skipif(not os.path.exists("/proc/net/tcp"), reason="needs Linux /proc")
def test_sessions_listen_only_where_told(listener):
    _, endpoint = listener
    port = int(endpoint.rsplit(":", 1)[1])
    assert port in listening_ports()
    before = listening_ports()
    with open_session(connect=[endpoint]):
        assert listening_ports() == before


def test_wire_messages_over_pubsub(listener):
    sub_session, endpoint = listener
    drops = wire.DropCounter("test")
    received: list[wire.Message] = []
    done = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        msg = drops.decode(sample.payload.to_bytes())
        if msg is not None:
            received.append(msg)
            if len(received) == 5:
                done.set()

    with sub_session.declare_subscriber(vehicle_key("lab", "*", "state"), on_sample), \
            open_session(connect=[endpoint]) as pub_session:
        pub = pub_session.declare_publisher(vehicle_key("lab", "heli1", "state"), express=True)
        wait_until(lambda: pub.matching_status.matching, 10, "the subscriber matched by the publisher")
        pub.put(b"not a helilab message".ljust(64, b"."))
        for seq in range(5):
            pub.put(wire.encode(wire.Message(wire.Kind.STATE, np.full(6, seq, dtype=float), vehicle=0,
                                             vehicle_hash=wire.vehicle_hash("heli1"), seq=seq, tick=seq,
                                             t_sim=0.01 * seq)))
        assert done.wait(5), f"got {len(received)} of 5 messages"
    assert [m.seq for m in received] == list(range(5))
    assert received[3].payload.tolist() == [3.0] * 6
    assert drops.counts == {"magic": 1}


def test_ipv6_loopback():
    try:
        port = free_tcp_port("::1")
    except OSError:
        pytest.skip("no IPv6 loopback")
    endpoint = tcp_endpoint(port, "::1")
    assert endpoint == f"tcp/[::1]:{port}"
    with open_session(listen=[endpoint]) as a, open_session(connect=[endpoint]) as b:
        wait_until(lambda: a.info.peers_zid() and b.info.peers_zid(), 10, "each peer seeing the other over ::1")


ROUTER = """
import sys
from fleet.bus.session import run_router

run_router([sys.argv[1]], on_ready=lambda session: print("ready", session.zid(), flush=True))
"""


def test_router_process_forwards_between_clients_and_stops_on_sigterm():
    endpoint = tcp_endpoint(free_tcp_port())
    proc = subprocess.Popen([sys.executable, "-c", ROUTER, endpoint], stdout=subprocess.PIPE, text=True)
    try:
        assert read_line(proc, timeout=15).startswith("ready"), "router did not start"
        got = threading.Event()
        with open_session(connect=[endpoint], mode="client") as a, open_session(connect=[endpoint], mode="client") as b:
            with a.declare_subscriber("helilab/test/ping", lambda s: got.set()):
                pub = b.declare_publisher("helilab/test/ping")
                wait_until(lambda: pub.matching_status.matching, 10, "the subscriber matched through the router")
                # re-sent every 0.5 s: a loaded machine may drop the first one
                wait_until(lambda: pub.put(b"x") or got.wait(0.5), 20, "the ping forwarded by the router", period=0)
            token = b.liveliness().declare_token("helilab/test/rigs/heli1")
            wait_until(lambda: len(list(a.liveliness().get("helilab/test/rigs/*", timeout=1))) == 1, 10,
                       "the liveliness token seen through the router")
            token.undeclare()
        os.kill(proc.pid, signal.SIGTERM)
        assert proc.wait(timeout=5) == 0
    finally:
        end_process(proc)


def test_free_tcp_port_is_bindable():
    port = free_tcp_port()
    assert 1024 <= port < 65536  # a concrete unprivileged port, not 0 ("any")
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", port))
        assert sock.getsockname() == ("127.0.0.1", port)
