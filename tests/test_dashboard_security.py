"""With the lab's ACL, a ``monitors`` identity (the dashboard) may publish ABORT on ``abort`` (the
emergency stop) and nothing else, not ``control`` either; the router enforces it. It may not read the
run configuration either, and still shows the run's progress (ticks and seconds flown)."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest
import yaml
import zenoh

from fleet import wire
from fleet.bus.presence import announce_rig
from fleet.bus.protocol import Control, Outbox, config_parts
from fleet.truth import truth_width
from fleet.bus.security import load_security
from fleet.bus.session import free_tcp_port, open_session, tcp_endpoint
from fleet.dashboard.bus_tap import BusTap
from waits import send_until_marked, wait_subscribed, wait_until

pytestmark = pytest.mark.bus

PASSWORDS = {"controller": "c0ntroller-Pw-3", "dashboard": "d4shboard-Pw-8", "student": "stud3nt-Pw-5"}


def private(path: Path, text: str) -> Path:
    path.write_text(text)
    path.chmod(0o600)
    return path


def security(tmp: Path, name: str, doc: dict):
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(doc))
    return load_security(path)


class Inbox:
    def __init__(self, session: zenoh.Session, key: str):
        self.payloads: list[bytes] = []
        self.lock = threading.Lock()
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.payloads.append(sample.payload.to_bytes())

    def wait(self, count: int, timeout: float = 10.0) -> list[bytes]:
        """The payloads once there are ``count``; AssertionError after ``timeout`` s."""
        def received() -> list[bytes]:
            with self.lock:
                return list(self.payloads)
        wait_until(lambda: len(received()) >= count, timeout, f"{count} payload(s) on {self.sub.key_expr}", 0.01,
                   lambda: f"got {received()}")
        return received()


def lab(tmp_path: Path):
    """A secured router (controllers: controller; monitors: dashboard; rig heli1: controller) and a
    session per identity of :data:`PASSWORDS`."""
    for user, password in PASSWORDS.items():
        private(tmp_path / f"{user}.pass", password + "\n")
    private(tmp_path / "users.txt", "".join(f"{u}:{p}\n" for u, p in PASSWORDS.items()))
    router_sec = security(tmp_path, "router", {"users_file": "users.txt", "acl": {
        "controllers": ["controller"], "readers": {"monitors": ["dashboard"]}, "fleets": ["lab"],
        "rigs": {"heli1": ["controller"]}}})
    assert router_sec.acl.monitors == ("dashboard",)
    port = free_tcp_port()
    router = open_session(listen=[tcp_endpoint(port)], mode="router", security=router_sec)
    sessions = {}
    for user in PASSWORDS:
        sec = security(tmp_path, user, {"identity": {"user": user, "password_file": f"{user}.pass"}})
        sessions[user] = open_session(connect=[tcp_endpoint(port)], mode="client", security=sec)
    return router, sessions


def test_the_dashboard_identity_may_stop_but_not_command(tmp_path):
    router, sessions = lab(tmp_path)
    try:
        rig = sessions["controller"]  # the rigs' side: whoever listens for control and commands
        control, cmd, ref = Inbox(rig, "helilab/lab/abort"), Inbox(rig, "helilab/lab/heli1/cmd"), \
            Inbox(rig, "helilab/lab/ref")
        state, other = Inbox(rig, "helilab/lab/heli1/state"), Inbox(rig, "helilab/other/abort")
        start = Inbox(rig, "helilab/lab/control")
        # the rigs' subscribers are known (declared in order: the last one, on control, means all)
        wait_subscribed(sessions["dashboard"], "helilab/lab/abort", "helilab/lab/control")
        tap = BusTap(sessions["dashboard"], "lab")
        try:
            assert tap.stop() == {"sent": [{"fleet": "lab", "run": 0}], "failed": [], "skipped": []}
            got = control.wait(1)
        finally:
            tap.close()
        msg = wire.decode(got[0])
        assert msg.kind == wire.Kind.CONTROL and int(msg.payload[0]) == Control.ABORT  # what the rigs act on
        for who in ("dashboard", "student"):
            s = sessions[who]
            s.put("helilab/lab/heli1/cmd", b"forged")
            s.put("helilab/lab/ref", b"forged")
            s.put("helilab/lab/heli1/state", b"forged")
        sessions["student"].put("helilab/lab/abort", b"forged")
        sessions["dashboard"].put("helilab/lab/control", b"forged-start")  # a monitor may not send START
        sessions["dashboard"].put("helilab/other/abort", b"forged")  # only the fleets of acl.fleets
        rig.put("helilab/lab/heli1/cmd", b"real")
        assert cmd.wait(1) == [b"real"]
        # markers behind the forged samples on each link: a session's samples travel it in order; the
        # dashboard's on the one key it may publish, the student's on a key deeper than the scheme
        # (everybody's: fleet.bus.security.acl)
        send_until_marked(lambda: sessions["dashboard"].put("helilab/lab/abort", b"marker"),
                          lambda: b"marker" in control.payloads)
        marks = Inbox(rig, "helilab/lab/mark/student/end")
        send_until_marked(lambda: sessions["student"].put("helilab/lab/mark/student/end", b"marker"),
                          lambda: marks.payloads)
        assert cmd.payloads == [b"real"] and ref.payloads == [] and state.payloads == []
        assert [p for p in control.payloads if p != b"marker"] == got and other.payloads == [] and start.payloads == []
        np.testing.assert_array_equal(msg.payload, [Control.ABORT, 0])
    finally:
        for s in sessions.values():
            s.close()
        router.close()


def test_a_monitor_dashboard_shows_the_progress_it_may_read(tmp_path):
    """The run configuration (the run's length) is the controllers' and rigs' alone; a dashboard
    under the monitor identity shows the ticks and seconds flown, from the rig's truth rows."""
    router, sessions = lab(tmp_path)
    rig = sessions["controller"]  # the supervisor and the simulated rig heli1
    config = config_parts({"run": 5, "mode": "lockstep", "experiment": {
        "run": {"duration": 2.0, "control_rate": 10.0}, "fleet": [{"id": "heli1"}]}})
    queryable = rig.declare_queryable("helilab/lab/*/config", lambda q: [q.reply("helilab/lab/heli1/config", part)
                                                                         for part in config])
    truth = Outbox(rig, "helilab/lab/heli1/truth", wire.Kind.STATE, 0, "heli1")
    taps = []
    try:
        with announce_rig(rig, "lab", "heli1", vehicle_type="tandem3dof", parameters={}, rate_hz=10.0, driver="sim"):
            taps = {who: BusTap(sessions[who], "lab") for who in ("dashboard", "controller")}
            for tap in taps.values():
                tap.start()
            wait_until(lambda: all(t.vehicles.get(("lab", "heli1")) and t.vehicles[("lab", "heli1")].info
                                   for t in taps.values()), 20, "heli1's announcement in both taps", 0.05)
            width = truth_width(6, 2, 2)
            for tick in range(0, 20, 5):
                truth.send(np.zeros(5 * width), tick=tick, t_sim=tick / 10.0)
            wait_until(lambda: all((t.state.get("fleets", {}).get("lab", {}).get("flown") or {}).get("ticks") == 20
                                   for t in taps.values()) and taps["controller"].state["fleets"]["lab"]["ticks"],
                       15, "20 flown ticks in both taps and the length in the controller's", 0.1)
            monitor, controller = (taps[w].state["fleets"]["lab"] for w in ("dashboard", "controller"))
        assert controller["ticks"] == 21 and controller["duration"] == 2.0  # a controller reads the length
        assert monitor["ticks"] == 0  # a monitor may not: the router keeps the configuration from it
        assert monitor["flown"]["ticks"] == 20 and monitor["flown"]["t"] == pytest.approx(1.9)
        assert controller["flown"] == monitor["flown"]
    finally:
        for tap in taps.values() if taps else ():
            tap.close()
        truth.close()
        queryable.undeclare()
        for s in sessions.values():
            s.close()
        router.close()
