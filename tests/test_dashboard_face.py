"""What the dashboard's server tells the page, as a person reads it: log lines in words with wall-clock
times, a run folder's limits and length, metrics from its report, a fleet's phase; the live metrics are
fleet.report's own functions (tests/test_dashboard_replay.py compares them on a replayed run)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_export import run_folder

from fleet.dashboard.bus_tap import HISTORY, History, VehicleInfo
from fleet.dashboard.log_lines import clock, tidy
from fleet.dashboard.log_view import log_view
from fleet.report import l2, step_metrics


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return run_folder(tmp_path_factory.mktemp("face"), duration=2.0)


def test_log_lines_say_a_prefix_once_events_in_words_and_times_as_clock_times():
    wall = 1766052000.25
    line = tidy("rig heli1: rig heli1: landed (run completed), descent 0.42 s", wall)
    assert line == {"time": clock(wall), "text": "rig heli1: landed (run completed), descent 0.42 s"}
    event = tidy(json.dumps({"kind": "safe_state", "vehicle": "heli2", "reason": "run completed", "status": "DONE",
                             "landed": True, "descent_s": 0.4, "t_safe": 5.0}))
    assert event["text"] == "heli2: safe state (run completed, landed, descent 0.40 s)" and "{" not in event["text"]
    stamped = tidy(f"stop sent at {wall}")
    assert str(int(wall)) not in stamped["text"] and stamped["time"] == clock(wall) == stamped["text"][-8:]
    settings = tidy('info: rig heli1: host settings: {"affinity": "CPU 1", "timer_slack_ns": "0"}')
    assert settings["text"] == "info: rig heli1: host settings: affinity CPU 1, timer slack ns 0"


def test_a_run_folder_gives_limits_length_human_log_and_report_metrics(folder):
    state = log_view(folder)["state"]
    fleet = next(iter(state["fleets"].values()))
    assert fleet["duration"] == 2.0 and fleet["ticks"] == 2001 and fleet["phase"] == "finished"
    assert all(isinstance(line, dict) and set(line) == {"time", "text"} for line in fleet["log"])
    report = json.loads((folder / "report.json").read_text())
    for i, vehicle in enumerate(state["vehicles"].values()):
        assert vehicle["info"]["lower"] == [-5.0, -5.0] and vehicle["info"]["upper"] == [5.0, 5.0]  # named set
        assert "pitch" in vehicle["info"]["states"]
        assert vehicle["metrics"]["outputs"]["elevation"]["l2"] == report["errors"]["elevation"][i]
        assert vehicle["rate_hz"] == 1000.0
    frame = log_view(folder)["frames"][-1]
    assert all(len(f["x"]["last"]) == 6 for f in frame.values())  # the states, for the states chart


def test_history_metrics_are_the_report_functions_and_stay_bounded():
    info = VehicleInfo.from_meta({"type": "tandem3dof", "parameters": {}})
    t = np.arange(3001) * 1e-3
    c = np.where(t >= 1.0, np.radians(10.0), 0.0)
    z = c * (1 - np.exp(-np.clip(t - 1.0, 0, None) / 0.2))
    history = History()
    for k in range(0, t.size, 10):  # as truth messages come: batches of 10 rows
        history.add(t[k:k + 10], np.stack([z[k:k + 10], 0 * z[k:k + 10]], 1), np.stack([c[k:k + 10], 0 * c[k:k + 10]], 1))
    assert history.moved == 1.0
    got = history.metrics(info, history.moved)["outputs"]["elevation"]
    assert got["l2"] == l2(np.degrees(c - z), t)
    assert got["step_response"] == step_metrics(t, np.degrees(z), np.degrees(c), 1.0)
    for k in range(3 * HISTORY // 1000):  # far more rows than kept: bounded, newest kept
        history.add(t[-1] + (k + 1) + t[:1000], np.zeros((1000, 2)), np.zeros((1000, 2)))
    assert history.n <= HISTORY and history.t[history.n - 1] == pytest.approx(t[-1] + 3 * HISTORY // 1000 + t[999])
    history.add(t[:10], np.zeros((10, 2)), np.zeros((10, 2)))  # time went back: a new run
    assert history.n == 10
