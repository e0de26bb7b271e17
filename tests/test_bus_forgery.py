"""Samples that speak for another vehicle, and measurements no sensor can produce, on a real
secured router with ``acl.rigs``: heli1's rig identity may publish only on heli1's keys, so a
forgery has to travel on them with a header naming another vehicle. The agent and the recorder
run their own code in this process, on sessions of that router (loopback, scouting off)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from fleet import wire
from fleet.bus.agent import ControllerHost
from fleet.bus.recorder import Recorder
from fleet.bus.security import load_security
from fleet.bus.session import free_tcp_port, open_client, open_session, tcp_endpoint
from fleet.experiment import load_experiment
from fleet.output import resolved_document
from fleet.pipeline import gains, prepare
from waits import wait_subscribed, wait_until

pytestmark = pytest.mark.bus

ROOT = Path(__file__).resolve().parents[1]
USERS = {"controller": "ctl-Forge-4711", "rig": "rig-Forge-0815"}


@pytest.fixture
def lab(tmp_path):
    """A router (usrpwd, acl.rigs: heli1 is the rig identity's, heli2 and heli3 the controller's),
    the experiment of fleet ``forge`` (0.1 s at 100 Hz) and the security files of both identities."""
    secrets = tmp_path / "secrets"
    secrets.mkdir()
    for user, password in USERS.items():
        (secrets / f"{user}.pass").write_text(password + "\n")
        (secrets / f"{user}.pass").chmod(0o600)
    (secrets / "users.txt").write_text("".join(f"{u}:{p}\n" for u, p in USERS.items()))
    (secrets / "users.txt").chmod(0o600)
    docs = {"router": {"users_file": "secrets/users.txt", "acl": {"controllers": ["controller"], "rigs": {
        "heli1": ["rig"], "heli2": ["controller"], "heli3": ["controller"]}}}}
    docs.update({u: {"identity": {"user": u, "password_file": f"secrets/{u}.pass"}} for u in USERS})
    sec = {}
    for name, doc in docs.items():
        (tmp_path / f"{name}.yaml").write_text(yaml.safe_dump(doc))
        sec[name] = load_security(tmp_path / f"{name}.yaml")
    doc = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())
    doc["name"] = "forge"
    doc["design"]["strategies"] = ["serial"]
    doc["run"] = {"duration": 0.1, "control_rate": 100}
    (tmp_path / "forge.yaml").write_text(yaml.safe_dump(doc))
    exp = load_experiment(tmp_path / "forge.yaml")
    port = free_tcp_port()
    router = open_session(listen=[tcp_endpoint(port)], mode="router", extra=sec["router"].zenoh_settings("router"))
    endpoint = tcp_endpoint(port)
    sessions = {u: open_client([endpoint], timeout=10, security=sec[u]) for u in USERS}
    try:
        yield exp, endpoint, sec, sessions
    finally:
        for s in sessions.values():
            s.close()
        router.close()


def state(exp, prep, vehicle: str, sender: str, tick: int, y: np.ndarray | None = None, index: int | None = None
          ) -> bytes:
    """A STATE message on behalf of ``sender`` whose header names ``vehicle`` (index and CRC)."""
    i = [v.id for v in exp.vehicles].index(vehicle)
    y = prep.models[i].x0 if y is None else y
    return wire.encode(wire.Message(wire.Kind.STATE, y, vehicle=i if index is None else index,
                                    vehicle_hash=wire.vehicle_hash(vehicle), seq=tick + 1, tick=tick))


@pytest.fixture
def agent(lab):
    """heli2's agent (the controller's identity), set up for run 1 and subscribed to its states."""
    exp, endpoint, sec, sessions = lab
    prep = prepare(exp)
    node = ControllerHost(exp.name, ["heli2"], [endpoint], connect_timeout=10, security=sec["controller"])
    node.setup({"run": 1, "mode": "lockstep", "strategy": "serial", "experiment": resolved_document(exp),
                "vehicle": 1, "host_tuning": False, "K": gains(exp, prep, "serial")[0].tolist()})
    assert node.needed == {0, 1}  # heli2 needs its predecessor heli1's state
    subs = [node.session.declare_subscriber(f"helilab/{exp.name}/{vid}/state", node._on_sample)
            for vid in ("heli1", "heli2")]
    wait_subscribed(sessions["rig"], f"helilab/{exp.name}/heli1/state")  # the keys each identity may publish
    wait_subscribed(sessions["controller"], f"helilab/{exp.name}/heli2/state")
    try:
        yield node, prep
    finally:
        for sub in subs:
            sub.undeclare()
        node.close_run()
        node.close()


def test_a_state_forged_through_the_header_never_reaches_a_controller(lab, agent):
    """heli1's rig, on its own heli1/state key, with headers naming heli2: dropped and counted;
    the genuine states of tick 0 are then controlled as usual."""
    exp, _, _, sessions = lab
    node, prep = agent
    rig, ctl = sessions["rig"], sessions["controller"]
    key = f"helilab/{exp.name}/heli1/state"
    rig.put(key, state(exp, prep, "heli2", "rig", 0))  # index and CRC of heli2
    rig.put(key, state(exp, prep, "heli1", "rig", 0, index=1))  # heli2's index, heli1's CRC
    rig.put(key, state(exp, prep, "heli2", "rig", 0, index=0))  # heli1's index, heli2's CRC
    wait_until(lambda: node.drops.total >= 3, 10, "3 forged states dropped", 0.02,
               lambda: f"counts {node.drops.counts}")
    assert node.drops.counts == {"header-index": 2, "header-crc": 1}
    assert node.pending == {} and node.k == 0
    rig.put(key, state(exp, prep, "heli1", "rig", 0))
    ctl.put(f"helilab/{exp.name}/heli2/state", state(exp, prep, "heli2", "controller", 0))
    wait_until(lambda: node.k == 1, 10, "the agent stepping to tick 1 on genuine states", 0.02,
               lambda: f"k {node.k}, counts {node.drops.counts}")


def test_an_implausible_measurement_is_dropped_and_counted(lab, agent):
    """A measurement far outside the vehicle's physical range (1e300 rad) or of the wrong length
    is dropped and counted; the controller waits for a plausible one."""
    exp, _, _, sessions = lab
    node, prep = agent
    rig, ctl = sessions["rig"], sessions["controller"]
    key = f"helilab/{exp.name}/heli1/state"
    ctl.put(f"helilab/{exp.name}/heli2/state", state(exp, prep, "heli2", "controller", 0))
    huge = prep.models[0].x0.copy()
    huge[0] = 1e300
    rig.put(key, state(exp, prep, "heli1", "rig", 0, y=huge))
    rig.put(key, state(exp, prep, "heli1", "rig", 0, y=np.zeros(3)))
    wait_until(lambda: node.drops.total >= 2, 10, "2 implausible states dropped", 0.02,
               lambda: f"counts {node.drops.counts}")
    assert node.drops.counts == {"implausible": 1, "length": 1} and node.k == 0
    rig.put(key, state(exp, prep, "heli1", "rig", 0))
    wait_until(lambda: node.k == 1, 10, "the agent stepping to tick 1 on genuine states", 0.02,
               lambda: f"k {node.k}, counts {node.drops.counts}")
    assert np.all(np.abs(node.Y) < 1e3)


def test_truth_forged_through_the_header_never_reaches_the_recorder(lab, tmp_path):
    """heli1's rig, on its own heli1/truth key, with headers naming heli3: heli3's rows stay
    unrecorded and the drops are counted; heli1's genuine row is recorded."""
    exp, _, _, sessions = lab
    prep = prepare(exp)
    recorder = Recorder(sessions["controller"], exp.name, exp, [m.x0 for m in prep.models], tmp_path / "rec",
                        {"fleet": exp.name})
    try:
        wait_subscribed(sessions["rig"], f"helilab/{exp.name}/heli1/truth")
        width = recorder.n[0] + recorder.m[0] + 2 * recorder.c.shape[2] + 3
        rows = np.full(5 * width, 0.5)
        truth = lambda vehicle, index=None: wire.encode(wire.Message(  # noqa: E731
            wire.Kind.STATE, rows, vehicle=[v.id for v in exp.vehicles].index(vehicle) if index is None else index,
            vehicle_hash=wire.vehicle_hash(vehicle), seq=1, tick=0))
        key = f"helilab/{exp.name}/heli1/truth"
        rig = sessions["rig"]
        rig.put(key, truth("heli3"))
        rig.put(key, truth("heli1", index=2))
        rig.put(key, truth("heli3", index=0))
        wait_until(lambda: recorder.drops.total >= 3, 10, "3 forged truths dropped", 0.02,
                   lambda: f"counts {recorder.drops.counts}")
        assert recorder.drops.counts == {"header-index": 2, "header-crc": 1}
        assert not recorder.have_truth[:, 2].any() and np.isnan(recorder.x[:, 2]).all()
        rig.put(key, truth("heli1"))
        wait_until(lambda: recorder.have_truth[:5, 0].all(), 10, "heli1's genuine truth of ticks 0-4 recorded", 0.02)
        assert not recorder.have_truth[:, 1:].any()
    finally:
        recorder.close()
