"""A Quanser rig through the real command line (``fleet router``, ``fleet rig --driver quanser``,
``fleet run --backend bus --mode realtime``) on the stand-in board process (tests/quanser_standin): the
counters are zeroed at rest, the board paces the rig and readings are fresh after a stall, a SIGKILL of
the rig leaves the board's watchdog to put a Q8-USB's outputs at 0 V, and the next run on that board
flies. Every process is ended by its PID."""

from __future__ import annotations

import copy
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from procs import fleet_process, kill_pid, stop
from standin_board import RIG, ROOT, StandinBoard
from waits import wait_log

from fleet.truth import TruthTable, read_truth
from fleet.experiment import load_experiment

pytestmark = [pytest.mark.bus, pytest.mark.slow]

RATE = 200.0
WATCHDOG = 0.2  # s (QUARC models often use 0.1; this loaded test machine stalls processes for longer)
BASE = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())


def experiment(tmp: Path, endpoint: str, duration: float) -> Path:
    doc = copy.deepcopy(BASE)
    doc["name"] = f"qrig-{os.getpid()}-{int(time.monotonic() * 1e3) % 100000}"
    doc["fleet"] = doc["fleet"][:1]
    doc["design"]["strategies"] = ["serial"]
    doc["reference"] = {"elevation": [{"step": {"time": 0.5, "magnitude": 5.0}}]}
    doc["run"] = {"duration": duration, "control_rate": RATE}
    doc["backend"] = {"type": "bus", "mode": "realtime", "connect": [endpoint], "remote_rigs": ["heli1"],
                      "rig_timeout": 60, "safety": {"watchdog_time": 1.0}}
    path = tmp / "exp.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


class Lab:
    """A router, a board and the files of a rig: what a lab has before ``fleet run``."""

    def __init__(self, tmp: Path, initial_counts=(0, 0, 0)):
        from fleet.bus.session import free_tcp_port, tcp_endpoint
        from vehicles import get_type, load_param_set

        self.tmp = tmp
        vt = get_type("tandem3dof")
        self.params = load_param_set(vt.default_param_set, vt)
        self.board = StandinBoard(tmp, self.params, initial_counts=initial_counts)
        self.endpoint = tcp_endpoint(free_tcp_port())
        self.router = fleet_process("router", "--listen", self.endpoint, log=tmp / "router.log")
        (tmp / "heli1.yaml").write_text(yaml.safe_dump({"vehicle": "tandem3dof", "params": self.params}))
        (tmp / "rig.yaml").write_text(yaml.safe_dump({**RIG, "watchdog": WATCHDOG, "rate_filter": 0.01,
                                                      "safety": {"watchdog_time": 1.0}}))
        self.rigs: list[subprocess.Popen] = []

    def rig(self, fleet: str, log: str, env: dict | None = None) -> subprocess.Popen:
        with open(self.tmp / log, "w") as out:
            proc = subprocess.Popen([sys.executable, "-m", "fleet.cli", "rig", "--vehicle", "tandem3dof", "--id",
                                     "heli1", "--params", str(self.tmp / "heli1.yaml"), "--driver", "quanser",
                                     "--rig-config", str(self.tmp / "rig.yaml"), "--fleet", fleet, "--connect",
                                     self.endpoint, "--once"],
                                    stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                    env=env or self.board.env)
        self.rigs.append(proc)
        return proc

    def run(self, path: Path, out: str) -> subprocess.Popen:
        return subprocess.Popen([sys.executable, "-m", "fleet.cli", "run", str(path), "--out", str(self.tmp / out),
                                 "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def close(self) -> None:
        for proc in [*self.rigs, self.router]:
            stop(proc)
            kill_pid(proc.pid)
        self.board.stop()


@pytest.fixture
def lab(tmp_path):
    lab = Lab(tmp_path, initial_counts=(0, 0, 1500))  # the travel counter: the rig was turned by hand before
    yield lab
    lab.close()


def truth_table(path: Path, out: Path) -> TruthTable:
    exp = load_experiment(out / "experiment.yaml")
    table = TruthTable(exp, [np.zeros(6)])
    read_truth(out / "bus" / "truth.chunks", table)
    return table


def wait_running(lab: Lab, run: subprocess.Popen, since: int = 0, timeout: float = 120.0) -> None:
    """Until the rig writes non-zero outputs (it flies) after the board's write event ``since``."""
    def flying():
        assert run.poll() is None, run.communicate()[1]
        return any(any(v != 0.0 for v in e["volts"]) for e in lab.board.events("write")[since:])

    lab.board.wait_for(flying, timeout, "the rig flying")


def test_a_rig_zeroed_at_rest_flies_fresh_after_a_stall_and_its_board_drops_the_outputs_when_it_dies(lab):
    """One run with a 40 ms SIGSTOP of the rig, then a SIGKILL, then the next run on the same board."""
    path = experiment(lab.tmp, lab.endpoint, duration=6.0)
    fleet = yaml.safe_load(path.read_text())["name"]
    rig = lab.rig(fleet, "rig1.log")
    run = lab.run(path, "out1")
    try:
        wait_running(lab, run)
        time.sleep(1.5)
        t_stop = time.time()
        os.kill(rig.pid, signal.SIGSTOP)
        time.sleep(0.040)
        os.kill(rig.pid, signal.SIGCONT)
        out, err = run.communicate(timeout=240)
    finally:
        if run.poll() is None:
            run.kill()
    log = (lab.tmp / "rig1.log").read_text()
    assert run.returncode == 0, err + log
    rig.wait(timeout=30)

    # zeroed at rest: the first reading is the resting position, not the +1500 counts the travel counter had
    table = truth_table(path, lab.tmp / "out1")
    first = np.degrees(table.x[0, 0, :3])
    assert abs(first[0] - (-27.5)) < 0.2 and abs(first[1]) < 0.2 and abs(first[2]) < 0.2, first

    # fresh after the stall: from the second read after it on, a read leaves at most the sample the board
    # took while the read travelled behind (the old driver left 7 behind for the rest of the run)
    reads = [e for e in lab.board.events("read") if e["t"] > t_stop]
    stale = [e["unread"] for e in reads[:200]]
    assert stale and max(stale[2:]) <= 1, stale[:20]
    staleness = json.loads((lab.tmp / "out1" / "report.json").read_text())["timing"]["board_staleness_periods"]
    ticks = np.arange(table.ticks)
    b = table.board_sample[:, 0]
    age = (ticks - b) - (ticks[0] - b[0])
    after = np.nonzero(b > 0)[0]
    print(f"MEASURED freshness after a 40 ms SIGSTOP at {RATE:g} Hz: samples left unread at the reads after it "
          f"{stale[:6]}; largest age of a tick's measurement over the run {int(age[after].max())} periods "
          f"(report: {staleness}; board {lab.board.scheduling})")
    assert int(age[after].max()) <= 2 and staleness["heli1"] <= 2

    # SIGKILL in flight: the board's watchdog puts the outputs at 0 V
    path2 = experiment(lab.tmp, lab.endpoint, duration=30.0)
    fleet2 = yaml.safe_load(path2.read_text())["name"]
    writes_before = len(lab.board.events("write"))
    rig2 = lab.rig(fleet2, "rig2.log")
    run2 = lab.run(path2, "out2")
    try:
        wait_running(lab, run2, since=writes_before)
        lab.board.wait_for(lambda: any(v != 0.0 for v in lab.board.hand("probe")["volts"][:2]), 10.0,
                           "the board's outputs non-zero in flight")
        expiries = len(lab.board.events("expired"))  # (one of an earlier run is not this one)
        t_kill = time.time()
        os.kill(rig2.pid, signal.SIGKILL)
        rig2.wait(timeout=10)
        lab.board.wait_for(lambda: len(lab.board.events("expired")) > expiries, 5.0, "the watchdog expiring")
        expired = lab.board.events("expired")[-1]
        volts = lab.board.hand("probe")["volts"]
        run2.wait(timeout=240)
    finally:
        if run2.poll() is None:
            run2.kill()
    print(f"MEASURED q8_usb outputs at 0 V {expired['t'] - t_kill:.3f} s after the rig's SIGKILL (watchdog "
          f"{WATCHDOG} s; {expired['since_reload']:.3f} s after the last reload)")
    assert volts == [0.0] * 8 and expired["volts"] == [0.0] * 8
    assert expired["t"] - t_kill <= WATCHDOG + 0.05

    # the next run on the same board, its watchdog expired: cleared, and it flies, once the helicopter has
    # fallen back onto the table (a rig refuses to zero its counters on a vehicle that still moves)
    lab.board.wait_for(lambda: (x := lab.board.hand("probe")["x"])[0] == RIG["encoder_offset"][0]
                       and not any(x[3:]), 30.0, "the helicopter back on the table, still",
                       detail=lambda: f"; the board's state: {lab.board.hand('probe')}")
    path3 = experiment(lab.tmp, lab.endpoint, duration=2.0)
    rig3 = lab.rig(yaml.safe_load(path3.read_text())["name"], "rig3.log")
    run3 = lab.run(path3, "out3")
    out3, err3 = run3.communicate(timeout=240)
    log3 = (lab.tmp / "rig3.log").read_text()
    assert run3.returncode == 0, err3 + log3
    assert "the board's watchdog expired in an earlier session" in log3 + err3 + out3
    rig3.wait(timeout=30)
    assert math.isfinite(json.loads((lab.tmp / "out3" / "report.json").read_text())["l2"]["heli1"]["elevation"]) \
        if "l2" in json.loads((lab.tmp / "out3" / "report.json").read_text()) else True


def test_a_rig_refuses_to_zero_its_counters_on_a_helicopter_that_still_moves(lab):
    """A rig flying from the hover (not ``initial: rest``) sets its counters at arming where the helicopter
    rests on the table; one that a hand still swings is refused, not zeroed wherever it happens to be
    (every angle of the run would be off by that much), and its motors are never driven."""
    path = experiment(lab.tmp, lab.endpoint, duration=2.0)
    fleet = yaml.safe_load(path.read_text())["name"]
    done = threading.Event()

    def swing() -> None:  # the hand moves the helicopter +-5 deg about -20 deg until the run is over
        for k in range(200_000):
            if done.is_set():
                return
            lab.board.hand("place", [math.radians(-20.0 + 5.0 * math.sin(0.05 * k)), 0.0, 0.0])
            done.wait(0.002)

    hand = threading.Thread(target=swing, daemon=True)
    hand.start()
    try:
        rig = lab.rig(fleet, "rig.log")
        run = lab.run(path, "out")
        out, err = run.communicate(timeout=240)
    finally:
        done.set()
        hand.join(timeout=10)
    log = (lab.tmp / "rig.log").read_text()
    assert run.returncode != 0, out + err
    assert "not at rest" in err + log and "the vehicle moves" in err + log, err + log
    assert not any(any(v != 0.0 for v in e["volts"]) for e in lab.board.events("write")), "the motors were driven"
    rig.wait(timeout=30)


def test_a_quanser_rig_takes_off_from_the_table_completes_and_switches_off_only_once_landed(tmp_path):
    """``initial: rest`` on the stand-in board: the helicopter rests on the table (motors off), takes off
    by the controlled ascent, flies the run, lands by its descent; the DAC goes to 0 V only once landed."""
    lab = Lab(tmp_path)
    try:
        path = experiment(lab.tmp, lab.endpoint, duration=2.0)
        doc = yaml.safe_load(path.read_text())
        doc["initial"] = "rest"
        path.write_text(yaml.safe_dump(doc))
        rig = lab.rig(doc["name"], "rig.log")
        run = lab.run(path, "out")
        out, err = run.communicate(timeout=300)
        log = (lab.tmp / "rig.log").read_text()
        assert run.returncode == 0, err + log
        rig.wait(timeout=30)
    finally:
        lab.close()
    events = [json.loads(line) for line in log.splitlines() if line.startswith("{")]
    airborne = next(e for e in events if e["event"] == "airborne")
    landed = next(e for e in events if e["event"] == "safe_state")
    assert airborne["airborne"] and landed["reason"] == "run completed"
    writes = lab.board.events("write")
    volts = np.array([w["volts"] for w in writes])
    elevation = np.degrees([w["elevation"] for w in writes])
    on = np.nonzero(np.any(volts != 0.0, axis=1))[0]
    assert elevation[on[0]] < -26.0  # the motors came on with the helicopter on the table
    off = on[-1] + 1  # the write that switched them off
    assert np.all(volts[off:] == 0.0) and abs(elevation[off] - landed["landing"]) < 1.5, elevation[off]
    assert abs(landed["output"] - landed["landing"]) < 1.0, landed  # (read from the counters set at rest)
    print(f"MEASURED take-off on the Quanser stand-in: ascent {airborne['ascent_s']:.2f} s from "
          f"{airborne['rest']:.1f} deg to {airborne['trim']:.1f} deg; motors off at {elevation[off]:.2f} deg "
          f"(landing {landed['landing']:g} deg) after a {landed['descent_s']:.2f} s descent")


def test_lockstep_is_refused_for_a_quanser_rig_in_one_line(tmp_path):
    lab = Lab(tmp_path)
    try:
        path = experiment(lab.tmp, lab.endpoint, duration=1.0)
        doc = yaml.safe_load(path.read_text())
        doc["backend"]["mode"] = "lockstep"
        path.write_text(yaml.safe_dump(doc))
        lab.rig(doc["name"], "rig.log")
        run = lab.run(path, "out")
        _, err = run.communicate(timeout=240)
    finally:
        lab.close()
    assert run.returncode != 0
    assert "heli1: driver 'quanser' drives real hardware: lockstep is refused" in err, err
    assert board_untouched(lab)


def board_untouched(lab: Lab) -> bool:
    return not any(any(v != 0.0 for v in e["volts"]) for e in lab.board.events("write"))


def test_a_board_that_cannot_open_refuses_its_vehicle_and_the_rig_host_stays_up(tmp_path, monkeypatch):
    """heli2's board is held by another process: heli2 is refused with the SDK's reason, the rig host
    (flying heli1 simulated) stays up and safe."""
    from quanser.hardware import HIL

    lab = Lab(tmp_path)
    monkeypatch.setenv("HELILAB_STANDIN_BOARD", lab.board.socket)
    other = HIL("q8_usb", "0")
    try:
        path = experiment(lab.tmp, lab.endpoint, duration=1.0)
        doc = yaml.safe_load(path.read_text())
        doc["fleet"] = [dict(doc["fleet"][0]), {**doc["fleet"][0], "id": "heli2"}]
        doc["backend"]["remote_rigs"] = ["heli1", "heli2"]
        path.write_text(yaml.safe_dump(doc))
        with open(lab.tmp / "host.log", "w") as out:
            host = subprocess.Popen([sys.executable, "-m", "fleet.cli", "rig", "--id", "heli1", "--id", "heli2",
                                     "--vehicle", "tandem3dof", "--params", str(lab.tmp / "heli1.yaml"),
                                     "--driver", "sim", "--driver", "quanser", "--rig-config", str(lab.tmp / "rig.yaml"),
                                     "--fleet", doc["name"], "--connect", lab.endpoint],
                                    stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=lab.board.env)
        lab.rigs.append(host)
        run = lab.run(path, "out")
        _, err = run.communicate(timeout=240)
        assert run.returncode != 0
        assert "heli2" in err and "cannot open the board: HIL error -109: The board is in use" in err, err
        wait_log(lab.tmp / "host.log", "fleet rig: heli1+heli2: waiting to be armed")  # serving the next run
        assert host.poll() is None, (lab.tmp / "host.log").read_text()
    finally:
        other.close()
        lab.close()


def test_a_rig_flies_where_the_linux_only_host_settings_are_unavailable(tmp_path):
    """The rig process as on Windows or macOS (its host-settings module told it is not Linux): the
    realtime run flies, and the report says each setting was unavailable, in one line per setting."""
    lab = Lab(tmp_path)
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(  # and no sched_* or SCHED_* in os, as on Windows
        "import os, types\nimport fleet.bus.hosttuning as tuning\ntuning.sys = types.SimpleNamespace(platform='win32')\n"
        "tuning.os = types.SimpleNamespace(**{k: getattr(os, k) for k in dir(os) if 'sched' not in k.lower()})\n")
    env = {**lab.board.env, "PYTHONPATH": os.pathsep.join([str(site), lab.board.env["PYTHONPATH"]])}
    try:
        path = experiment(lab.tmp, lab.endpoint, duration=1.5)
        lab.rig(yaml.safe_load(path.read_text())["name"], "rig.log", env=env)
        run = lab.run(path, "out")
        _, err = run.communicate(timeout=240)
        assert run.returncode == 0, err + (lab.tmp / "rig.log").read_text()
    finally:
        lab.close()
    tuning = json.loads((lab.tmp / "out" / "report.json").read_text())["timing"]["host_tuning"]["rig heli1"]
    assert tuning["fifo"] == tuning["affinity"] == "unavailable: Linux-only (this is win32)", tuning
