"""A real ``fleet dashboard`` process (on a real ``fleet router``) attacked over HTTP and WebSockets:
a forged Host (DNS rebinding) or a foreign Origin reads nothing and stops nothing, ``/ws`` needs the
token and takes a bounded number of pages, and the stop stays fast with hostile clients connected."""

from __future__ import annotations

import http.client
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import websockets.sync.client as ws_client
from websockets.exceptions import InvalidStatus

from procs import fleet_process, kill_pid, stop
from waits import wait_until
from ws_flood import Aborts

from fleet import wire
from fleet.bus.protocol import Control, Outbox
from fleet.bus.session import free_tcp_port, open_client, tcp_endpoint
from fleet.dashboard.guard import encode_token

pytestmark = pytest.mark.bus
FLEET = "guarded"
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def dashboard(tmp_path_factory):
    """Router, ``fleet dashboard`` on every fleet, and a supervisor session that has started fleet FLEET."""
    tmp = tmp_path_factory.mktemp("guard")
    endpoint = tcp_endpoint(free_tcp_port())
    router = fleet_process("router", "--listen", endpoint, log=tmp / "router.log")
    port = free_tcp_port()
    log = tmp / "dashboard.log"
    dash = fleet_process("dashboard", "--connect", endpoint, "--listen", f"127.0.0.1:{port}", "--max-clients", "4",
                         "--stop-port", str(free_tcp_port()),
                         log=log)
    session = None
    try:
        token = wait_until(lambda: re.findall(r"stop token (\S+)", log.read_text()), 60, "the dashboard's token", 0.1,
                           lambda: log.read_text()[-2000:])[0]
        stop_port = int(re.findall(r"stop endpoint http://[^:]+:(\d+)/", log.read_text())[0])
        session = open_client([endpoint], timeout=30.0)
        aborts = Aborts(session, FLEET)
        control = Outbox(session, f"helilab/{FLEET}/control", wire.Kind.CONTROL)
        wait_until(lambda: control.send([Control.START, 77, 0.0]) and FLEET in ws_state(port, token), 30,
                   "the dashboard learning the fleet", 0.1)
        yield {"port": port, "stop_port": stop_port, "token": token, "aborts": aborts, "session": session,
               "log": log, "pid": dash.pid}
        control.close()
    finally:
        stop(dash)
        if session is not None:
            session.close()
        kill_pid(router.pid)


def get(port: int, path: str, token: str | None = None, headers: dict | None = None) -> tuple[int, str]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    try:
        conn.request("GET", path, headers={**({"X-Helilab-Token": token} if token else {}), **(headers or {})})
        answer = conn.getresponse()
        return answer.status, answer.read().decode()
    finally:
        conn.close()


def post_stop(port: int, body: str, headers: dict | None = None) -> tuple[int, str]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    try:
        conn.request("POST", "/stop", body=body, headers={"Content-Type": "text/plain", **(headers or {})})
        answer = conn.getresponse()
        return answer.status, answer.read().decode()
    finally:
        conn.close()


def ws_state(port: int, token: str | None, **kwargs) -> str:
    """The first message ``/ws`` sends (raises InvalidStatus if the handshake is refused)."""
    protocols = ["helilab", encode_token(token)] if token else ["helilab"]
    with ws_client.connect(f"ws://127.0.0.1:{port}/ws", subprotocols=protocols, open_timeout=10, **kwargs) as ws:
        return ws.recv(timeout=10)


def raw_handshake(port: int, host: str, origin: str | None, token: str) -> str:
    """The status line of a WebSocket handshake with the Host and Origin given, token in the subprotocol."""
    lines = ["GET /ws HTTP/1.1", f"Host: {host}", "Upgrade: websocket", "Connection: Upgrade",
             "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==", "Sec-WebSocket-Version: 13",
             f"Sec-WebSocket-Protocol: helilab, {encode_token(token)}"] + ([f"Origin: {origin}"] if origin else [])
    with socket.create_connection(("127.0.0.1", port), timeout=10) as sock:
        sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        return sock.recv(4096).decode(errors="replace").split("\r\n", 1)[0]


def test_a_forged_host_reads_nothing_and_stops_nothing(dashboard):
    """DNS rebinding: a page of evil.test whose name resolves to 127.0.0.1 sends ``Host: evil.test:PORT``."""
    port, token, aborts = dashboard["port"], dashboard["token"], dashboard["aborts"]
    seen = len(aborts.times)
    evil = {"Host": f"evil.test:{port}"}
    assert get(port, "/", headers=evil)[0] == 403
    assert get(port, "/api/info", token=token, headers=evil)[0] == 403
    assert raw_handshake(port, f"evil.test:{port}", None, token).startswith("HTTP/1.1 403")
    status, body = post_stop(dashboard["stop_port"], token, {"Host": f"evil.test:{dashboard['stop_port']}"})
    assert status == 403 and "Host" in body
    # the same requests with the real Host are served: the refusal is the Host's
    assert get(port, "/api/info", token=token)[0] == 200
    assert raw_handshake(port, f"127.0.0.1:{port}", None, token).startswith("HTTP/1.1 101")
    assert get(port, "/", headers={"Host": f"localhost:{port}"})[0] == 200
    assert aborts.wait(seen + 1, timeout=0.5) is None  # nothing was stopped


def test_a_foreign_origin_reads_nothing_and_stops_nothing_even_with_the_token(dashboard):
    port, token, aborts = dashboard["port"], dashboard["token"], dashboard["aborts"]
    seen = len(aborts.times)
    for origin in (f"http://127.0.0.1:{port + 7}", "http://evil.test", "null"):
        assert get(port, "/api/info", token=token, headers={"Origin": origin})[0] == 403
        assert raw_handshake(port, f"127.0.0.1:{port}", origin, token).startswith("HTTP/1.1 403"), origin
        assert post_stop(dashboard["stop_port"], token, {"Origin": origin})[0] == 403
    assert raw_handshake(port, f"127.0.0.1:{port}", f"http://127.0.0.1:{port}", token).startswith("HTTP/1.1 101")
    assert aborts.wait(seen + 1, timeout=0.5) is None


def test_ws_needs_the_token_and_takes_a_bounded_number_of_pages(dashboard):
    port, token = dashboard["port"], dashboard["token"]
    for wrong in (None, "not-the-token"):
        with pytest.raises(InvalidStatus) as refused:
            ws_state(port, wrong)
        assert refused.value.response.status_code == 403
    assert FLEET in ws_state(port, token)
    pages = wait_until(lambda: open_pages(port, token, 4), 10, "4 pages let in (--max-clients 4)", 0.1)
    try:
        with pytest.raises(InvalidStatus):
            ws_state(port, token)
    finally:
        for page in pages:
            page.close()
    wait_until(lambda: FLEET in ws_state(port, token), 10, "a slot free again once the pages left", 0.1)


def open_pages(port: int, token: str, count: int) -> list | None:
    """``count`` connected pages, or None (none kept open) if one was refused (slots of pages that
    have just gone may take a moment to free)."""
    pages = []
    try:
        for _ in range(count):
            pages.append(ws_client.connect(f"ws://127.0.0.1:{port}/ws", subprotocols=["helilab", encode_token(token)],
                                           open_timeout=10, legacy=True))
    except InvalidStatus:
        for page in pages:
            page.close()
        return None
    return pages


def press(dashboard, count: int) -> list[float]:
    """``count`` stops as the page sends them; seconds from each request to its ABORT on the bus."""
    latencies = []
    for _ in range(count):
        seen = len(dashboard["aborts"].times)
        t0 = time.perf_counter()
        status, body = post_stop(dashboard["stop_port"], dashboard["token"])
        assert status == 200, body
        arrived = dashboard["aborts"].wait(seen + 1, timeout=30)
        assert arrived is not None
        latencies.append(arrived - t0)
        time.sleep(0.1)
    return latencies


def test_the_stop_stays_fast_with_1000_hostile_websocket_clients(dashboard, tmp_path):
    """1000 clients of one process (re-handshaking without the token, connected and never reading,
    half a request and silence): STOP -> ABORT on the bus stays under 200 ms (median of 10 presses)."""
    baseline = press(dashboard, 5)
    log = tmp_path / "flood.log"
    with open(log, "w") as out:
        flood = subprocess.Popen([sys.executable, str(ROOT / "tests" / "ws_flood.py"), "127.0.0.1",
                                  str(dashboard["port"]), "1000"], stdout=out, stderr=subprocess.STDOUT,
                                 stdin=subprocess.DEVNULL)
    try:
        wait_until(lambda: "READY" in log.read_text() or flood.poll() is not None, 120, "the flood connected", 0.1,
                   lambda: log.read_text()[-2000:])
        assert flood.poll() is None, log.read_text()
        latencies = press(dashboard, 10)
        info = get(dashboard["port"], "/api/info", token=dashboard["token"])
    finally:
        if flood.poll() is None:
            os.kill(flood.pid, signal.SIGTERM)
        try:
            flood.wait(timeout=20)
        except subprocess.TimeoutExpired:
            kill_pid(flood.pid)
    ms = 1e3 * np.array(latencies)
    print(f"MEASURED STOP->ABORT: baseline median {1e3 * np.median(baseline):.1f} ms; with 1000 hostile clients "
          f"median {np.median(ms):.1f} ms, max {ms.max():.1f} ms ({log.read_text().strip()})")
    assert "READY 1000" in log.read_text()
    assert np.median(ms) < 200 and ms.max() < 1000, ms
    assert info[0] == 200  # the page server still answers
