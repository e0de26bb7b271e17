"""``fleet replay`` and the log's time axis: a crafted gap is refused before the replay connects, and a
replay waiting for its next tick, at any speed, stops within a second of SIGTERM."""

from __future__ import annotations

import io
import signal
import sys

import numpy as np
import pytest
from numpy.lib import format as npy

from crafted_runs import copy_run, limited_run, members, npy_bytes, write_npz
from procs import fleet_process, stop
from test_crafted_runs import env, real_run  # noqa: F401  (the module fixture)
from waits import wait_until


def with_times(source, target, t: np.ndarray):
    folder = copy_run(source, target)
    parts = members(source / "log.npz")
    assert npy.read_array(io.BytesIO(parts["t.npy"])).shape == t.shape
    write_npz(folder / "log.npz", {**parts, "t.npy": npy_bytes(t)})
    return folder


@pytest.mark.parametrize("gap", [1e9 - 10, 3600.0, 0.051])
def test_a_gap_in_the_time_axis_is_refused_before_connecting(real_run, tmp_path, gap):  # noqa: F811
    t = np.arange(401) / 200.0
    t[7:] += gap  # one step of gap + 5 ms (> 10 periods of 5 ms); the rest as recorded
    folder = with_times(real_run, tmp_path / "gap", t)
    argv = [sys.executable, "-m", "fleet.cli", "replay", str(folder), "--quiet", "--connect", "tcp/127.0.0.1:9"]
    done = limited_run(argv, tmp_path, env(tmp_path), timeout=60)
    assert done.code == 1 and not done.traceback, done.stderr[-3000:]
    assert f"{folder}/log.npz: t jumps by " in done.stderr, done.stderr[-3000:]
    assert " s from tick 6 to 7, more than 10 control periods of 0.005 s" in done.stderr, done.stderr[-3000:]
    assert done.stderr.strip().count("\n") == 0, done.stderr  # one line


@pytest.mark.bus
@pytest.mark.slow
def test_sigterm_stops_a_replay_waiting_for_its_next_tick(real_run, tmp_path, router_endpoint):  # noqa: F811
    """At --speed 1e-4 the 5 ms between ticks last 50 s: the replay must not sleep through SIGTERM."""
    from fleet.bus.keys import REPLAY
    from fleet.bus.session import open_client

    log, ticks = tmp_path / "replay.log", []
    with open_client([router_endpoint], timeout=30) as session:
        sub = session.declare_subscriber(f"{REPLAY}/slow-replay/heli1/state", lambda sample: ticks.append(sample))
        proc = fleet_process("replay", str(real_run), "--connect", router_endpoint, "--fleet", "slow-replay",
                             "--speed", "1e-4", "--quiet", log=log)
        try:
            wait_until(lambda: ticks, timeout=60, what="tick 0 on the bus")  # now waiting 50 s for tick 1
            proc.send_signal(signal.SIGTERM)
            wait_until(lambda: proc.poll() is not None, timeout=15, what="the replay's end after SIGTERM", period=0.05)
            assert proc.returncode == 0 and len(ticks) == 1, log.read_text()
            assert "speed 0.0001: 20,000.0 s a pass" in log.read_text()  # the start line says how long it lasts
        finally:
            stop(proc)
            sub.undeclare()
