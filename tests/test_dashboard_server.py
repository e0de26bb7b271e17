"""The dashboard's server and tap on a real zenoh bus (no browser): the stop needs the token and
cannot be broken by any fleet name or message, the tap drops and counts what it cannot use, frames
keep every spike (min/max per interval), link health counts misses and lost commands."""

from __future__ import annotations

import asyncio
import json
import threading
import time

import numpy as np
import pytest
from starlette.testclient import TestClient

from fleet import wire
from fleet.bus.presence import announce_rig
from fleet.bus.protocol import Control, Outbox
from fleet.truth import truth_width
from fleet.bus.session import free_tcp_port, open_session, tcp_endpoint
from fleet.dashboard import bus_tap
from fleet.dashboard.bus_tap import LOG_CHARS, BusTap
from fleet.dashboard.guard import Guard, encode_token
from fleet.dashboard.server import QUEUE, QUEUE_BYTES, Broadcast, Outgoing, build_app, build_stop_app, encode
from waits import wait_subscribed, wait_until

N, M, P = 6, 2, 2  # tandem3dof: states, inputs, outputs
pytestmark = pytest.mark.bus

WIDTH = truth_width(N, M, P)  # x, u, c, xi, board sample, latency, jitter, miss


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


def guard(token: str) -> Guard:
    """The checks of a server that Starlette's test client reaches (``Host: testserver``)."""
    return Guard(token, {"testserver"}, 80, 80)


class Controls:
    """What arrives on ``helilab/<fleet>/abort`` (the dashboard's stop) of every fleet, decoded, by fleet."""

    def __init__(self, session):
        self.lock = threading.Lock()
        self.got: list[tuple[str, wire.Message]] = []
        self.sub = session.declare_subscriber("helilab/*/abort", self._on)

    def _on(self, sample) -> None:
        with self.lock:
            self.got.append((str(sample.key_expr).split("/")[1], wire.decode(sample.payload.to_bytes())))

    def aborts(self, count: int, timeout: float = 10.0) -> list[tuple[str, list[float]]]:
        """(fleet, payload) of each ABORT received, once there are at least ``count``."""
        def found() -> list[tuple[str, list[float]]]:
            with self.lock:
                return [(f, list(m.payload)) for f, m in self.got if int(m.payload[0]) == Control.ABORT]
        return wait_until(lambda: len(seen := found()) >= count and seen, timeout, f"{count} ABORT(s) on the bus",
                          0.02, lambda: f"got {found()}")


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
    subs = [rig.declare_subscriber(f"helilab/lab/{key}", lambda s: (lock.acquire(), received.append(
        wire.decode(s.payload.to_bytes())), lock.release())) for key in ("control", "abort")]  # the stop: abort
    after = threading.Event()
    probe = rig.declare_subscriber("helilab/lab/probe", lambda s: after.set())
    wait_subscribed(dash, "helilab/lab/probe")  # declared after the rig's control subscriber: both are known
    run_control = Outbox(rig, "helilab/lab/control", wire.Kind.CONTROL)
    try:
        run_control.send([Control.START, 4242, 0.0])  # the supervisor's start: the tap learns the run number
        wait_until(lambda: tap.fleets["lab"].run == 4242, 10, "the tap learning run 4242", 0.02)
        stopper = TestClient(build_stop_app(guard=guard("s3cret"), tap=tap))
        assert stopper.post("/stop").status_code == 403
        assert stopper.post("/stop", headers={"X-Helilab-Token": "wrong"}).status_code == 403
        assert stopper.post("/stop", content="wrong").status_code == 403
        dash.put("helilab/lab/probe", b"after the refusals")  # on the tap's session and link, after any stop
        assert after.wait(5)
        with lock:
            assert [int(m.payload[0]) for m in received] == [Control.START]  # nothing sent on a refusal
        answer = stopper.post("/stop", content="s3cret")  # what the page sends: the token as a text body
        assert answer.status_code == 200 and answer.json()["sent"] == [{"fleet": "lab", "run": 4242}]
        wait_until(lambda: len(received) >= 2, 10, "the ABORT after the START on the rig", 0.02)
        with lock:
            abort = received[-1]
        assert abort.kind == wire.Kind.CONTROL and list(abort.payload) == [Control.ABORT, 4242]
        client = TestClient(build_app(guard=guard("s3cret"), tap=tap))
        assert client.get("/api/info").status_code == 403  # the page's data needs the token too
        assert client.get("/api/info", headers={"X-Helilab-Token": "s3cret"}).json()["mode"] == "live"
        assert "uPlot" in client.get("/static/vendor/uPlot.iife.min.js").text
    finally:
        tap.close()
        run_control.close()
        for sub in subs:
            sub.undeclare()
        probe.undeclare()


def test_frames_keep_spikes_and_link_health_counts_misses(bus):
    dash, rig = bus
    truth = Outbox(rig, "helilab/lab/heli1/truth", wire.Kind.STATE, 0, "heli1")
    with announce_rig(rig, "lab", "heli1", vehicle_type="tandem3dof", parameters={}, rate_hz=1000.0, driver="sim"):
        tap = BusTap(dash, "lab", rate=30.0)
        tap.start()
        try:
            wait_until(lambda: getattr(tap.vehicles.get(("lab", "heli1")), "info", None) is not None, 10,
                       "heli1's announcement in the tap", 0.05)
            assert tap.vehicles[("lab", "heli1")].info.inputs == ["V_f", "V_b"]
            client = TestClient(build_app(guard=guard("t"), tap=tap))
            with client.websocket_connect("/ws", subprotocols=["helilab", encode_token("t")]) as ws:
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


def test_no_fleet_name_or_message_keeps_the_stop_from_the_real_fleet(bus):
    """A CONTROL sample on ``helilab/x.y/control`` (not a key name) and garbage on the control keys
    are dropped and counted; the stop still sends ABORT to the real fleet."""
    dash, attacker = bus
    controls = Controls(attacker)
    tap = BusTap(dash, "*", rate=30.0)
    tap.start()
    outboxes = [Outbox(attacker, f"helilab/{name}/control", wire.Kind.CONTROL) for name in ("x.y", "lab")]
    try:
        wait_subscribed(attacker, "helilab/lab/control")  # the tap's last subscriber: all of them are known
        wait_subscribed(dash, "helilab/lab/abort")  # and the stop's receiver
        outboxes[0].send([Control.START, 7, 0.0])  # the fleet name "x.y" is one key chunk, not a fleet name
        attacker.put("helilab/lab/control", b"not a wire message")
        outboxes[1].send([Control.START, 4242, 0.0])
        wait_until(lambda: "lab" in tap.fleets and tap.fleets["lab"].run == 4242, 10, "the tap learning run 4242",
                   0.02)
        wait_until(lambda: tap.drops.counts.get("fleet name", 0) >= 1, 10, "the fleet name x.y dropped and counted",
                   0.02)
        assert "x.y" not in tap.fleets
        answer = TestClient(build_stop_app(guard=guard("s3cret"), tap=tap)).post("/stop", content="s3cret")
        assert answer.status_code == 200, answer.text
        assert answer.json()["sent"] == [{"fleet": "lab", "run": 4242}] and answer.json()["failed"] == []
        assert controls.aborts(1) == [("lab", [Control.ABORT, 4242])]
    finally:
        for out in outboxes:
            out.close()
        tap.close()
        controls.sub.undeclare()


def test_a_fleet_that_cannot_be_stopped_is_reported_and_the_others_are_stopped(bus, monkeypatch):
    dash, supervisor = bus
    controls = Controls(supervisor)
    real = bus_tap.send_abort

    def failing(session, fleet, run):
        if fleet == "lab2":
            raise ConnectionError("session closed")
        real(session, fleet, run)

    monkeypatch.setattr(bus_tap, "send_abort", failing)
    tap = BusTap(dash, "*", rate=30.0)
    tap.start()
    outboxes = [Outbox(supervisor, f"helilab/{name}/control", wire.Kind.CONTROL) for name in ("lab2", "lab")]
    try:
        wait_subscribed(supervisor, "helilab/lab/control")  # the tap's last subscriber: all of them are known
        wait_subscribed(dash, "helilab/lab/abort")  # and the stop's receiver
        for number, out in enumerate(outboxes, start=1):
            out.send([Control.START, number, 0.0])
        wait_until(lambda: {"lab", "lab2"} <= set(tap.fleets), 10, "the tap learning fleets lab and lab2", 0.02)
        answer = TestClient(build_stop_app(guard=guard("s3cret"), tap=tap)).post("/stop", content="s3cret")
        assert answer.status_code == 500 and answer.json()["ok"] is False
        assert answer.json()["sent"] == [{"fleet": "lab", "run": 2}]
        assert answer.json()["failed"] == [{"fleet": "lab2", "run": 1, "error": "ConnectionError: session closed"}]
        assert controls.aborts(1) == [("lab", [Control.ABORT, 2])]
        wait_until(lambda: (tap.state.get("stop") or {}).get("failed"), 10, "the failed stop in the page's state",
                   0.02)  # the page shows it
        assert any("EMERGENCY STOP FAILED" in line["text"] for line in tap.state["fleets"]["lab2"]["log"])
    finally:
        for out in outboxes:
            out.close()
        tap.close()
        controls.sub.undeclare()


def test_non_finite_status_and_control_and_non_utf8_log_are_dropped_and_counted(bus):
    dash, rig = bus
    status = Outbox(rig, "helilab/lab/heli1/status", wire.Kind.STATUS, 0, "heli1")
    control = Outbox(rig, "helilab/lab/control", wire.Kind.CONTROL)
    tap = BusTap(dash, "lab", rate=30.0)
    tap.start()
    try:
        wait_subscribed(rig, "helilab/lab/control")  # the tap's last subscriber: all of them are known
        status.send([2, float("inf"), 1, 0.0])  # tick inf
        status.send([float("nan"), 3, 1, 0.0])  # code NaN
        status.send([2, 3, float("-inf"), 0.0])  # role -inf
        rig.put("helilab/lab/heli1/log", b"rig heli1: \xff\xfe not UTF-8")
        rig.put("helilab/lab/heli1/log", "x" * 60_000)  # a 60 KB line is kept, cut
        control.send([Control.ABORT, 1e300])  # a run number no integer holds exactly
        status.send([2, 5, 1, 0.0])  # and a good one afterwards is filed
        wait_until(lambda: "rig" in getattr(tap.vehicles.get(("lab", "heli1")), "status", {}), 10,
                   "heli1's good status filed", 0.02)
        wait_until(lambda: tap.drops.counts.get("nonfinite", 0) >= 4 and tap.drops.counts.get("utf8", 0) >= 1, 10,
                   "4 non-finite and 1 non-UTF-8 messages dropped", 0.02, lambda: f"counts {dict(tap.drops.counts)}")
        assert tap.vehicles[("lab", "heli1")].status["rig"][:2] == ("RUNNING", 5)
        assert tap.fleets["lab"].control == "" and tap.fleets["lab"].run == 0
        wait_until(lambda: tap.state.get("fleets", {}).get("lab", {}).get("log"), 10, "the cut log line in the state",
                   0.02)
        lines = [line["text"] for line in tap.state["fleets"]["lab"]["log"]]
        assert len(lines) == 1 and len(lines[0]) < LOG_CHARS + 40 and "60000 characters" in lines[0]
        assert len(encode([], tap.state)) < 20_000
    finally:
        tap.close()
        status.close()
        control.close()


def test_host_origin_and_token_rules():
    """Same origin only (any loopback name), plus what --allow-origin names; the token in a header
    or in the WebSocket subprotocol."""
    from fleet.dashboard.guard import local_names

    rules = Guard("tök€n", local_names("127.0.0.1"), 8051, 8050, ["https://lab.example:8443"])
    for host in ("127.0.0.1:8051", "localhost:8051", "[::1]:8051", "lab.example:8443"):
        assert rules.refusal({"host": host}) is None, host
    for host in ("evil.test:8051", "127.0.0.1:8050", "127.0.0.1", ""):
        assert "Host" in rules.refusal({"host": host}), host
    for origin in ("http://127.0.0.1:8050", "http://localhost:8050", "https://lab.example:8443"):
        assert rules.refusal({"host": "127.0.0.1:8051", "origin": origin}) is None, origin
    for origin in ("http://127.0.0.1:8051", "https://127.0.0.1:8050", "http://evil.test", "null"):
        assert "Origin" in rules.refusal({"host": "127.0.0.1:8051", "origin": origin}), origin
    assert rules.ws_token({}, ["helilab", encode_token("tök€n")])
    assert rules.ws_token({"x-helilab-token": "tök€n"}, [])
    assert not rules.ws_token({}, ["helilab", encode_token("token")])
    assert not rules.ws_token({}, ["helilab", "helilab.token.%%%"]) and not rules.ws_token({}, ["helilab"])


def test_a_log_dashboard_serves_its_data_with_the_token_only():
    view = {"title": "a run", "frames": [], "state": {"vehicles": {}, "fleets": {}, "rigs": []}}
    client = TestClient(build_app(guard=guard("t"), view=view))
    assert client.get("/api/log").status_code == 403
    assert client.get("/api/log", headers={"X-Helilab-Token": "t"}).json()["title"] == "a run"
    assert client.get("/api/info", headers={"X-Helilab-Token": "t", "Origin": "http://evil.test"}).status_code == 403
    assert client.get("/", headers={"Host": "evil.test"}).status_code == 403


def test_a_page_that_reads_nothing_keeps_only_the_newest_messages(bus):
    """Each message is queued for every page; a page that never reads keeps the newest QUEUE ones
    (the first, primed one is gone), and a page beyond the limit is not let in."""
    dash, rig = bus
    tap = BusTap(dash, "lab", rate=30.0)
    tap.start()

    async def pages():
        broadcast = Broadcast(tap, 30.0, max_clients=2)
        _, slow, _ = broadcast.join()
        first = slow[0]
        assert broadcast.join() is not None and broadcast.join() is None  # the third page: refused
        deadline = time.monotonic() + 10
        while first in slow and time.monotonic() < deadline:  # new states come every 0.25 s
            await asyncio.sleep(0.1)
        return first, list(slow)

    try:
        first, queued = asyncio.run(pages())
    finally:
        tap.close()
    assert first not in queued and len(queued) == QUEUE
    assert [json.loads(m)["state"]["seq"] for m in queued] == sorted({json.loads(m)["state"]["seq"] for m in queued})
    big = Outgoing("x" * (QUEUE_BYTES // 2))
    for _ in range(3):
        big.push("y" * (QUEUE_BYTES // 2))
    assert len(big) == 2 and big[0][0] == "y"  # bounded in characters too


def test_truth_of_vehicles_without_metadata_is_held_bounded_then_filed_when_it_comes(bus):
    """Rows that come before a vehicle's metadata wait for it (a replay or run seen from its first tick),
    at most PENDING messages per vehicle and PENDING_TOTAL over all; the rest is dropped and counted."""
    dash, rig = bus
    tap = BusTap(dash, "lab", rate=30.0)
    tap.start()
    try:
        wait_subscribed(rig, "helilab/lab/late/truth")
        # a vehicle announced after its first rows: those rows are filed, from its first tick
        truth = Outbox(rig, "helilab/lab/late/truth", wire.Kind.STATE, 0, "late")
        for k in range(0, 50, 10):
            truth.send(rows(range(k, k + 10)).ravel(), tick=k, t_sim=k * 1e-3)
        wait_until(lambda: ("lab", "late") in tap.vehicles and len(tap.vehicles[("lab", "late")].pending) == 5, 10,
                   "5 rows of the unannounced vehicle held", 0.02)
        with announce_rig(rig, "lab", "late", vehicle_type="tandem3dof", parameters={}, rate_hz=1000.0, driver="sim"):
            wait_until(lambda: tap.vehicles[("lab", "late")].samples == 50, 10, "the held rows filed once announced",
                       0.02)
            late = tap.vehicles[("lab", "late")]
            assert late.history.t[0] == 0.0 and late.history.n == 50 and not late.pending and tap._pending == 0
        truth.close()
        for v in range(6):  # 6 vehicles nobody announces, each flooding more than PENDING messages
            out = Outbox(rig, f"helilab/lab/ghost{v}/truth", wire.Kind.STATE, v, f"ghost{v}")
            for k in range(bus_tap.PENDING + 50):
                out.send(rows(range(k, k + 1)).ravel(), tick=k, t_sim=k * 1e-3)
            out.close()
        wait_until(lambda: tap.drops.counts.get("pending", 0) >= 6 * (bus_tap.PENDING + 50) - bus_tap.PENDING_TOTAL,
                   20, "the ghosts' rows beyond the limits dropped", 0.02, lambda: f"counts {dict(tap.drops.counts)}")
        with tap.lock:
            held = [len(v.pending) for v in tap.vehicles.values()]
            assert max(held) <= bus_tap.PENDING and sum(held) == tap._pending == bus_tap.PENDING_TOTAL
    finally:
        tap.close()
