"""The supervisor's status and log handlers on samples the wire format allows but that make no
sense (a status whose tick is inf or NaN, log text that is not UTF-8, floods of log text):
dropped and counted, never raised, and the run's log stays bounded. Real zenoh samples: one
session (no endpoints, scouting off) delivers its own puts to the handlers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from waits import wait_until

from fleet import wire
from fleet.bus import logbook
from fleet.bus.protocol import Role, Status
from fleet.bus.session import open_session
from fleet.bus.supervisor import BusPlan, Supervisor
from fleet.experiment import load_experiment
from fleet.pipeline import gains, prepare

pytestmark = pytest.mark.bus

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def wired(tmp_path):
    exp = load_experiment(ROOT / "experiments" / "liu2006_elevation_step.yaml")
    prep = prepare(exp)
    sup = Supervisor(exp, "serial", gains(exp, prep, "serial")[0], prep.models, BusPlan(), tmp_path)
    session = open_session(mode="peer")
    key = f"helilab/{exp.name}/heli2"
    subs = [session.declare_subscriber(f"{key}/status", sup._on_status),
            session.declare_subscriber(f"{key}/log", sup._on_log)]
    try:
        yield sup, session, key
    finally:
        for sub in subs:
            sub.undeclare()
        session.close()


def status(code: float, tick: float, role: float = Role.RIG) -> bytes:
    return wire.encode(wire.Message(wire.Kind.STATUS, np.array([code, tick, role]), vehicle=wire.FLEET_WIDE))


def test_bad_status_samples_are_dropped_and_counted(wired):
    sup, session, key = wired
    for bad in (status(Status.RUNNING, np.inf), status(Status.RUNNING, np.nan), status(np.nan, 3),
                status(Status.RUNNING, -1), status(99, 3), status(Status.RUNNING, 3, role=7)):
        session.put(f"{key}/status", bad)
    session.put(f"{key}/status", status(Status.RUNNING, 42))
    wait_until(lambda: ("heli2", Role.RIG) in sup.status, 10, "heli2's good status filed", 0.02)
    assert sup.status[("heli2", Role.RIG)] == (Status.RUNNING, 42)
    wait_until(lambda: sup.drops.total == 6, 10, "6 bad status samples dropped", 0.02,
               lambda: f"counts {sup.drops.counts}")
    assert sup.drops.counts == {"range": 6}


def test_log_text_that_is_not_utf8_is_dropped_and_floods_are_bounded(wired):
    sup, session, key = wired
    session.put(f"{key}/log", b"\xff\xfe not text \x80")
    session.put(f"{key}/log", "rig heli2: a reason".encode())
    big = "x" * 10_000
    for i in range(2000):  # 2000 lines of 10 kB: 20 MB that report.json would hold
        session.put(f"{key}/log", f"{i} {big}".encode())
    wait_until(lambda: sup.drops.counts.get("log-excess", 0) + len(sup.reasons) >= 2001, 30,
               "2001 log lines kept or counted", 0.02, lambda: f"counts {sup.drops.counts}, {len(sup.reasons)} kept")
    assert sup.reasons[0] == "rig heli2: a reason"
    assert sup.drops.counts["encoding"] == 1
    assert len(sup.reasons) <= logbook.VEHICLE_LINES
    assert sum(len(r.encode()) for r in sup.reasons) <= logbook.VEHICLE_BYTES
    assert all(len(r.encode()) <= logbook.LINE_BYTES + 40 for r in sup.reasons)
