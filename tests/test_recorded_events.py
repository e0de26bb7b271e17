"""``fleet report DIR`` rebuilt from ``bus/truth.chunks`` keeps the typed events a bus run's report
has (``safety_events``; the take-off: ``ascent``, the ``ascent_*`` arrays), and checks every recorded
event again as on receipt: a record of the chunk file is as untrusted as a sample from the bus."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from test_bus_events import airborne, event, raw_event, sample
from test_export import run_folder

from fleet import wire
from fleet.bus.recorder import MAX_EVENTS
from fleet.chunks import record
from fleet.cli import main
from fleet.truth import TRUTH_TAIL


@pytest.fixture(scope="module")
def flown(tmp_path_factory) -> Path:
    """One short simulation's run folder (the truth rows of the crafted bus folders)."""
    return run_folder(tmp_path_factory.mktemp("flown"), duration=0.1)


@pytest.fixture
def bus_folder(flown, tmp_path):
    """A run folder as a crashed bus run leaves it: experiment.yaml, bus/run.json and bus/truth.chunks
    (the truth rows of a short simulation, then ``events``), no log.npz or report.json."""
    def make(events: list[bytes]) -> tuple[Path, list[str]]:
        out = tmp_path / "run"
        shutil.copytree(flown, out)
        return crashed(out, events)
    return make


def crashed(out: Path, events: list[bytes]) -> tuple[Path, list[str]]:
    """``out`` (a simulation's folder) as a bus run killed with ``events`` recorded after its rows; its vehicles."""
    with np.load(out / "log.npz") as log:
        a = {k: log[k] for k in ("x", "u", "c", "xi")}
        vehicles = json.loads(str(log["meta"]))["vehicles"]
    (out / "log.npz").unlink()
    (out / "report.json").unlink()
    (out / "bus").mkdir()
    (out / "bus" / "run.json").write_text(json.dumps({"mode": "lockstep", "strategy": "serial"}))
    records = []
    T = a["x"].shape[0]
    for i, vid in enumerate(vehicles):
        tail = np.tile([-1.0, 1e-3, 0.0, 0.0], (T, 1))
        assert tail.shape[1] == TRUTH_TAIL
        rows = np.concatenate([a["x"][:, i], a["u"][:, i], a["c"][:, i], a["xi"][:, i], tail], axis=1)
        records.append(wire.encode_fields(wire.Kind.STATE, rows.ravel(), i, wire.vehicle_hash(vid), 1, 0, 0.0, 0))
    (out / "bus" / "truth.chunks").write_bytes(b"".join(record(raw) for raw in records + events))
    return out, vehicles


def rebuilt(out: Path) -> dict:
    assert main(["report", str(out), "--quiet"]) == 0
    return json.loads((out / "report.json").read_text())


def test_a_report_rebuilt_from_the_chunks_keeps_the_typed_events(bus_folder):
    ids = ["heli1", "heli2", "heli3"]
    told = [raw_event(airborne(vid, rows=4), vid, i) for i, vid in enumerate(ids)]
    landing = [sample(event(vid, kind="landing", t_safe=None, landed=None, descent_s=None), vid, i)
               for i, vid in enumerate(ids)]
    safe = [sample(event(vid, output=-27.0 + i), vid, i) for i, vid in enumerate(ids)]
    out, vehicles = bus_folder(told + landing + safe)
    assert vehicles == ids
    report = rebuilt(out)
    assert report["status"] == "completed" and "bus_drops" not in report, report.get("bus_drops")
    assert set(report["safety_events"]) == set(ids)
    for i, vid in enumerate(ids):
        assert set(report["safety_events"][vid]) == {"landing", "safe_state"}
        assert report["safety_events"][vid]["safe_state"]["output"] == -27.0 + i
    period = 1.0 / yaml.safe_load((out / "experiment.yaml").read_text())["run"]["control_rate"]
    assert report["ascent"]["seconds"] == {vid: round(580 * period, 9) for vid in ids}  # the told periods
    with np.load(out / "log.npz") as log:
        assert json.loads(str(log["meta"]))["safety_events"] == report["safety_events"]
        elevation = np.degrees(log["ascent_x"][:, :, 0])
        np.testing.assert_allclose(elevation[~np.isnan(elevation[:, 0]), 0], [-27.5, -26.5, -25.5, -24.5])


def test_recorded_events_are_checked_again_and_bounded(bus_folder):
    """A crafted chunk file: events whose header speaks for another vehicle (CRC, index out of the
    fleet), whose document names another vehicle or breaks the schema, a kind that is neither truth nor
    event, and more than MAX_EVENTS events of one vehicle: each dropped and counted, none reported."""
    forged = event("heli2", output=44.0)
    hostile = [
        sample(forged, "heli2", 0),  # heli1's index, heli2's CRC
        sample(forged, "heli9", 9),  # no such vehicle
        sample(forged, "heli1", 0),  # heli1's header, heli2's document
        raw_event({"kind": "safe_state", "vehicle": "heli1"}, "heli1", 0),  # not the schema
        wire.encode_fields(wire.Kind.CMD, np.zeros(3), 0, wire.vehicle_hash("heli1"), 1, 0, 0.0, 0),
        *[sample(event("heli1", output=float(k)), "heli1", 0) for k in range(MAX_EVENTS + 3)],
    ]
    out, _ = bus_folder(hostile)
    report = rebuilt(out)
    assert set(report["safety_events"]) == {"heli1"}  # nothing for heli2, heli9
    assert report["safety_events"]["heli1"]["safe_state"]["output"] == MAX_EVENTS - 1  # the last one kept
    assert report["bus_drops"] == {"header-crc": 1, "kind": 2, "header-vehicle": 1, "schema": 1, "events": 3}
    assert "ascent" not in report
