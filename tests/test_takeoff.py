"""Take-off from rest (``initial: rest``): the in-process simulator and simulated rigs on the bus start at
the resting angle, climb to trim by the rig's own rate-limited regulator inside the envelope with the
experiment's integrators idle, and only then start the experiment's clock; the norms cover the
experiment's window only; a vehicle that moves at arming is refused; every run lands."""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from procs import safe_events
from waits import wait_until

from fleet.bus.drivers import SimDriver
from fleet.bus.safety import SafetyConfig, SafetySupervisor
from fleet.experiment import ExperimentError, resolve_experiment
from fleet.pipeline import prepare, run_strategy
from fleet.plots import build_run_figure
from fleet.ramp import rest_problem
from fleet.report import l2
from vehicles import get_type

ROOT = Path(__file__).resolve().parents[1]
BASE = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())
TANDEM = get_type("tandem3dof").safety_defaults
REST, RATE = TANDEM["rest"], TANDEM["descent_rate"]  # deg, deg/s (the ascent's default rate is the descent's)


def document(initial="rest", duration: float = 3.0, rate: float = 200.0, **extra) -> dict:
    doc = copy.deepcopy(BASE)
    doc["name"] = f"takeoff-{os.getpid()}-{int(time.monotonic() * 1e3) % 100000}"
    doc["design"]["strategies"] = ["serial"]
    doc["reference"] = {"elevation": [{"step": {"time": 0.5, "magnitude": 10.0}}]}
    doc["plant"] = {"noise": {"elevation": 0.01}, "seed": 5}
    doc["run"] = {"duration": duration, "control_rate": rate}
    if initial is not None:
        doc["initial"] = initial
    doc.update(extra)
    return doc


def test_the_simulation_takes_off_from_rest_before_the_clock_starts(tmp_path):
    exp = resolve_experiment(document(), tmp_path / "x.yaml")
    prep = prepare(exp)
    log, report = run_strategy(exp, prep, "serial", progress=False)
    assert report["status"] == "completed", report["message"]
    a = log.ascent
    assert a is not None and a.t.size and np.all(a.t < 0)  # before the experiment's clock
    Ts = exp.control_period
    for i in range(exp.N):
        rows = ~np.isnan(a.x[:, i, 0])
        elevation = np.degrees(a.x[rows, i, 0])
        assert elevation[0] == pytest.approx(REST, abs=1e-9)  # starts resting on the table
        # rate-limited: never faster than the ramp (plus the regulator's lag), inside the envelope
        assert np.max(np.abs(np.diff(elevation))) / Ts <= RATE * 1.25
        lo, hi = TANDEM["envelope"]["elevation"]
        assert lo <= elevation.min() and elevation.max() <= hi
        assert abs(np.degrees(log.x[0, i, 0])) <= TANDEM["airborne_tolerance"]  # airborne at tick 0
        # at least the ramp's time (27.5 deg at 15 deg/s) plus the airborne window
        assert a.seconds[i] >= abs(REST) / RATE
        print(f"MEASURED ascent (sim) {exp.vehicles[i].id}: {a.seconds[i]:.3f} s")
    np.testing.assert_array_equal(log.xi[0], 0.0)  # the integrators held until airborne
    assert log.t[0] == 0.0
    # the norms cover the experiment's window only: recomputed from the run's own rows
    e1 = l2(np.degrees(log.r[:, 0] - log.z[:, 0, 0]), log.t)
    assert report["errors"]["elevation"][0] == pytest.approx(e1, rel=1e-12)
    assert report["ascent"]["seconds"] == {v.id: pytest.approx(s) for v, s in zip(exp.vehicles, a.seconds)}
    # the figure shows the take-off (dotted, before t = 0)
    fig = build_run_figure(exp, "serial", log)
    labels = [ln.get_label() for ax in fig.axes for ln in ax.get_lines()]
    assert "heli1 take-off" in labels and "clock starts (airborne)" in labels
    assert min(ln.get_xdata()[0] for ax in fig.axes for ln in ax.get_lines() if ln.get_label() == "heli1 take-off") < 0


def test_the_take_off_is_per_vehicle_and_leaves_the_others_at_trim(tmp_path):
    doc = document(initial=None)
    doc["fleet"][1]["initial"] = "rest"
    exp = resolve_experiment(doc, tmp_path / "x.yaml")
    assert [v.at_rest for v in exp.vehicles] == [False, True, False]
    log, report = run_strategy(exp, prepare(exp), "serial", progress=False)
    assert report["status"] == "completed"
    assert log.ascent.seconds[0] == 0.0 and log.ascent.seconds[1] > 0
    assert np.isnan(log.ascent.x[:, 0, 0]).all()


def test_an_ascent_that_leaves_the_envelope_aborts_the_run(tmp_path):
    # an envelope the climb at 15 deg/s crosses: the elevation rate limited to 5 deg/s
    doc = document(backend={"type": "sim", "safety": {"envelope": {"elevation_rate": [-5, 5]}}})
    exp = resolve_experiment(doc, tmp_path / "x.yaml")
    log, report = run_strategy(exp, prepare(exp), "serial", progress=False)
    assert report["status"].startswith("aborted: take-off: heli1: ascent: envelope: elevation_rate"), report["status"]
    assert log.t.size == 0 and log.ascent.t.size > 0


def test_a_resting_angle_outside_the_envelope_is_refused_at_load(tmp_path):
    doc = document(backend={"type": "sim", "safety": {"rest": -45.0}})
    with pytest.raises(ExperimentError, match=r"backend\.safety\.rest: -45 is outside the elevation envelope"):
        resolve_experiment(doc, tmp_path / "x.yaml")


class Moving:
    """A driver whose vehicle still swings (elevation rate 10 deg/s), as a rig nudged by hand."""

    simulated = False
    absolute_angles = True

    def __init__(self, rate_deg: float, elevation_deg: float = REST):
        self.y = np.zeros(6)
        self.y[0], self.y[3] = np.radians(elevation_deg), np.radians(rate_deg)

    def read_sensors(self):
        return self.y.copy()


def test_a_moving_vehicle_is_not_armed(tmp_path):
    vt = get_type("tandem3dof")
    cfg = SafetyConfig.for_vehicle("tandem3dof")
    assert rest_problem(Moving(0.0), cfg, vt, 0.005, absolute=True) is None
    why = rest_problem(Moving(10.0), cfg, vt, 0.005, absolute=True)
    assert why and "not at rest: elevation_rate 10 deg/s" in why and "the vehicle moves" in why
    why = rest_problem(Moving(0.0, elevation_deg=5.0), cfg, vt, 0.005, absolute=True)
    assert why and "not at rest: elevation 5, the resting value is -27.5" in why
    # counters not yet zeroed (relative angles): only the rates are checked
    assert rest_problem(Moving(0.0, elevation_deg=5.0), cfg, vt, 0.005, absolute=False) is None


def test_a_rig_refuses_to_arm_a_vehicle_that_moves(tmp_path, local_bus):
    """Through the rig's own arming step: the simulated vehicle starts swinging at 20 deg/s."""
    from fleet.bus.flight import Flight
    from fleet.bus.takeoff import check_rest

    doc = document()
    doc["fleet"][0]["initial"] = "rest"
    exp = resolve_experiment(doc, tmp_path / "x.yaml")
    prep = prepare(exp)
    driver = SimDriver(exp, 0, prep.models[0])
    driver.open()
    safety = SafetySupervisor(SafetyConfig.for_vehicle("tandem3dof"), exp.vehicles[0].vtype, prep.models[0],
                              exp.control_period)

    node = FakeNode(exp, local_bus)
    flight = Flight(node, "heli1", 0, exp, driver, safety, realtime=False)
    assert check_rest(flight) is None  # resting on the table
    driver.x[3] = np.radians(20.0)
    driver.sensor = driver.sensing.sensor(driver.x, exp.control_period)
    assert "heli1: not at rest: elevation_rate 20 deg/s" in check_rest(flight)
    flight.release()


def airborne_events(out: Path) -> dict[str, dict]:
    """The rigs' ``airborne`` events (their take-off's outcome and trajectory) by vehicle."""
    events = {}
    for rig_log in (out / "bus").glob("*-rig.log"):
        for line in rig_log.read_text().splitlines():
            if line.startswith("{") and '"airborne"' in line:
                event = json.loads(line)
                events[event["vehicle"]] = event
    return events


def fly_from_rest(tmp_path: Path, mode: str, duration: float) -> tuple[dict, Path, dict]:
    """``fleet run`` of the fleet resting at start on the bus (``mode``, 200 Hz): (document, out folder,
    report), the run completed."""
    doc = document(duration=duration, rate=200.0, backend={"type": "bus", "mode": mode})
    path = tmp_path / "rest.yaml"
    path.write_text(yaml.safe_dump(doc))
    out = tmp_path / "out"
    run = subprocess.run([sys.executable, "-m", "fleet.cli", "run", str(path), "--out", str(out), "--quiet"],
                         capture_output=True, text=True, timeout=240)
    assert run.returncode == 0, run.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["status"] == "completed", report["message"]
    return doc, out, report


@pytest.mark.bus
@pytest.mark.slow
def test_a_realtime_bus_run_takes_off_hovers_until_start_and_lands(tmp_path):
    """Realtime: the rigs climb on the wall clock, hover until the START's tick 0, fly, land."""
    _, out, report = fly_from_rest(tmp_path, "realtime", 1.0)
    events = airborne_events(out)
    assert set(events) == {"heli1", "heli2", "heli3"} and all(e["airborne"] for e in events.values())
    for vid, seconds in report["ascent"]["seconds"].items():
        assert seconds == pytest.approx(events[vid]["ascent_s"])
        print(f"MEASURED ascent (bus realtime) {vid}: {seconds:.3f} s")
    with np.load(out / "log.npz") as log:
        assert np.all(np.abs(np.degrees(log["x"][0, :, 0])) < 2.0)  # tick 0 airborne near trim, not on the table
    assert all(e["landed"] for e in safe_events(out).values()) and len(safe_events(out)) == 3


@pytest.mark.bus
def test_a_lockstep_bus_run_takes_off_from_rest_completes_and_lands(tmp_path):
    """Simulated rigs resting at start (real processes on loopback): TAKEOFF, every rig AIRBORNE, START,
    the run completes exactly as the in-process simulation (take-off included), then every rig lands
    before its motors go off."""
    doc, out, report = fly_from_rest(tmp_path, "lockstep", 1.5)
    sim = dict(doc, backend="sim")
    exp = resolve_experiment(sim, tmp_path / "sim.yaml")
    sim_log, sim_report = run_strategy(exp, prepare(exp), "serial", progress=False)
    for k, errs in sim_report["errors"].items():
        np.testing.assert_allclose(report["errors"][k], errs, rtol=1e-9, atol=1e-12)
    assert report["ascent"]["seconds"] == {v.id: pytest.approx(s) for v, s in zip(exp.vehicles, sim_log.ascent.seconds)}
    with np.load(out / "log.npz") as log:
        np.testing.assert_array_equal(log["x"], sim_log.x)  # tick 0 on: the same flight, bit for bit
        # the take-off the rigs told: every 0.1 s at most, the same elevations as the simulation's
        t, elevation = log["ascent_t"], np.degrees(log["ascent_x"][:, :, 0])
        assert t.size and np.all(t < 0) and np.nanmin(elevation) == pytest.approx(REST, abs=0.01)
        for i in range(3):  # the rig tells what it measured (noise sigma 0.01 deg), the simulation logs the truth
            told = ~np.isnan(elevation[:, i])
            sim_rows = np.searchsorted(np.round(sim_log.ascent.t, 6), np.round(t[told], 6))
            np.testing.assert_allclose(elevation[told, i], np.degrees(sim_log.ascent.x[sim_rows, i, 0]), atol=0.06)
    airborne = airborne_events(out)
    assert set(airborne) == {"heli1", "heli2", "heli3"}
    for vid, event in airborne.items():
        assert event["airborne"] and event["rest"] == pytest.approx(REST, abs=0.1)
        assert event["trajectory"][0][1] == pytest.approx(REST, abs=0.1)
    events = safe_events(out)
    assert set(events) == {"heli1", "heli2", "heli3"}
    for vid, event in events.items():  # motors off only once landed
        assert event["reason"] == "run completed" and event["landed"], event
        assert event["output"] == pytest.approx(TANDEM["landing"], abs=1.0)
    # the recorder killed before it wrote anything: fleet report rebuilds from the chunks alone, events kept
    with np.load(out / "log.npz") as log:
        flown = {name: log[name] for name in log.files if name.startswith("ascent_")}
    (out / "log.npz").unlink()
    (out / "report.json").unlink()
    rebuild = subprocess.run([sys.executable, "-m", "fleet.cli", "report", str(out), "--quiet"], capture_output=True,
                             text=True, timeout=240)
    assert rebuild.returncode == 0, rebuild.stderr
    rebuilt = json.loads((out / "report.json").read_text())
    assert rebuilt["ascent"] == report["ascent"]
    for vid, kinds in report.get("safety_events", {}).items():  # (later ones may have come before the recorder closed)
        assert {k: rebuilt["safety_events"][vid][k] for k in kinds} == kinds
    assert {kind for kinds in rebuilt["safety_events"].values() for kind in kinds} == {"landing", "safe_state"}
    with np.load(out / "log.npz") as log:
        for name, values in flown.items():
            np.testing.assert_array_equal(log[name], values)


@pytest.fixture
def local_bus():
    """A real zenoh session (a peer with no endpoint: what it publishes reaches its own subscribers)."""
    from fleet.bus.session import open_session

    session = open_session()
    try:
        yield session
    finally:
        session.close()


class FakeNode:
    """What :func:`fleet.bus.takeoff.take_off` and a :class:`fleet.bus.flight.Flight` use of a rig process:
    its experiment, zenoh session (``session``, real), abort flag, statuses, log lines and control messages
    (a scripted queue); :attr:`events` collects the typed events its flights publish, decoded and checked
    as the recorder does (:func:`fleet.bus.events.read_event`)."""

    fleet = "f"

    def __init__(self, exp, session, controls=()):
        import threading

        from fleet.bus.events import EventError, read_event
        from fleet.bus.keys import vehicle_key
        from fleet.bus.origin import Origins
        from fleet.wire import decode

        self.exp, self.session, self.abort, self.abort_reason = exp, session, threading.Event(), "emergency stop"
        self.controls, self.statuses, self.lines, self.events = list(controls), [], [], []
        origins = Origins(self.fleet, [v.id for v in exp.vehicles], "event")

        def on_event(sample):
            try:
                self.events.append(read_event(str(sample.key_expr), decode(sample.payload.to_bytes()), origins))
            except EventError as exc:
                self.events.append(exc)

        self.sub = session.declare_subscriber(vehicle_key(self.fleet, "*", "event"), on_event)

    def say(self, text, vehicle=None):
        self.lines.append(text)

    def told(self, count: int, timeout: float = 10.0) -> list:
        """The events received once there are ``count`` (express samples arrive a moment after the put)."""
        wait_until(lambda: len(self.events) >= count, timeout, f"{count} events", 0.01,
                   lambda: f"got {list(self.events)}")
        return list(self.events)

    def together(self):
        import contextlib

        return contextlib.nullcontext()

    def status(self, code, tick=0, reason="", vehicles=None):
        self.statuses.append((code, tick, reason, tuple(vehicles or ())))

    def info(self, text, vehicle=None):
        self.lines.append(text)

    log = lambda self, vid, text: self.lines.append(text)  # noqa: E731

    def detach(self, flight):
        pass

    def watch_supervisor(self):
        class Sub:
            def undeclare(self):
                pass
        return Sub()

    def next_control(self, wanted, run, timeout, check=None):
        """As :meth:`fleet.bus.node.BusNode.next_control`: a wanted code of this run that passes ``check``
        (received now), or its ABORT."""
        from fleet.bus.protocol import Control

        while self.controls:
            code, number, extra = self.controls.pop(0)
            if code == Control.ABORT and number == run:
                return code, number, extra
            if code in wanted and number == run and not (check and check(code, extra, time.time())):
                return code, number, extra
        return None


def rig_flights(tmp_path, session, safety: dict | None = None, **backend):
    from fleet.bus.flight import Flight

    doc = document(backend={"type": "bus", **({"safety": safety} if safety else {})})
    exp = resolve_experiment(doc, tmp_path / "x.yaml")
    prep = prepare(exp)
    cfg = SafetyConfig.resolve(exp.vehicles[0].vtype, exp.backend.safety, "x")
    node = FakeNode(exp, session, backend.get("controls", ()))
    flights = []
    for i in range(exp.N):
        driver = SimDriver(exp, i, prep.models[i])
        driver.open()
        flights.append(Flight(node, exp.vehicles[i].id, i, exp, driver,
                              SafetySupervisor(cfg, exp.vehicles[i].vtype, prep.models[i], exp.control_period),
                              realtime=False))
    return node, flights


def land(flights):
    for f in flights:
        while not f.landed:
            f.step_landing()


def test_a_failed_take_off_lands_every_vehicle_before_the_motors_go_off(tmp_path, local_bus):
    from fleet.bus.events import AirborneEvent
    from fleet.bus.protocol import Status
    from fleet.bus.takeoff import take_off

    node, flights = rig_flights(tmp_path, local_bus, safety={"envelope": {"elevation_rate": [-5, 5]}})
    start, failure = take_off(node, flights, 7, wall_clock=False)
    assert start is None and "heli1: ascent: envelope: elevation_rate" in failure
    assert not any(code == Status.AIRBORNE for code, *_ in node.statuses)  # never told airborne
    # every vehicle tells its failed take-off as a typed event: its own failure, or the take-off's end
    events = node.told(3)
    assert all(isinstance(e, AirborneEvent) for e in events) and len(events) == 3, events
    told = {e.vehicle: e for e in events}
    assert not any(e.airborne for e in told.values())
    assert told["heli1"].failure.startswith("ascent: envelope: elevation_rate")
    assert all(e.failure.startswith("ascent: envelope: elevation_rate") for e in told.values())  # (climbing alike)
    assert told["heli1"].trajectory[0][1] == pytest.approx(REST, abs=0.1)
    for f in flights:
        f.start_landing(f"take-off: {failure}", 0, 6, Status.ABORTED)
    land(flights)
    for f in flights:
        assert f.landed and f.code == 6
        np.testing.assert_array_equal(f.driver.u, TANDEM["off_inputs"])  # motors off, once down


@pytest.mark.parametrize("controls, why", [
    ([], "no START within 30 s of being airborne"),
    ([(2, 8, np.array([0.0]))], "no START within"),  # a START of another run does not start this one
    ([(4, 7, np.array([]))], "aborted"),  # ABORT while hovering
])
def test_an_airborne_rig_without_its_start_lands(tmp_path, local_bus, controls, why):
    from fleet.bus.protocol import Control, Status
    from fleet.bus.takeoff import take_off

    node, flights = rig_flights(tmp_path, local_bus, controls=[(Control(c), n, e) for c, n, e in controls])
    start, failure = take_off(node, flights, 7, wall_clock=False)
    assert start is None and why in failure, failure
    assert [code for code, *_ in node.statuses] == [Status.AIRBORNE] * 3  # airborne first, then no start
    told = {e.vehicle: e for e in node.told(3) if e.airborne}
    assert {v: e.tick for v, e in told.items()} == {vids[0]: tick for _, tick, _, vids in node.statuses}
    for f in flights:
        f.start_landing(f"take-off: {failure}", 0, 6, Status.ABORTED)
    land(flights)
    assert all(f.landed for f in flights)


def test_an_abort_during_the_climb_stops_it(tmp_path, local_bus):
    from fleet.bus.takeoff import take_off

    node, flights = rig_flights(tmp_path, local_bus)
    node.abort.set()
    start, failure = take_off(node, flights, 7, wall_clock=False)
    assert start is None and "during the take-off" in failure
    assert flights[0].ascent.i == 0  # not one period flown
    assert [(e.airborne, e.failure, e.tick) for e in node.told(3)] == \
        [(False, "take-off ended: emergency stop during the take-off", 0)] * 3, node.lines


@pytest.mark.parametrize("told", [
    {"heli9": {"ascent_s": 1.0, "trajectory": [[0.0, -27.5, 0.7, 0.7]]}},  # no such vehicle
    {"heli1": {"ascent_s": 1.0, "trajectory": "[[0, -27.5, 0.7, 0.7]]"}},  # not a list
    {"heli1": {"ascent_s": 1.0, "trajectory": [[0.0, float("nan"), 0.7, 0.7]]}},  # not finite
    {"heli1": {"ascent_s": 1.0, "trajectory": [[0.0, -27.5, 0.7]]}},  # a row without every input
    {"heli1": {"ascent_s": 1.0, "trajectory": [[0.0, -27.5, 0.7, 0.7]] * 101}},  # too many rows
    {"heli1": {"ascent_s": 1.0, "trajectory": [[0.0, "x", 0.7, 0.7]]}},  # not numbers
    {"heli1": {"ascent_s": None, "trajectory": [[0.0, -27.5, 0.7, 0.7]]}},  # no duration
    {"heli1": ["not", "a", "mapping"]},
])
def test_a_take_off_told_over_the_bus_is_checked(tmp_path, told):
    """The trajectories rigs tell in their airborne events are untrusted: anything that does not fit the
    experiment's vehicles (their inputs) is left out."""
    from fleet.ramp import ascent_from_outcomes

    exp = resolve_experiment(document(), tmp_path / "x.yaml")
    assert ascent_from_outcomes(exp, told) is None


def test_a_batch_of_runs_takes_off_like_the_simulator(tmp_path):
    """Sweeps and tuning simulate in batches: a run at rest takes off there too (not from the table's
    angle straight into the experiment), the others still stacked."""
    from fleet.pipeline import gains
    from fleet.sweep.batch import Run, simulate_many

    runs, logs = [], []
    for initial in ("rest", None):
        exp = resolve_experiment(document(initial=initial), tmp_path / "x.yaml")
        prep = prepare(exp)
        K, laws = gains(exp, prep, "serial")
        runs.append(Run(exp, K, prep.aug.Ce, prep.aug.De, prep.models, laws))
        logs.append(run_strategy(exp, prep, "serial", progress=False)[0])
    batch = simulate_many(runs)
    for log, alone in zip(batch, logs):
        assert log.status == "completed"
        np.testing.assert_array_equal(log.x, alone.x)
    assert batch[0].ascent is not None and batch[0].ascent.seconds.min() > 0


def test_an_ascent_that_does_not_get_airborne_in_time_aborts(tmp_path):
    # 1e-4 deg of trim within 0.5 s of the ramp's end: the regulator does not settle that fast
    doc = document(backend={"type": "sim", "safety": {"airborne_tolerance": 1e-4, "settle": 0.5}})
    exp = resolve_experiment(doc, tmp_path / "x.yaml")
    log, report = run_strategy(exp, prepare(exp), "serial", progress=False)
    assert report["status"].startswith("aborted: take-off: heli1: ascent: not airborne 2.3"), report["status"]
    assert "trim 0" in report["status"]


def test_a_rebuilt_report_and_log_keep_the_take_off(tmp_path):
    """``fleet report DIR`` reads the take-off's arrays back from log.npz (bounded like the others):
    the rebuilt report keeps its ``ascent`` section and the rewritten log its ``ascent_*`` arrays."""
    (tmp_path / "x.yaml").write_text(yaml.safe_dump(document(duration=1.0)))
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    for args in (["run", str(tmp_path / "x.yaml"), "--out", str(out), "--quiet"], ["report", str(out)]):
        done = subprocess.run([sys.executable, "-m", "fleet.cli", *args], capture_output=True, text=True, env=env,
                              timeout=300, check=False)
        assert done.returncode == 0, done.stderr
        if args[0] == "run":
            original = json.loads((out / "report.json").read_text())
            with np.load(out / "log.npz") as npz:
                flown = {name: npz[name] for name in npz.files if name.startswith("ascent_")}
    rebuilt = json.loads((out / "report.json").read_text())
    assert original["ascent"]["seconds"] and rebuilt["ascent"] == original["ascent"]
    with np.load(out / "log.npz") as npz:
        assert sorted(flown) == ["ascent_s", "ascent_t", "ascent_u", "ascent_x", "ascent_z"]
        for name, values in flown.items():
            np.testing.assert_array_equal(npz[name], values)
