"""The dashboard shows a real ``fleet replay`` (key space ``helilab/@replay/...``) like a run,
marked as a replay, and its stop never sends a replay's fleet anything."""

from __future__ import annotations

import json
import threading

import pytest
from procs import fleet_process, stop
from test_export import run_folder
from waits import wait_until

from fleet.bus.session import open_client
from fleet.dashboard.bus_tap import BusTap

pytestmark = pytest.mark.bus



@pytest.mark.slow
def test_a_replay_is_shown_like_a_run_marked_replay_and_the_stop_skips_it(tmp_path, router_endpoint):
    out = run_folder(tmp_path, duration=3.0)
    with open_client([router_endpoint], timeout=30) as session:
        aborts: list[str] = []
        lock = threading.Lock()

        def on_abort(sample) -> None:
            with lock:
                aborts.append(str(sample.key_expr))

        sub = session.declare_subscriber("helilab/**", on_abort)  # every live key (no @replay: verbatim)
        tap = BusTap(session, "*", rate=30)
        tap.start()
        proc = fleet_process("replay", str(out), "--connect", router_endpoint, "--fleet", "demo", "--speed", "0.5", "--quiet",
                             log=tmp_path / "replay.log")
        try:
            key = "@replay/demo/heli1"

            def shown():
                frames, _ = tap.since(0)
                vehicle = tap.state.get("vehicles", {}).get(key)
                return vehicle if vehicle and vehicle["info"] and any(key in f for f in frames) else None

            vehicle = wait_until(shown, 30, "the replay's heli1 with its outputs and frames on the dashboard")
            assert vehicle["replay"] is True and "elevation" in vehicle["info"]["outputs"]
            wait_until(lambda: tap.state["fleets"]["@replay/demo"]["phase"] == "flying", 5, "the replay shown flying")
            fleet = wait_until(lambda: tap.state["fleets"].get("@replay/demo", {}).get("ticks") and
                               tap.state["fleets"]["@replay/demo"], 15, "the replay's run length (its config)")
            assert fleet["replay"] is True and fleet["name"] == "demo" and fleet["mode"] == "replay"
            assert {f"@replay/demo/heli{i}" for i in (1, 2, 3)} <= set(tap.state["vehicles"])
            rigs = wait_until(lambda: [r for r in tap.state["rigs"] if r["fleet"] == "@replay/demo"], 10,
                              "the replay's vehicles in the rigs listed")
            assert all(r["replay"] and r["driver"] == "replay" for r in rigs)
            metrics = wait_until(lambda: tap.state["vehicles"][key]["metrics"], 10, "live metrics of the replay")
            assert metrics["outputs"]["elevation"]["unit"] == "deg" and metrics["outputs"]["elevation"]["l2"] >= 0

            result = tap.stop()  # a replay flies nothing: the stop sends it nothing and does not break
            assert result == {"sent": [], "failed": [], "skipped": ["@replay/demo"]}
            with lock:
                assert not [k for k in aborts if k.endswith("/abort")]
            assert proc.wait(timeout=30) == 0, (tmp_path / "replay.log").read_text()
            wait_until(lambda: tap.state["fleets"]["@replay/demo"]["phase"] == "finished", 10,
                       "the replay shown finished once its rows stop")
            # the live metrics are fleet.report's: over the whole replayed run, report.json's numbers
            report = json.loads((out / "report.json").read_text())
            for i, vid in enumerate(["heli1", "heli2", "heli3"]):
                live = wait_until(lambda vid=vid: (m := tap.state["vehicles"][f"@replay/demo/{vid}"]["metrics"])
                                  and m["until"] >= report["duration"] - 1e-9 and m, 10, "metrics of the whole run")
                assert live["since"] == 0.0
                got = live["outputs"]["elevation"]
                assert got["l2"] == pytest.approx(report["errors"]["elevation"][i], rel=1e-6)
                want = report["vehicles"][i]["outputs"]["elevation"]["step_response"]
                assert got["step_response"]["basis"] == want["basis"] == "step"
                for name in ("rise_time", "overshoot_percent", "settling_time"):
                    assert got["step_response"][name] == pytest.approx(want[name], rel=1e-6, abs=1e-9)
        finally:
            stop(proc)
            tap.close()
            sub.undeclare()
