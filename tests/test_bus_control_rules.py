"""Control messages checked against physics and role, with a real rig process on a real router.

A monitor (or anyone on an open bus) sends START with a start time an hour ahead: the rig ignores it
(counted, told to the run's log) and keeps waiting for a START near now, so it never sleeps through
ABORT or SIGTERM; the fleet's ``abort`` key carries ABORT and nothing else. Measured: the time from
ABORT (on the abort key) or SIGTERM to the rig's ABORTED status, printed by the test.
"""

from __future__ import annotations

import os
import random
import signal
import time

import numpy as np
import pytest
import zenoh
from procs import fleet_process, stop
from test_export import run_folder
from test_replay_isolation import Watch, control, send, start_rigs

from fleet import wire
from fleet.bus.protocol import Control, Status, config_parts, start_problem, start_window
from fleet.bus.session import free_tcp_port, open_client, tcp_endpoint
from fleet.output import resolved_document

BOUND = 1.0  # s from ABORT or SIGTERM to the rig's ABORTED status, on a loaded 2-core host


def test_a_start_time_must_lie_near_now():
    Ts = 0.01
    lo, hi = start_window(Ts)
    now = 1.7e9
    assert start_problem(np.array([now]), now, Ts) == "" and start_problem(np.array([now + 1.0]), now, Ts) == ""
    assert lo <= -0.5 and 1.5 <= hi <= 1.6
    for bad in (now + 3600.0, now - 60.0, np.inf, np.nan):
        assert "start time" in start_problem(np.array([bad]), now, Ts)
    assert "start time" in start_problem(np.array([]), now, Ts)
    assert start_window(1.0) == (-5.0, 6.0)  # a slow loop: 5 periods of slack


@pytest.fixture
def armed_rig(tmp_path):
    """A router, ``fleet rig --id heli1`` and this test as its supervisor, the rig ARMED for a realtime run.
    Yields (control publisher, abort publisher, watch, rig process, run number)."""
    endpoint = tcp_endpoint(free_tcp_port())
    router = fleet_process("router", "--listen", endpoint, log=tmp_path / "router.log")
    out = run_folder(tmp_path, duration=0.5)
    fleet = "lab-ctl"
    exp, rig = start_rigs(tmp_path, endpoint, out, fleet, ["heli1"])
    run = random.randrange(1, 2**31)
    document = resolved_document(exp)

    def on_config(query: zenoh.Query) -> None:
        for part in config_parts({"run": run, "mode": "realtime", "strategy": "serial", "experiment": document,
                                  "vehicle": 0, "host_tuning": False, "bundles": {}}):
            query.reply(f"helilab/{fleet}/heli1/config", part)

    try:
        with open_client([endpoint], timeout=30) as session:
            watch = Watch(session, fleet, ["heli1"])
            queryable = session.declare_queryable(f"helilab/{fleet}/*/config", on_config)
            token = session.liveliness().declare_token(f"helilab/{fleet}/control")
            ctl, abort = control(session, fleet), session.declare_publisher(f"helilab/{fleet}/abort")
            watch.wait(lambda w: w.status["heli1"], 60, "heli1's status", lambda: (tmp_path / "rig.log").read_text())
            send(ctl, Control.ARM, run)
            watch.wait(lambda w: Status.ARMED in w.status["heli1"], 30, "heli1 armed",
                       lambda: (tmp_path / "rig.log").read_text())
            yield ctl, abort, watch, rig, run
            watch.close()
            token.undeclare()
            queryable.undeclare()
    finally:
        stop(rig)
        stop(router)


def wedge(ctl, abort, watch: Watch, run: int) -> None:
    """What a monitor could send: a START an hour ahead on control, a START on the abort key. The rig
    takes control messages in the order they come; a second START an hour ahead sent after the others
    is the marker: once it is told ignored, the abort key's START was not obeyed (it would have
    made the rig RUNNING, and its status, before the marker was read)."""
    send(ctl, Control.START, run, time.time() + 3600.0)
    send(abort, Control.START, run, time.time())
    send(ctl, Control.START, run, time.time() + 3600.0)
    watch.wait(lambda w: sum("ignored START" in line for line in w.logs) >= 2, 30.0, "2 STARTs told ignored",
               lambda: f"logs {watch.logs}")
    with watch.lock:
        assert Status.RUNNING not in watch.status["heli1"], watch.status


def aborted_after(watch: Watch, t0: float) -> float:
    watch.wait(lambda w: Status.ABORTED in w.status["heli1"], 10.0, "heli1 aborted", lambda: f"status {watch.status}")
    return time.monotonic() - t0


@pytest.mark.bus
@pytest.mark.slow
def test_a_rig_ignores_a_start_an_hour_ahead_and_obeys_abort_on_the_abort_key(armed_rig):
    ctl, abort, watch, rig, run = armed_rig
    wedge(ctl, abort, watch, run)
    t0 = time.monotonic()
    send(abort, Control.ABORT, 0)  # a monitor that never saw the run number: still obeyed once armed
    took = aborted_after(watch, t0)
    print(f"ABORT on the abort key -> ABORTED (waiting for START): {took * 1e3:.0f} ms")
    assert took < BOUND
    assert rig.wait(timeout=10) == 4  # --once: the run aborted before START


@pytest.mark.bus
@pytest.mark.slow
def test_a_rig_obeys_sigterm_while_waiting_for_start(armed_rig):
    ctl, abort, watch, rig, run = armed_rig
    wedge(ctl, abort, watch, run)
    t0 = time.monotonic()
    os.kill(rig.pid, signal.SIGTERM)
    took = aborted_after(watch, t0)
    rig.wait(timeout=10)
    print(f"SIGTERM -> ABORTED (waiting for START): {took * 1e3:.0f} ms; exited after {time.monotonic() - t0:.2f} s")
    assert took < BOUND


@pytest.mark.bus
@pytest.mark.slow
def test_a_rig_obeys_abort_during_the_lead_before_tick_0(armed_rig):
    """A valid realtime START 1.4 s ahead (within the window): ABORT in the lead ends the wait at once."""
    ctl, abort, watch, rig, run = armed_rig
    send(ctl, Control.START, run, time.time() + 1.4)
    watch.wait(lambda w: Status.RUNNING in w.status["heli1"], 5.0, "heli1 running", lambda: f"status {watch.status}")
    t0 = time.monotonic()
    send(abort, Control.ABORT, run)
    took = aborted_after(watch, t0)
    print(f"ABORT -> ABORTED (in the lead before tick 0): {took * 1e3:.0f} ms")
    assert took < BOUND and time.monotonic() - t0 < 1.2
    msg = wire.Message(wire.Kind.CONTROL, np.array([float(Control.ABORT), float(run)]))
    assert wire.decode(wire.encode(msg)).payload[0] == Control.ABORT  # the encoding a monitor sends
