"""Rig presence on loopback: announce, list, wait, and a rig process that dies."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator

import pytest
import zenoh

from waits import wait_until

from fleet import wire
from fleet.bus.keys import KeyNameError, rig_key
from fleet.bus.presence import RigsMissingError, announce_rig, list_rigs, wait_for_rigs
from fleet.bus.session import free_tcp_port, open_session, tcp_endpoint

pytestmark = pytest.mark.bus

PARAMS = {"m_h": 1.4, "l_a": 0.66}


@pytest.fixture
def bus() -> Iterator[tuple[zenoh.Session, str]]:
    """A listening peer session (the agent side) and its loopback endpoint."""
    endpoint = tcp_endpoint(free_tcp_port())
    session = open_session(listen=[endpoint])
    try:
        yield session, endpoint
    finally:
        session.close()


def announce(session: zenoh.Session, vehicle: str, fleet: str = "lab"):
    return announce_rig(session, fleet, vehicle, vehicle_type="tandem3dof", parameters=PARAMS,
                        rate_hz=100.0, driver="test")


def test_announce_list_and_withdraw(bus):
    agent, endpoint = bus
    with open_session(connect=[endpoint]) as rig_session:
        with announce(rig_session, "heli1"), announce(rig_session, "heli2"), announce(rig_session, "heli1", "other"):
            rigs = wait_for_rigs(agent, "lab", ["heli2", "heli1"], timeout=5)
            assert sorted(rigs) == ["heli1", "heli2"]
            meta = rigs["heli1"].meta
            assert meta["type"] == "tandem3dof" and meta["id"] == "heli1" and meta["fleet"] == "lab"
            assert meta["parameters"] == PARAMS and meta["rate_hz"] == 100.0 and meta["driver"] == "test"
            assert meta["software"]["wire"] == wire.VERSION and meta["software"]["zenoh"]
            everywhere = [(r.fleet, r.vehicle) for r in list_rigs(agent, timeout=2)]
            assert everywhere == [("lab", "heli1"), ("lab", "heli2"), ("other", "heli1")]
        wait_until(lambda: list_rigs(agent, "lab", timeout=0.5) == [], 5, "fleet lab's rigs gone", 0.01)


def test_wait_names_missing_rigs(bus):
    agent, endpoint = bus
    with open_session(connect=[endpoint]) as rig_session, announce(rig_session, "heli1"):
        wait_for_rigs(agent, "lab", ["heli1"], timeout=5)
        t0 = time.monotonic()
        with pytest.raises(RigsMissingError, match="missing heli3, heli9; present: heli1") as info:
            wait_for_rigs(agent, "lab", ["heli1", "heli9", "heli3"], timeout=0.3)
        assert 0.3 <= time.monotonic() - t0 < 3.0
        assert info.value.missing == ("heli3", "heli9") and isinstance(info.value, TimeoutError)


def test_wait_refuses_a_vehicle_announced_twice(bus):
    agent, endpoint = bus
    with open_session(connect=[endpoint]) as s1, open_session(connect=[endpoint]) as s2, \
            announce(s1, "heli1"), announce(s2, "heli1"):
        # a duplicate is caught only once both are visible
        wait_until(lambda: len(list_rigs(agent, "lab", timeout=0.5)) >= 2, 5, "both announcements of heli1", 0.01)
        with pytest.raises(RigsMissingError, match="more than one process: heli1") as info:
            wait_for_rigs(agent, "lab", ["heli1"], timeout=0.5)
        assert info.value.duplicated == ("heli1",)


def test_bad_announcements_are_refused(bus):
    agent, _ = bus
    with pytest.raises(KeyNameError, match="reserved"):
        announce(agent, "rigs")
    with pytest.raises(KeyNameError, match="wildcards"):
        announce(agent, "heli*")
    with pytest.raises(ValueError, match="JSON"):
        announce_rig(agent, "lab", "heli1", vehicle_type="t", parameters={"m": float("nan")}, rate_hz=1, driver="d")
    with pytest.raises(KeyNameError):
        wait_for_rigs(agent, "*", ["heli1"], timeout=0.1)


RIG = """
import sys, time
from fleet.bus.session import open_session
from fleet.bus.presence import announce_rig

session = open_session(connect=[sys.argv[1]])
rig = announce_rig(session, "lab", "heli7", vehicle_type="tandem3dof", parameters={"m_h": 1.4},
                   rate_hz=250.0, driver="child")
print("ready", flush=True)
time.sleep(float(sys.argv[2]))  # bounded life even if the test forgets to end it
"""


def test_rig_process_is_listed_and_its_token_disappears_when_killed(bus):
    agent, endpoint = bus
    proc = subprocess.Popen([sys.executable, "-c", RIG, endpoint, "30"], stdout=subprocess.PIPE, text=True)
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 15)
        assert ready and proc.stdout.readline().startswith("ready"), "rig process did not start"
        rig = wait_for_rigs(agent, "lab", ["heli7"], timeout=10)["heli7"]
        assert rig.meta["rate_hz"] == 250.0 and rig.meta["driver"] == "child"

        gone = threading.Event()
        alive = threading.Event()

        def on_change(sample: zenoh.Sample) -> None:
            (alive if sample.kind == zenoh.SampleKind.PUT else gone).set()

        with agent.liveliness().declare_subscriber(rig_key("lab", "heli7"), on_change, history=True):
            assert alive.wait(5)
            t_kill = time.monotonic()
            os.kill(proc.pid, signal.SIGKILL)
            assert gone.wait(5), "liveliness token still there 5 s after SIGKILL"
            latency = time.monotonic() - t_kill
        assert latency < 2.0
        assert list_rigs(agent, "lab", timeout=0.5) == []
        assert proc.wait(timeout=5) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=5)
