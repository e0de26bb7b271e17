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
from test_bus_forgery import lab  # noqa: F401  (the secured router fixture)
from test_export import run_folder
from waits import wait_declared, wait_until

from fleet import wire
from fleet.bus.events import (MAX_AIRBORNE, MAX_EVENT, MAX_ROWS, AirborneEvent, EventError, SafetyEvent, decode_event,
                               event_payload)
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
        wait_declared(ctl, rig, f"helilab/{exp.name}/heli1/state")  # the recorder's and tap's subscriptions are known
        rig.put(f"helilab/{exp.name}/heli1/log", FORGED_TEXT)
        key = f"helilab/{exp.name}/heli1/event"
        rig.put(key, sample(event("heli2"), "heli2", 1))  # header for heli2 on heli1's key
        rig.put(key, sample(event("heli2"), "heli1", 0))  # header for heli1, document for heli2
        rig.put(f"helilab/{exp.name}/heli2/event", sample(event("heli2"), "heli2", 1))  # not its key: the router
        rig.put(key, sample(event("heli1", landed=False, output=3.0), "heli1", 0))  # genuine
        wait_until(lambda: "heli1" in recorder.events, 10, "heli1's genuine event recorded", 0.02,
                   lambda: f"events {recorder.events}")
        wait_until(lambda: recorder.drops.total >= 2, 10, "2 forged events dropped", 0.02,
                   lambda: f"counts {recorder.drops.counts}")
        assert set(recorder.events) == {"heli1"}
        assert recorder.events["heli1"]["safe_state"]["output"] == 3.0
        assert recorder.drops.counts == {"header-index": 1, "header-vehicle": 1}, recorder.drops.counts
        wait_until(lambda: (exp.name, "heli1") in tap.vehicles and tap.vehicles[(exp.name, "heli1")].safe is not None,
                   10, "heli1's safe state in the dashboard's tap", 0.02)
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


def airborne(vehicle: str, rows: int = 5, **fields) -> dict:
    """An ``airborne`` document: a take-off of ``rows`` rows [t, elevation deg, V_f, V_b] from -27.5 deg."""
    trajectory = [[round(0.1 * k, 3), -27.5 + k, 0.7, 0.7] for k in range(rows)]
    return {"kind": "airborne", "vehicle": vehicle, "airborne": True, "tick": 580, "ascent_s": 2.9, "rest": -27.5,
            "trim": 0.0, "trajectory": trajectory, **fields}


def raw_event(document: dict | str, vehicle: str, index: int) -> bytes:
    """An EVENT message carrying ``document`` (JSON, or text as it is) whose header names ``vehicle``."""
    raw = (document if isinstance(document, str) else json.dumps(document)).encode()
    words = np.frombuffer(raw + bytes(-len(raw) % 8), "<f8")
    return wire.encode_fields(wire.Kind.EVENT, words, index, wire.vehicle_hash(vehicle), 1, 0, 0.0, 0)


def test_airborne_events_are_checked_against_their_schema_and_their_own_bound():
    good = raw_event(airborne("heli1"), "heli1", 0)
    told = decode_event(wire.decode(good), "heli1", 0)
    assert isinstance(told, AirborneEvent) and told.trajectory[1] == [0.1, -26.5, 0.7, 0.7]
    padded = json.dumps(airborne("heli1")) + " " * (MAX_EVENT + 100)  # over the safety events' bound, not its own
    assert decode_event(wire.decode(raw_event(padded, "heli1", 0)), "heli1", 0).airborne
    bad = {
        "schema": [airborne("heli1", rows=MAX_ROWS + 1),  # too many rows
                   airborne("heli1", trajectory=[[0.0, -27.5]]),  # a row without inputs
                   airborne("heli1", trajectory=[[0.0] * 19]),  # more inputs than any vehicle's
                   airborne("heli1", trajectory=[[0.0, float("nan"), 0.7, 0.7]]),  # not finite
                   airborne("heli1", trajectory="[[0, -27.5, 0.7, 0.7]]"),  # not a list
                   airborne("heli1", tick=-1), airborne("heli1", ascent_s=-2.9), airborne("heli1", airborne="yes!"),
                   airborne("heli1", failure="x" * 501), airborne("heli1", rows=2, trim=float("inf")),
                   airborne("heli1", extra=1), airborne("heli1", kind="takeoff"), {"kind": "airborne"},
                   "[" * 5000 + "]" * 5000],  # nested past the parser's recursion limit
        "oversized": [json.dumps(airborne("heli1")) + " " * MAX_AIRBORNE,  # over its own bound
                      json.dumps(event_doc := event("heli1").model_dump(exclude_none=True)) + " " * MAX_EVENT],
        "header-vehicle": [airborne("heli2")],
    }
    assert event_doc["kind"] == "safe_state"
    for reason, documents in bad.items():
        for doc in documents:
            with pytest.raises(EventError) as caught:
                decode_event(wire.decode(raw_event(doc, "heli1", 0)), "heli1", 0)
            assert caught.value.reason == reason, (reason, str(doc)[:80], caught.value)
    # the bound holds every document the schema admits (a rig never has to thin what it tells)
    widest = -1.2345678901234567e-300
    largest = AirborneEvent(**airborne("\x01" * 64, tick=10**9, ascent_s=-widest, rest=widest, trim=widest,
                                       trajectory=[[widest] * 18] * MAX_ROWS, failure="\x01" * 500))
    assert MAX_EVENT < 8 * event_payload(largest).size <= MAX_AIRBORNE
    with pytest.raises(ValueError):
        AirborneEvent(**airborne("heli1", tick=10**9 + 1))


def test_a_rig_cannot_forge_another_vehicle_s_take_off(lab, tmp_path):  # noqa: F811
    """rig1 (heli1's identity) tells heli2's take-off: as the old log text on its own log key, and as
    airborne events on its own event key naming heli2 in the header or the document. The recorder keeps
    heli1's genuine take-off only, counts each forgery, and the supervisor's take-off log holds only it."""
    from fleet.bus.supervisor import BusPlan, Supervisor

    exp, _, _, sessions = lab
    prep = prepare(exp)
    rig, ctl = sessions["rig"], sessions["controller"]
    recorder = Recorder(ctl, exp.name, exp, [m.x0 for m in prep.models], tmp_path / "rec", {"fleet": exp.name})
    supervisor = Supervisor(exp, "serial", np.zeros((2, 6)), prep.models, BusPlan(), tmp_path / "sup")
    logs = ctl.declare_subscriber(f"helilab/{exp.name}/*/log", supervisor._on_log)
    tap = BusTap(ctl, exp.name)
    key = f"helilab/{exp.name}/heli1/event"
    try:
        first = raw_event(airborne("heli1", rows=3), "heli1", 0)
        wait_until(lambda: rig.put(key, first) or "heli1" in recorder.take_offs, 10, "the recorder hearing heli1", 0.02)
        forged = airborne("heli2", rows=8, trajectory=[[0.1 * k, 40.0, 4.5, 4.5] for k in range(8)])
        old_text = f"info: rig heli2: airborne: {json.dumps(forged)}"
        rig.put(f"helilab/{exp.name}/heli1/log", old_text)  # the text the supervisor used to parse
        rig.put(key, raw_event(forged, "heli2", 1))  # header for heli2 on heli1's key
        crc = raw_event(forged, "heli2", 0)  # heli1's index, heli2's CRC
        rig.put(key, crc)
        rig.put(key, raw_event(forged, "heli1", 0))  # header for heli1, document for heli2
        rig.put(f"helilab/{exp.name}/heli2/event", raw_event(forged, "heli2", 1))  # not its key: the router
        rig.put(key, raw_event(airborne("heli1", rows=MAX_ROWS + 1), "heli1", 0))  # malformed
        rig.put(key, raw_event(json.dumps(airborne("heli1")) + " " * MAX_AIRBORNE, "heli1", 0))  # oversized
        rig.put(key, raw_event(airborne("heli1", rows=6), "heli1", 0))  # genuine, the last
        wait_until(lambda: len(recorder.take_offs.get("heli1", {}).get("trajectory", ())) == 6, 10,
                   "heli1's 6 take-off rows recorded", 0.02, lambda: f"take-offs {recorder.take_offs}")
        wait_until(lambda: any("airborne: {" in line for line in supervisor.reasons), 10,
                   "the supervisor's airborne line", 0.02, lambda: f"reasons {supervisor.reasons}")
        assert set(recorder.take_offs) == {"heli1"} and recorder.events == {}
        assert recorder.drops.counts == {"header-index": 1, "header-crc": 1, "header-vehicle": 1, "schema": 1,
                                         "oversized": 1}, recorder.drops.counts
        log = recorder.log("completed", "", "lockstep")
        ascent = {v.id: {"ascent_s": 2.9, "airborne": True} for v in exp.vehicles}  # their AIRBORNE statuses
        recorder.log_take_off(log, ascent)
        assert log.meta["ascent"] == ascent and "safety_events" in log.meta and not log.meta["safety_events"]
        elevation = np.degrees(log.ascent.x[:, :, 0])
        told = ~np.isnan(elevation)
        assert told[:, 0].sum() == 6 and not told[:, 1:].any()  # heli2's forged climb is nowhere
        np.testing.assert_allclose(elevation[told[:, 0], 0], [-27.5 + k for k in range(6)])
        # the dashboard takes a genuine take-off without counting it as bad (only the malformed one)
        wait_until(lambda: tap.drops.counts.get("schema", 0) == 1, 10, "1 event dropped by its schema", 0.02,
                   lambda: f"counts {tap.drops.counts}")
        with tap.lock:
            assert tap.drops.counts["schema"] == 1 and all(v.safe is None for v in tap.vehicles.values())
    finally:
        tap.close()
        logs.undeclare()
        recorder.close()
