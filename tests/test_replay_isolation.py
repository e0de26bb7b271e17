"""A replay can never reach a rig: the attack of a looping ``fleet replay`` on the lab router under the
experiment's name, tried with real processes (router, replay, rigs; per-vehicle and hosts layouts,
lockstep and realtime).

* rigs asked to arm (ARM on the fleet's control key, nobody else serving configurations) never arm
  on the replay's recorded configuration: they refuse, for want of a configuration;
* rigs armed by a supervisor (this test's configuration queryable) and started never receive a replay
  command: no command reaches them at all (no agent runs), none is dropped as late, stale or future;
* ``fleet run`` with remote rigs refuses a fleet with a replay on it, at once, naming the replay.
"""

from __future__ import annotations

import contextlib
import random
import threading
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest
import yaml
import zenoh
from procs import fleet_process, stop
from test_export import run_folder
from waits import wait_until

from fleet import wire
from fleet.bus.protocol import Control, Status, config_parts
from fleet.bus.session import free_tcp_port, open_client, tcp_endpoint
from fleet.experiment import load_experiment
from fleet.output import resolved_document

pytestmark = [pytest.mark.bus, pytest.mark.slow]

LAYOUTS = {"per-vehicle": ["heli1"], "hosts": ["heli1", "heli2"]}


@pytest.fixture
def replaying(tmp_path):
    """A router, a recorded run (fleet name ``lab-demo``) and ``fleet replay --loop`` of it on that fleet,
    up once its vehicles hold their tokens (wherever it announces them)."""
    endpoint = tcp_endpoint(free_tcp_port())
    procs = [fleet_process("router", "--listen", endpoint, log=tmp_path / "router.log")]
    out = run_folder(tmp_path, duration=0.5)
    fleet = "lab-demo"
    try:
        with open_client([endpoint], timeout=30) as session:
            procs.append(fleet_process("replay", str(out), "--connect", endpoint, "--fleet", fleet, "--loop", "--quiet",
                                       log=tmp_path / "replay.log"))
            def announced() -> bool:
                assert procs[-1].poll() is None, (tmp_path / "replay.log").read_text()
                return any(r.ok is not None for key in (f"helilab/{fleet}/rigs/*", f"helilab/@replay/{fleet}/rigs/*")
                           for r in session.liveliness().get(key, timeout=0.5))
            wait_until(announced, 60, "the replay's vehicle tokens", 0.1, lambda: (tmp_path / "replay.log").read_text())
        yield endpoint, out, fleet
    finally:
        for proc in reversed(procs):
            stop(proc)


def start_rigs(tmp_path: Path, endpoint: str, out: Path, fleet: str, ids: list[str]):
    """``fleet rig`` serving ``ids`` (one process), whose vehicles match the recorded experiment."""
    exp = load_experiment(out / "experiment.yaml")
    args = ["rig", "--fleet", fleet, "--connect", endpoint, "--once", "--vehicle", "tandem3dof", "--driver", "sim"]
    for vid in ids:
        v = next(v for v in exp.vehicles if v.id == vid)
        params = tmp_path / f"{vid}-params.yaml"
        params.write_text(yaml.safe_dump({"vehicle": v.vtype.name, "params": dict(v.params)}))
        args += ["--id", vid, "--params", str(params)]
    config = tmp_path / "rig-config.yaml"
    config.write_text(yaml.safe_dump({"safety": {"lockstep_timeout": 1.0}}))
    args += ["--rig-config", str(config)]
    return exp, fleet_process(*args, log=tmp_path / "rig.log")


class Watch:
    """The statuses, truth rows and log lines of ``ids`` on the fleet's real keys."""

    def __init__(self, session: zenoh.Session, fleet: str, ids: list[str]):
        self.status: dict[str, list[int]] = {v: [] for v in ids}
        self.applied: dict[str, int] = dict.fromkeys(ids, 0)
        self.logs: list[str] = []
        self.lock = threading.Lock()
        self.subs = [session.declare_subscriber(f"helilab/{fleet}/{vid}/{topic}", handler)
                     for vid in ids for topic, handler in (("status", self._on_status), ("log", self._on_log),
                                                           ("truth", self._on_truth))]

    def _vid(self, sample) -> str:
        return str(sample.key_expr).split("/")[2]

    def _on_status(self, sample) -> None:
        msg = wire.decode(sample.payload.to_bytes())
        with self.lock:
            self.status[self._vid(sample)].append(int(msg.payload[0]))

    def _on_log(self, sample) -> None:
        with self.lock:
            self.logs.append(sample.payload.to_string())

    def _on_truth(self, sample) -> None:
        msg = wire.decode(sample.payload.to_bytes())
        rows = msg.payload.reshape(-1, 6 + 2 + 2 * 2 + 3)  # tandem3dof: n 6, m 2, p 2; [..., latency, jitter, miss]
        with self.lock:
            self.applied[self._vid(sample)] += int(np.sum(rows[:, -1] == 0.0))  # miss 0: a command was applied

    def wait(self, condition: Callable[[Watch], Any], timeout: float, what: str,
             detail: Callable[[], str] | None = None) -> None:
        """Until ``condition(self)`` holds (read under the lock, every 50 ms); AssertionError after ``timeout`` s."""
        def met() -> Any:
            with self.lock:
                return condition(self)
        wait_until(met, timeout, what, 0.05, detail)

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()


def control(session: zenoh.Session, fleet: str):
    return session.declare_publisher(f"helilab/{fleet}/control")


def send(pub, code: Control, run: int, *extra: float) -> None:
    pub.put(wire.encode(wire.Message(wire.Kind.CONTROL, np.array([float(code), float(run), *extra]))))


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_rigs_never_arm_on_a_replay_s_configuration(tmp_path, replaying, layout):
    endpoint, out, fleet = replaying
    ids = LAYOUTS[layout]
    _, rig = start_rigs(tmp_path, endpoint, out, fleet, ids)
    try:
        with open_client([endpoint], timeout=30) as session:
            watch = Watch(session, fleet, ids)
            pub = control(session, fleet)
            watch.wait(lambda w: all(w.status[v] for v in ids), 60, "a status of every rig",
                       lambda: (tmp_path / "rig.log").read_text())
            run = random.randrange(1, 2**31)
            send(pub, Control.ARM, run)  # a supervisor's ARM: but no supervisor serves configurations
            try:
                watch.wait(lambda w: all({Status.ARMED, Status.REFUSED} & set(w.status[v]) for v in ids), 30,
                           "every rig armed or refused",
                           lambda: f"{watch.status}; {(tmp_path / 'rig.log').read_text()}")
            finally:
                send(pub, Control.ABORT, run)
            with watch.lock:
                seen = dict(watch.status)
            watch.close()
        assert all(Status.ARMED not in seen[v] for v in ids), f"a rig armed on the replay's configuration: {seen}"
        assert all(Status.REFUSED in seen[v] for v in ids)
        assert "no configuration from the supervisor" in (tmp_path / "rig.log").read_text()
    finally:
        stop(rig)


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_no_replay_command_reaches_a_flying_rig(tmp_path, replaying, layout, mode):
    endpoint, out, fleet = replaying
    ids = LAYOUTS[layout]
    exp, rig = start_rigs(tmp_path, endpoint, out, fleet, ids)
    run = random.randrange(1, 2**31)
    document = resolved_document(exp)
    index = {v.id: i for i, v in enumerate(exp.vehicles)}

    def on_config(query: zenoh.Query) -> None:  # this test is the supervisor
        vid = str(query.key_expr).split("/")[2]
        body = {"run": run, "mode": mode, "strategy": "serial", "experiment": document, "vehicle": index[vid],
                "host_tuning": False, "bundles": {}}
        for part in config_parts(body):
            query.reply(f"helilab/{fleet}/{vid}/config", part)

    try:
        with open_client([endpoint], timeout=30) as session:
            watch = Watch(session, fleet, ids)
            queryable = session.declare_queryable(f"helilab/{fleet}/*/config", on_config)
            token = session.liveliness().declare_token(f"helilab/{fleet}/control")
            pub = control(session, fleet)
            watch.wait(lambda w: all(w.status[v] for v in ids), 60, "a status of every rig",
                       lambda: (tmp_path / "rig.log").read_text())
            send(pub, Control.ARM, run)
            watch.wait(lambda w: all(Status.ARMED in w.status[v] for v in ids), 30, "every rig armed",
                       lambda: f"{watch.status}; {(tmp_path / 'rig.log').read_text()}")
            send(pub, Control.START, run, time.time() + (1.0 if mode == "realtime" else 0.0))
            # no agent: each rig lands on its watchdog (realtime 0.25 s, lockstep 1 s) and says what it dropped
            try:
                watch.wait(lambda w: all({Status.ABORTED, Status.DONE, Status.ERROR} & set(w.status[v]) for v in ids),
                           60, "every rig landed on its watchdog", lambda: (tmp_path / "rig.log").read_text())
                # a "dropped samples" line is told after the landing began, with no marker after it: up to
                # 3 s for one (the check below: none came)
                with contextlib.suppress(AssertionError):
                    watch.wait(lambda w: any("dropped samples" in line for line in w.logs), 3.0,
                               "a dropped-samples line")
            finally:
                send(pub, Control.ABORT, run)
            with watch.lock:
                applied, logs = dict(watch.applied), list(watch.logs)
            watch.close()
            token.undeclare()
            queryable.undeclare()
        assert applied == dict.fromkeys(ids, 0), f"replay commands flew the rigs: {applied}"
        dropped = [line for line in logs if "dropped samples" in line]
        assert not dropped, f"replay commands reached the rigs: {dropped}"
    finally:
        stop(rig)


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_a_run_refuses_a_fleet_with_a_replay_on_it(tmp_path, replaying, mode):
    endpoint, out, fleet = replaying
    doc = yaml.safe_load((out / "experiment.yaml").read_text())
    doc["name"] = fleet
    doc["backend"] = {"type": "bus", "mode": mode, "connect": [endpoint], "rig_timeout": 20.0,
                      "remote_rigs": [v["id"] for v in doc["fleet"]]}
    for key in [k for k in doc if k.startswith("_") or k == "provenance"]:
        doc.pop(key)
    path = tmp_path / "run.yaml"
    path.write_text(yaml.safe_dump(doc))
    t0 = time.monotonic()
    proc = fleet_process("run", str(path), "--out", str(tmp_path / "out"), "--quiet", log=tmp_path / "run.log")
    try:
        code = proc.wait(timeout=50)  # today: armed on the replay's tokens, then "not armed after 60 s"
    except Exception:
        code = None
    finally:
        stop(proc)
    text = (tmp_path / "run.log").read_text()
    assert code not in (0, None), text
    assert "replay" in text and "--fleet" in text and "Traceback" not in text, text
    assert time.monotonic() - t0 < 45
