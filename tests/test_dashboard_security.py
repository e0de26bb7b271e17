"""With the lab's ACL, a ``monitors`` identity (the dashboard) may publish ``control`` (the
emergency stop) and nothing the controllers alone may publish; the router enforces it."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
import zenoh

from fleet.bus import wire
from fleet.bus.protocol import Control
from fleet.bus.security import load_security
from fleet.bus.session import free_tcp_port, open_session, tcp_endpoint
from fleet.dashboard.bus_tap import BusTap
from waits import wait_subscribed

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

    def wait(self, count: int, timeout: float = 3.0) -> list[bytes]:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and len(self.payloads) < count:
            time.sleep(0.01)
        with self.lock:
            return list(self.payloads)


def test_the_dashboard_identity_may_stop_but_not_command(tmp_path):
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
    try:
        for user in PASSWORDS:
            sec = security(tmp_path, user, {"identity": {"user": user, "password_file": f"{user}.pass"}})
            sessions[user] = open_session(connect=[tcp_endpoint(port)], mode="client", security=sec)
        rig = sessions["controller"]  # the rigs' side: whoever listens for control and commands
        control, cmd, ref = Inbox(rig, "helilab/lab/control"), Inbox(rig, "helilab/lab/heli1/cmd"), \
            Inbox(rig, "helilab/lab/ref")
        state, other = Inbox(rig, "helilab/lab/heli1/state"), Inbox(rig, "helilab/other/control")
        wait_subscribed(sessions["dashboard"], "helilab/lab/control")  # the rigs' control subscriber is known
        tap = BusTap(sessions["dashboard"], "lab")
        try:
            assert tap.stop() == [{"fleet": "lab", "run": 0}]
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
        sessions["student"].put("helilab/lab/control", b"forged")
        sessions["dashboard"].put("helilab/other/control", b"forged")  # only the fleets of acl.fleets
        rig.put("helilab/lab/heli1/cmd", b"real")
        assert cmd.wait(1) == [b"real"]
        time.sleep(0.3)
        assert cmd.payloads == [b"real"] and ref.payloads == [] and state.payloads == []
        assert len(control.payloads) == 1 and other.payloads == []
        np.testing.assert_array_equal(msg.payload, [Control.ABORT, 0])
    finally:
        for s in sessions.values():
            s.close()
        router.close()
