"""A secured lab end to end: `fleet router --security`, a rig with its own identity, a run by the
legitimate controller, and two attackers: a session without credentials and one with valid
credentials but another identity. Real processes on loopback, ended by PID."""

from __future__ import annotations

import copy
import json
import os
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from procs import fleet_process, stop

from fleet import wire
from fleet.bus.security import load_security
from fleet.bus.session import free_tcp_port, open_client, tcp_endpoint


pytestmark = pytest.mark.bus

ROOT = Path(__file__).resolve().parents[1]
USERS = {"controller": "ctl-Secret-4711", "rig": "rig-Secret-0815", "intruder": "bad-Secret-666"}


def lab(tmp_path: Path, rigs: dict[str, list[str]] | None = None) -> dict[str, Path]:
    secrets = tmp_path / "secrets"
    secrets.mkdir()
    for user, password in USERS.items():
        (secrets / f"{user}.pass").write_text(password + "\n")
        os.chmod(secrets / f"{user}.pass", 0o600)
    (secrets / "users.txt").write_text("".join(f"{u}:{p}\n" for u, p in USERS.items()))
    os.chmod(secrets / "users.txt", 0o600)
    # heli1's rig has its own identity; the simulated heli2 and heli3 run under the controller's
    rigs = rigs or {"heli1": ["rig"], "heli2": ["controller"], "heli3": ["controller"]}
    files = {"router": {"users_file": "secrets/users.txt",
                        "acl": {"controllers": ["controller"], "fleets": ["*"], "rigs": rigs}}}
    for user in USERS:
        files[user] = {"identity": {"user": user, "password_file": f"secrets/{user}.pass"}}
    paths = {}
    for name, doc in files.items():
        paths[name] = tmp_path / f"{name}-security.yaml"
        paths[name].write_text(yaml.safe_dump(doc))
    return paths


def test_only_the_experiments_controller_can_fly_the_rigs(tmp_path):
    from fleet.experiment import load_experiment
    from fleet.pipeline import prepare, run_strategy

    sec = lab(tmp_path)
    endpoint = tcp_endpoint(free_tcp_port())
    doc = copy.deepcopy(yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text()))
    doc["name"] = f"secure-{os.getpid()}"
    doc["design"]["strategies"] = ["serial"]
    doc["run"] = {"duration": 0.6, "control_rate": 500}
    doc["backend"] = {"type": "bus", "mode": "lockstep", "connect": [endpoint], "remote_rigs": ["heli1"],
                      "security": str(sec["controller"]), "rig_timeout": 40}
    path = tmp_path / "secure.yaml"
    path.write_text(yaml.safe_dump(doc))
    exp = load_experiment(path)
    params = tmp_path / "heli1.yaml"
    params.write_text(yaml.safe_dump({"vehicle": "tandem3dof", "params": exp.vehicles[0].params}))
    router = fleet_process("router", "--listen", endpoint, "--security", str(sec["router"]), log=tmp_path / "router.log")
    rig = fleet_process("rig", "--vehicle", "tandem3dof", "--id", "heli1", "--params", str(params), "--fleet", exp.name,
                 "--connect", endpoint, "--security", str(sec["rig"]), log=tmp_path / "rig.log")
    run = None
    try:
        # 1. no credentials: the router refuses the session
        with pytest.raises(ConnectionError):
            open_client([endpoint], timeout=3)
        # 2. valid credentials, wrong identity: connects, but its commands never reach the rig
        intruder = open_client([endpoint], timeout=30, security=load_security(sec["intruder"]))
        run = fleet_process("run", str(path), "--out", str(tmp_path / "out"), "--quiet", log=tmp_path / "run.log")
        forged = [wire.encode(wire.Message(wire.Kind.CMD, np.array([5.0, -5.0, 0, 0, 0, 0]), vehicle=0, seq=k + 1,
                                           tick=k)) for k in range(301)]
        control = wire.encode(wire.Message(wire.Kind.CONTROL, np.array([4.0, 0.0])))  # ABORT, any run
        deadline = time.monotonic() + 120
        while run.poll() is None and time.monotonic() < deadline:
            for raw in forged:
                intruder.put(f"helilab/{exp.name}/heli1/cmd", raw)
            intruder.put(f"helilab/{exp.name}/control", control)
            time.sleep(0.05)
        intruder.close()
        assert run.wait(timeout=60) == 0, (tmp_path / "run.log").read_text()
    finally:
        for proc in (run, rig, router):
            if proc is not None:
                stop(proc)
    # 3. the legitimate controller flew exactly the simulated run
    bus_report = json.loads((tmp_path / "out" / "report.json").read_text())
    _, sim_report = run_strategy(exp, prepare(exp), "serial", progress=False)
    for output in sim_report["errors"]:
        np.testing.assert_allclose(bus_report["errors"][output], sim_report["errors"][output], rtol=1e-9, atol=0)
    # secrets stay out of every file the run wrote
    for file in [*(tmp_path / "out").rglob("*"), tmp_path / "router.log", tmp_path / "rig.log", tmp_path / "run.log"]:
        if file.is_file() and file.suffix != ".chunks":
            text = file.read_bytes()
            assert not any(p.encode() in text for p in USERS.values()), file


@pytest.mark.parametrize("claimed, lab_file", [(["heli1", "heli2"], False), (["heli1", "heli2"], True),
                                               (["heli1", "heli2", "heli3"], False)])
def test_a_rig_host_flies_the_vehicles_its_identity_is_allowed_and_no_other(tmp_path, claimed, lab_file):
    """A rig host started by hand under the identity 'rig', which acl.rigs lists for heli1 and heli2
    only: serving heli1 and heli2 it flies the simulated run exactly (heli3 from the supervisor's own
    rig host), on the vehicles' own keys, or (``lab_file``: the supervisor's security file holds the
    lab's acl) in bundles on its host keys @rig/state and @rig/cmd; claiming heli3 too, the router
    refuses its heli3 metadata and the run does not start, naming heli3. The lab file carries the acl
    without ``users_file``: bundling needs the identity names of ``acl.rigs``, never their passwords."""
    from fleet.experiment import load_experiment
    from fleet.pipeline import prepare, run_strategy

    sec = lab(tmp_path, {"heli1": ["rig"], "heli2": ["rig"], "heli3": ["controller"]})
    endpoint = tcp_endpoint(free_tcp_port())
    doc = copy.deepcopy(yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text()))
    doc["name"] = f"secure-host-{os.getpid()}-{len(claimed)}"
    doc["design"]["strategies"] = ["serial"]
    doc["run"] = {"duration": 0.4, "control_rate": 500}
    supervisor = sec["controller"]
    if lab_file:  # the controller's identity with the lab's acl, not its users_file: no other password here
        supervisor = tmp_path / "controller-lab-security.yaml"
        supervisor.write_text(yaml.safe_dump({**yaml.safe_load(sec["controller"].read_text()),
                                              "acl": yaml.safe_load(sec["router"].read_text())["acl"]}))
    doc["backend"] = {"type": "bus", "mode": "lockstep", "connect": [endpoint], "remote_rigs": claimed,
                      "security": str(supervisor), "rig_timeout": 40 if len(claimed) == 2 else 30}
    path = tmp_path / "secure.yaml"
    path.write_text(yaml.safe_dump(doc))
    exp = load_experiment(path)
    argv = []
    for i, vid in enumerate(claimed):
        params = tmp_path / f"{vid}.yaml"
        params.write_text(yaml.safe_dump({"vehicle": "tandem3dof", "params": exp.vehicles[i].params}))
        argv += ["--id", vid, "--params", str(params)]
    router = fleet_process("router", "--listen", endpoint, "--security", str(sec["router"]), log=tmp_path / "router.log")
    host = fleet_process("rig", *argv, "--vehicle", "tandem3dof", "--fleet", exp.name, "--connect", endpoint,
                         "--security", str(sec["rig"]), log=tmp_path / "host-rig.log")
    run = None
    try:
        run = fleet_process("run", str(path), "--out", str(tmp_path / "out"), "--quiet", log=tmp_path / "run.log")
        code = run.wait(timeout=240)
    finally:
        for proc in (run, host, router):
            if proc is not None:
                stop(proc)
    text = (tmp_path / "run.log").read_text()
    if len(claimed) == 2:
        assert code == 0, text
        bus_report = json.loads((tmp_path / "out" / "report.json").read_text())
        _, sim_report = run_strategy(exp, prepare(exp), "serial", progress=False)
        for output in sim_report["errors"]:
            np.testing.assert_allclose(bus_report["errors"][output], sim_report["errors"][output], rtol=1e-9, atol=0)
        assert bus_report["timing"]["bundles"] == ({"rig": ["heli1", "heli2"]} if lab_file else {})
    else:
        assert code != 0 and "alive but not answering metadata: heli3" in text, text
