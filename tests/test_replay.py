"""``fleet replay``: a recorded run goes back on a real bus, sample for sample, at its recorded times."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest
import zenoh

from procs import fleet_process, stop
from waits import wait_until
from test_export import run_folder

from fleet import wire
from fleet.bus.keys import REPLAY
from fleet.bus.presence import announce_rig, list_rigs
from fleet.truth import truth_width
from fleet.bus.session import open_client


pytestmark = pytest.mark.bus


@pytest.mark.slow
def test_replay_republishes_every_tick_at_its_time(tmp_path, router_endpoint):
    out = run_folder(tmp_path, duration=1.0)
    with np.load(out / "log.npz") as data:
        log = {k: data[k] for k in data.files}
    meta = json.loads(str(log["meta"]))
    fleet = "replay-test"
    got: dict[str, list] = {}
    lock = threading.Lock()

    def on_sample(sample: zenoh.Sample) -> None:
        msg = wire.decode(sample.payload.to_bytes())
        with lock:
            got.setdefault(str(sample.key_expr).split("/", 3)[3], []).append((msg, time.time()))  # vehicle/topic

    with open_client([router_endpoint], timeout=30) as session:
        sub = session.declare_subscriber(f"{REPLAY}/{fleet}/**", on_sample)  # a replay's own key space
        proc = fleet_process("replay", str(out), "--connect", router_endpoint, "--fleet", fleet, "--speed", "2", "--quiet",
                             log=tmp_path / "replay.log")
        try:
            deadline = time.monotonic() + 60
            seen: list = []
            while time.monotonic() < deadline and proc.poll() is None:
                if len(seen) < len(meta["vehicles"]):  # while it plays, the replay is listed as rigs with
                    # metadata (driver replay); it announces them one after the other: poll until all are there
                    seen = [r for r in list_rigs(session, fleet, timeout=0.5, space=REPLAY) if r.meta]
                time.sleep(0.1)
            assert proc.wait(timeout=5) == 0, (tmp_path / "replay.log").read_text()
        finally:
            stop(proc)

        def ended() -> bool:  # each vehicle's DONE status (its end-of-run marker) and its last z
            with lock:
                return all(len(got.get(f"{vid}/z", [])) == log["t"].size
                           and any(int(m.payload[0]) == 3 for m, _ in got.get(f"{vid}/status", []))
                           for vid in meta["vehicles"])
        wait_until(ended, 10.0, "every vehicle's last tick and DONE status")
        sub.undeclare()
    assert sorted(r.vehicle for r in seen) == ["heli1", "heli2", "heli3"]
    assert {r.meta["driver"] for r in seen} == {"replay"} and seen[0].meta["type"] == "tandem3dof"
    assert all(r.meta["replay"] for r in seen)
    T = log["t"].size
    for i, vid in enumerate(meta["vehicles"]):
        z, cmd, state = got[f"{vid}/z"], got[f"{vid}/cmd"], got[f"{vid}/state"]
        assert len(z) == len(cmd) == len(state) == T
        assert [m.tick for m, _ in z] == list(range(T))
        np.testing.assert_array_equal([m.t_sim for m, _ in z], log["t"])
        np.testing.assert_array_equal(np.stack([m.payload for m, _ in z]), log["z"][:, i])
        np.testing.assert_array_equal(np.stack([m.payload for m, _ in state]), log["x"][:, i, :6])
        np.testing.assert_array_equal(np.stack([m.payload for m, _ in cmd]),
                                      np.concatenate([log["u"][:, i], log["c"][:, i], log["xi"][:, i]], axis=1))
        assert all(m.vehicle == i for m, _ in z)
        # recorded times at speed 2: tick k leaves start + t[k] / 2 (send stamps), give or take the host
        sent = np.array([m.t_wall_ns for m, _ in z]) * 1e-9
        schedule = sent[0] + (log["t"] - log["t"][0]) / 2
        assert np.all(np.diff(sent) >= 0)
        assert abs((sent[-1] - sent[0]) - log["t"][-1] / 2) < 0.2
        assert np.percentile(sent - schedule, 50) < 0.02
        truth = np.concatenate([m.payload.reshape(-1, truth_width(6, 2, 2)) for m, _ in got[f"{vid}/truth"]])
        assert got[f"{vid}/truth"][0][0].tick == 0 and truth.shape[0] == T
        np.testing.assert_array_equal(truth[:, :6], log["x"][:, i])
        np.testing.assert_array_equal(truth[:, -3:], 0.0)  # a simulation: no transport, no latency
        np.testing.assert_array_equal(truth[:, -4], -1.0)  # nor a board clock
        codes = [int(m.payload[0]) for m, _ in got[f"{vid}/status"]]
        assert codes[0] == 2 and codes[-1] == 3  # RUNNING, then DONE


@pytest.mark.slow
def test_replay_refuses_a_fleet_with_live_rigs(tmp_path, router_endpoint):
    out = run_folder(tmp_path, duration=0.1)
    fleet = "busy-fleet"
    with open_client([router_endpoint], timeout=30) as session, \
            announce_rig(session, fleet, "heli2", vehicle_type="tandem3dof", parameters={}, rate_hz=0, driver="sim"):
        proc = fleet_process("replay", str(out), "--connect", router_endpoint, "--fleet", fleet, "--quiet",
                             log=tmp_path / "replay.log")
        try:
            code = proc.wait(timeout=60)
        finally:
            stop(proc)
    text = (tmp_path / "replay.log").read_text()
    assert code == 1 and "live rigs (heli2)" in text and "--fleet" in text and "Traceback" not in text


@pytest.mark.slow
def test_replay_refuses_a_fleet_with_a_run_in_progress(tmp_path, router_endpoint):
    """A supervisor's token on the fleet's control key (a run armed or flying, its rigs maybe still
    joining): the replay refuses, naming the way out."""
    out = run_folder(tmp_path, duration=0.1)
    fleet = "running-fleet"
    with open_client([router_endpoint], timeout=30) as session:
        token = session.liveliness().declare_token(f"helilab/{fleet}/control")
        proc = fleet_process("replay", str(out), "--connect", router_endpoint, "--fleet", fleet, "--quiet",
                             log=tmp_path / "replay.log")
        try:
            code = proc.wait(timeout=60)
        finally:
            stop(proc)
            token.undeclare()
    text = (tmp_path / "replay.log").read_text()
    assert code == 1 and "run in progress" in text and "--fleet" in text and "Traceback" not in text, text
