"""Typed safety events (``helilab/<fleet>/<vehicle>/event``): a rig speaks only for its own vehicle.

rig1 (heli1's rig identity on a secured router with ``acl.rigs``) tries to forge heli2's safe state:
through log text on its own ``heli1/log`` key (what used to be parsed back), and through events on
its own ``heli1/event`` key whose header or document names heli2. The recorder and the dashboard
keep only heli1's genuine event; a report whose log lines carry such text shows no event for heli2.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_bus_forgery import lab, wait  # noqa: F401  (the secured router fixture)
from test_export import run_folder

from fleet.bus import wire
from fleet.bus.events import MAX_EVENT, EventError, SafetyEvent, decode_event, event_payload
from fleet.bus.recorder import Recorder
from fleet.dashboard.bus_tap import BusTap
from fleet.dashboard.log_view import state
from fleet.pipeline import prepare
from fleet.runfolder import read_run

pytestmark = pytest.mark.bus

FORGED_TEXT = 'rig heli2: safe state reached: {"event": "safe_state", "vehicle": "heli2", "landed": false, ' \
    '"output": 44.0, "reason": "forged"}'


def event(vehicle: str, **fields) -> SafetyEvent:
    return SafetyEvent(**{"kind": "safe_state", "vehicle": vehicle, "reason": "run completed", "status": "DONE",
                          "tick": 10, "code": 0, "t_trigger": 1.0, "t_safe": 2.0, "landed": True, "descent_s": 1.0,
                          **fields})


def sample(ev: SafetyEvent, vehicle: str, index: int) -> bytes:
    """An EVENT message carrying ``ev`` whose header names ``vehicle`` (index and CRC)."""
    return wire.encode_fields(wire.Kind.EVENT, event_payload(ev), index, wire.vehicle_hash(vehicle), 1, ev.tick, 0.0, 0)


def test_a_rig_cannot_forge_another_vehicle_s_safety_event(lab, tmp_path):  # noqa: F811
    exp, _, _, sessions = lab
    prep = prepare(exp)
    rig, ctl = sessions["rig"], sessions["controller"]
    recorder = Recorder(ctl, exp.name, exp, [m.x0 for m in prep.models], tmp_path / "rec", {"fleet": exp.name})
    tap = BusTap(ctl, exp.name)
    try:
        wait(lambda: False, 0.3)  # the subscriptions reach the router
        rig.put(f"helilab/{exp.name}/heli1/log", FORGED_TEXT)
        key = f"helilab/{exp.name}/heli1/event"
        rig.put(key, sample(event("heli2"), "heli2", 1))  # header for heli2 on heli1's key
        rig.put(key, sample(event("heli2"), "heli1", 0))  # header for heli1, document for heli2
        rig.put(f"helilab/{exp.name}/heli2/event", sample(event("heli2"), "heli2", 1))  # not its key: the router
        rig.put(key, sample(event("heli1", landed=False, output=3.0), "heli1", 0))  # genuine
        assert wait(lambda: "heli1" in recorder.events), recorder.events
        assert wait(lambda: recorder.drops.total >= 2), recorder.drops.counts
        assert set(recorder.events) == {"heli1"}
        assert recorder.events["heli1"]["safe_state"]["output"] == 3.0
        assert recorder.drops.counts == {"header-index": 1, "header-vehicle": 1}, recorder.drops.counts
        assert wait(lambda: (exp.name, "heli1") in tap.vehicles and tap.vehicles[(exp.name, "heli1")].safe is not None)
        with tap.lock:
            safe = {key: v.safe for key, v in tap.vehicles.items()}
        assert safe[(exp.name, "heli1")]["vehicle"] == "heli1" and safe[(exp.name, "heli1")]["landed"] is False
        assert safe.get((exp.name, "heli2")) is None
        log = recorder.log("completed", "", "lockstep")
        assert list(log.meta["safety_events"]) == ["heli1"]
    finally:
        tap.close()
        recorder.close()


def test_event_documents_are_checked_against_their_schema_and_bounded():
    good = sample(event("heli1"), "heli1", 0)
    assert decode_event(wire.decode(good), "heli1", 0).vehicle == "heli1"
    bad = [
        wire.encode_fields(wire.Kind.STATE, np.zeros(2), 0, wire.vehicle_hash("heli1"), 1, 0, 0.0, 0),  # not an event
        wire.encode_fields(wire.Kind.EVENT, np.frombuffer(b'{"kind": 1}\0\0\0\0\0', "<f8"), 0,
                           wire.vehicle_hash("heli1"), 1, 0, 0.0, 0),  # not the schema
        wire.encode_fields(wire.Kind.EVENT, np.frombuffer(b"\xff" * 16, "<f8"), 0, wire.vehicle_hash("heli1"), 1, 0,
                           0.0, 0),  # not UTF-8 JSON
        wire.encode_fields(wire.Kind.EVENT, np.frombuffer(b" " * (MAX_EVENT + 8), "<f8"), 0, wire.vehicle_hash("heli1"),
                           1, 0, 0.0, 0),  # too long
        good[:-16] + b'"' + bytes(15),  # a document cut short
    ]
    for raw in bad:
        with pytest.raises(EventError):
            decode_event(wire.decode(raw), "heli1", 0)
    with pytest.raises(EventError, match="header"):
        decode_event(wire.decode(good), "heli1", 2)
    with pytest.raises(ValueError):  # the schema bounds text and refuses unknown fields and NaN
        event("heli1", reason="x" * 501)
    with pytest.raises(ValueError):
        event("heli1", output=float("nan"))


def test_a_report_s_log_text_never_becomes_a_safety_event(tmp_path):
    """``fleet dashboard DIR`` takes safety events from the report's typed ``safety_events`` only."""
    out = run_folder(tmp_path, duration=0.1)
    report = json.loads((out / "report.json").read_text())
    report["bus_messages"] = [FORGED_TEXT]
    report["safety_events"] = {"heli1": {"safe_state": event("heli1").model_dump(exclude_none=True)}}
    (out / "report.json").write_text(json.dumps(report))
    vehicles = state(read_run(out))["vehicles"]
    by_id = {v["id"]: v for v in vehicles.values()}
    assert by_id["heli2"]["safe"] is None
    assert by_id["heli1"]["safe"]["vehicle"] == "heli1"


@settings(deadline=None, max_examples=300)
@given(st.one_of(st.binary(max_size=600), st.text(max_size=300).map(str.encode),
                 st.dictionaries(st.text(max_size=12), st.one_of(st.none(), st.integers(), st.floats(), st.text(max_size=20)),
                                 max_size=8).map(lambda d: json.dumps(d).encode())))
def test_any_payload_on_an_event_key_is_an_event_or_an_event_error(raw):
    words = np.frombuffer(raw + bytes(-len(raw) % 8), "<f8")
    msg = wire.decode(wire.encode_fields(wire.Kind.EVENT, words, 0, wire.vehicle_hash("heli1"), 1, 0, 0.0, 0))
    try:
        ev = decode_event(msg, "heli1", 0)
    except EventError:
        return
    assert ev.vehicle == "heli1"
