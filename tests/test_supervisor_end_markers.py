"""The supervisor ends a bus run on end-of-run markers, not on a fixed pause: each rig's final status
(DONE after its last row, ABORTED/ERROR at tick k after the rows before k) tells how many rows it sent,
and the log is built once the recorder holds them all, or at a deadline."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest

from fleet.bus.protocol import Role, Status
from fleet.truth import TruthTable
from fleet.bus.supervisor import BusPlan, Supervisor
from fleet.experiment import load_experiment

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def supervised(tmp_path):
    exp = load_experiment(ROOT / "experiments" / "liu2006_elevation_step.yaml")
    sup = Supervisor(exp, "serial", None, [], BusPlan(), tmp_path)
    table = TruthTable(exp, [np.zeros(v.vtype.n) for v in exp.vehicles])
    return sup, table, [v.id for v in exp.vehicles]


def later(delay: float, action) -> threading.Thread:
    thread = threading.Thread(target=lambda: (time.sleep(delay), action()), daemon=True)
    thread.start()
    return thread


def test_rows_that_arrive_after_the_final_status_are_waited_for(supervised):
    sup, table, ids = supervised
    for i, vid in enumerate(ids):  # every rig aborted at tick 40 (rows 0..39 sent before the status)
        sup.status[(vid, Role.RIG)] = (Status.ABORTED, 40)
        table.have_truth[:39, i] = True
    rows = later(0.5, lambda: table.have_truth.__setitem__((slice(39, 40), slice(None)), True))
    t0 = time.monotonic()
    assert sup.wait_final_samples(table, ids, timeout=10.0)
    waited = time.monotonic() - t0
    rows.join()
    assert 0.45 < waited < 5.0  # until the last marked row came (a fixed 0.2 s pause would have lost it)
    assert table.progress() == 40


def test_a_completed_rig_is_waited_for_until_every_row_and_a_silent_rig_until_the_deadline(supervised):
    sup, table, ids = supervised
    sup.status[(ids[0], Role.RIG)] = (Status.DONE, table.ticks - 1)
    table.have_truth[: table.ticks - 1, 0] = True  # the last row is missing
    for vid in ids[1:]:  # the others ended and sent nothing more
        sup.status[(vid, Role.RIG)] = (Status.ABORTED, 0)
    t0 = time.monotonic()
    assert not sup.wait_final_samples(table, ids, timeout=0.3)
    assert 0.3 <= time.monotonic() - t0 < 2.0
    table.have_truth[:, 0] = True
    assert sup.wait_final_samples(table, ids, timeout=0.3)

    del sup.status[(ids[1], Role.RIG)]  # no final status yet: waited for, until it has left the bus
    assert not sup.wait_final_samples(table, ids, timeout=0.2)
    sup.left.append((ids[1], time.monotonic()))
    t0 = time.monotonic()
    assert sup.wait_final_samples(table, ids, timeout=5.0) and time.monotonic() - t0 < 1.0
