"""The dashboard's server and tap on a real zenoh bus (no browser): the stop needs the token,
frames keep every spike (min/max per interval), link health counts misses and lost commands."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest
from starlette.testclient import TestClient

from fleet.bus import wire
from fleet.bus.presence import announce_rig
from fleet.bus.protocol import Control, Outbox
from fleet.bus.session import free_tcp_port, open_session, tcp_endpoint
from fleet.dashboard.bus_tap import BusTap
from fleet.dashboard.server import build_app
from waits import wait_subscribed

N, M, P = 6, 2, 2  # tandem3dof: states, inputs, outputs
pytestmark = pytest.mark.bus

WIDTH = N + M + 2 * P + 3


@pytest.fixture
def bus():
    port = free_tcp_port()
    router = open_session(listen=[tcp_endpoint(port)], mode="router")
    sessions = [open_session(connect=[tcp_endpoint(port)], mode="client") for _ in range(2)]
    try:
        yield sessions
    finally:
        for s in sessions:
            s.close()
        router.close()


def rows(ticks: range, elevation: float = 0.1) -> np.ndarray:
    """truth rows of tandem3dof ticks: x, u, c, xi, latency, jitter, miss."""
    out = np.zeros((len(ticks), WIDTH))
    out[:, 0] = elevation  # elevation (rad); the trim of tandem3dof is x0 = 0
    out[:, N:N + M] = 0.7
    out[:, N + M] = 0.2  # command tracked (elevation)
    out[:, -3] = 1e-3  # 1 ms latency
    return out


def test_stop_needs_the_token_and_publishes_abort(bus):
    dash, rig = bus
    received = []
    lock = threading.Lock()
    tap = BusTap(dash, "lab", rate=30.0)
    tap.start()
    wait_subscribed(rig, "helilab/lab/control")  # the tap's subscriber (before the rig's own, which would match)
    sub = rig.declare_subscriber("helilab/lab/control", lambda s: (lock.acquire(), received.append(
        wire.decode(s.payload.to_bytes())), lock.release()))
    after = threading.Event()
    probe = rig.declare_subscriber("helilab/lab/probe", lambda s: after.set())
    wait_subscribed(dash, "helilab/lab/probe")  # declared after the rig's control subscriber: both are known
    run_control = Outbox(rig, "helilab/lab/control", wire.Kind.CONTROL)
    try:
        run_control.send([Control.START, 4242, 0.0])  # the supervisor's start: the tap learns the run number
        deadline = time.monotonic() + 3
        while tap.fleets["lab"].run != 4242 and time.monotonic() < deadline:
            time.sleep(0.02)
        client = TestClient(build_app(token="s3cret", tap=tap))
        assert client.post("/api/stop").status_code == 403
        assert client.post("/api/stop", headers={"X-Helilab-Token": "wrong"}).status_code == 403
        dash.put("helilab/lab/probe", b"after the refusals")  # on the tap's session and link, after any stop
        assert after.wait(5)
        with lock:
            assert [int(m.payload[0]) for m in received] == [Control.START]  # nothing sent on a refusal
        answer = client.post("/api/stop", headers={"X-Helilab-Token": "s3cret"})
        assert answer.status_code == 200 and answer.json()["sent"] == [{"fleet": "lab", "run": 4242}]
        deadline = time.monotonic() + 3
        while len(received) < 2 and time.monotonic() < deadline:
            time.sleep(0.02)
        with lock:
            abort = received[-1]
        assert abort.kind == wire.Kind.CONTROL and list(abort.payload) == [Control.ABORT, 4242]
        assert client.get("/api/info").json()["mode"] == "live"
        assert "uPlot" in client.get("/static/vendor/uPlot.iife.min.js").text
    finally:
        tap.close()
        run_control.close()
        sub.undeclare()
        probe.undeclare()


def test_frames_keep_spikes_and_link_health_counts_misses(bus):
    dash, rig = bus
    truth = Outbox(rig, "helilab/lab/heli1/truth", wire.Kind.STATE, 0, "heli1")
    with announce_rig(rig, "lab", "heli1", vehicle_type="tandem3dof", parameters={}, rate_hz=1000.0, driver="sim"):
        tap = BusTap(dash, "lab", rate=30.0)
        tap.start()
        try:
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and tap.vehicles.get(("lab", "heli1"), None) is None or \
                    tap.vehicles[("lab", "heli1")].info is None:
                time.sleep(0.05)
            assert tap.vehicles[("lab", "heli1")].info.inputs == ["V_f", "V_b"]
            client = TestClient(build_app(token="t", tap=tap))
            with client.websocket_connect("/ws") as ws:
                block = rows(range(10))
                block[3, 0] = 0.5  # a one-tick spike of the elevation
                block[7, N] = -4.0  # and of the front motor voltage
                block[4, -3], block[4, -1] = -1.0, 1.0  # tick 4: no command (lost, a miss)
                block[5, -1] = 1.0  # tick 5: a late command (a miss)
                truth.send(block.ravel(), tick=0, t_sim=0.0)
                truth.send(rows(range(10, 20)).ravel(), tick=10, t_sim=0.010)
                frames, state = [], None
                deadline = time.monotonic() + 10
                while time.monotonic() < deadline and (sum(f.get("lab/heli1", {}).get("n", 0) for f in frames) < 20
                                                       or state is None or not state["vehicles"]["lab/heli1"]["link"]):
                    msg = json.loads(ws.receive_text())
                    frames += msg["frames"]
                    state = msg["state"] or state
            heli1 = [f["lab/heli1"] for f in frames if "lab/heli1" in f]
            assert sum(f["n"] for f in heli1) == 20 and heli1[-1]["tick"] == 19
            z_max = max(f["z"]["max"][0] for f in heli1)
            u_min = min(f["u"]["min"][0] for f in heli1)
            assert z_max == 0.5 and u_min == -4.0  # no spike lost between frames
            assert heli1[-1]["z"]["last"] == [0.1, 0.0] and heli1[-1]["c"]["last"] == [0.2, 0.0]
            link = state["vehicles"]["lab/heli1"]["link"]
            assert link["ticks"] == 20 and link["misses"] == 2 and link["lost"] == 1
            assert link["p50_us"] == pytest.approx(1000.0)
            assert link["p99_us"] is None  # the 99th percentile falls on the lost command
            assert state["vehicles"]["lab/heli1"]["status"]["rig"]["code"] == "RUNNING"  # inferred: rows flow
        finally:
            tap.close()
            truth.close()
