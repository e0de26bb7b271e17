"""Plug-ins from an installed package (tests/plugins/helilab_testplugins: a vehicle type, a control law,
a backend and a rig driver, each named by an entry point of its pyproject.toml) fly with no edit of helilab,
whatever the order in which helilab's modules and the plug-ins are imported.

The registries (:mod:`vehicles.plugins`) are read at the moment of use: the experiment's controller
section is validated against the laws registered when the file is read, not those known when
:mod:`fleet.config.experiment` was imported.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from plugins.install import install

ROOT = Path(__file__).resolve().parents[1]
BIAS = 0.5

#: the plug-in vehicle type on the coordinated tracker, two pendulums in a chain, on the plug-in backend
PENDULUMS = {
    "name": "plugin_pendulums",
    "fleet": [{"id": "pend1", "type": "pendulum"}, {"id": "pend2", "type": "pendulum"}],
    "topology": "serial",
    "design": {"Q": [10.0, 1.0, 100.0], "R": [1.0], "strategies": ["serial", "centralized"]},
    "reference": {"angle": [{"step": {"time": 0.1, "magnitude": 5.0}}]},
    "run": {"duration": 1.0, "control_rate": 200},
    "backend": "marked",
}
#: the plug-in law on two identical stands (one with an input bias), on the plug-in backend
STAND = {"type": "vstand_rotor", "params": {"set": "vstand_rotor-pallett", "z0": 0.75}}
STANDS = {
    "name": "plugin_law",
    "fleet": [{"id": f"stand{k}", **STAND, "controller": {"type": "biased_lq", "Q": 500, "R": 0.25, "bias": bias}}
              for k, bias in ((1, BIAS), (2, 0.0))],
    "topology": {"edges": [{"follower": v, "source": "reference"} for v in ("stand1", "stand2")]},
    "reference": {"altitude": [{"step": {"time": 0.1, "magnitude": 0.1}}]},
    "run": {"duration": 0.5, "control_rate": 50, "integration_step": 0.0005},
    "backend": "marked",
}

#: the two import orders: the plug-ins before helilab, or helilab (schema built) before the plug-ins
ORDERS = {
    "plugins_first": "import helilab_testplugins.biased_law, helilab_testplugins.pendulum\nfrom fleet.cli import main\n",
    "helilab_first": "import fleet.config.experiment as cfg\nfrom fleet.cli import main\ncfg.ExperimentFile.model_json_schema()\n"
                     "import helilab_testplugins.biased_law, helilab_testplugins.pendulum\n",
}


def plugin_env(tmp_path: Path) -> dict:
    site = install(tmp_path / "site")
    env = {**os.environ, "HELILAB_KERNEL_CACHE": str(tmp_path / "kernels"),
           "PYTHONPATH": os.pathsep.join([str(site), str(ROOT), os.environ.get("PYTHONPATH", "")])}
    env.pop("HELILAB_PLUGINS", None)
    return env


def fleet(env: dict, preamble: str, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    code = preamble + f"raise SystemExit(main({list(args)!r}))"
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=900,
                          stdin=subprocess.DEVNULL, cwd=cwd)


@pytest.mark.slow
def test_installed_plugin_vehicle_law_and_backend_fly_in_either_import_order(tmp_path):
    env = plugin_env(tmp_path)
    files = {}
    for doc in (PENDULUMS, STANDS):
        files[doc["name"]] = tmp_path / f"{doc['name']}.yaml"
        files[doc["name"]].write_text(yaml.safe_dump(doc, sort_keys=False))
    logs = {}
    for order, preamble in ORDERS.items():
        for name, path in files.items():
            out = tmp_path / order / name
            done = fleet(env, preamble, "run", str(path), "--out", str(out), "--quiet", cwd=tmp_path)
            assert done.returncode == 0, done.stdout + done.stderr
            report = json.loads((out / "report.json").read_text())
            assert report["status"] == "completed"
            strategy = "serial" if name == "plugin_pendulums" else "own"
            assert (out / "flown-by-marked.txt").read_text().split() == [strategy]  # the plug-in backend flew it
            with np.load(out / "log.npz") as log:
                logs[order, name] = {key: log[key] for key in ("x", "u", "z")}
        z = logs[order, "plugin_pendulums"]["z"][-1, :, 0]  # pend1 towards the 5 deg (0.087 rad) step, pend2 after
        assert 0.5 * 0.087 < z[0] < 1.2 * 0.087 and 0.2 * z[0] < z[1] < 1.2 * z[0]
        # tick 0: both stands at trim with zero commands, so their inputs differ by the law's bias only
        u0 = logs[order, "plugin_law"]["u"][0]
        np.testing.assert_allclose(u0[0] - u0[1], BIAS, rtol=0, atol=1e-12)
    for name in files:
        for key in ("x", "u"):
            np.testing.assert_array_equal(logs["plugins_first", name][key], logs["helilab_first", name][key])

    out = tmp_path / "compared"
    done = fleet(env, "from fleet.cli import main\n", "compare", str(files["plugin_pendulums"]), "--out", str(out),
                 "--quiet", cwd=tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    for strategy in ("serial", "centralized"):  # fleet compare flies every strategy on the experiment's backend
        assert (out / strategy / "flown-by-marked.txt").read_text().split() == [strategy]


LATE_LAW = """
from typing import Literal
import yaml
import fleet.config.experiment as cfg
from fleet.config import validate
from fleet.config.base import Spec
from fleet.config.errors import ConfigError
from fleet.laws import Law, register

doc = yaml.safe_load(open({path!r}))
cfg.ExperimentFile.model_json_schema()  # the schema of the laws known so far, built
validate(cfg.ExperimentFile, doc, "x.yaml")


class LateSpec(Spec):
    type: Literal["late"] = "late"
    gain: float


register(Law("late", {{"late": LateSpec}}, None))
doc["fleet"][0]["controller"] = {{"type": "late", "gain": 2.5}}
spec = validate(cfg.ExperimentFile, doc, "x.yaml")
assert isinstance(spec.fleet[0].controller, LateSpec) and spec.fleet[0].controller.gain == 2.5
doc["fleet"][0]["controller"] = {{"type": "later"}}
try:
    validate(cfg.ExperimentFile, doc, "x.yaml")
except ConfigError as exc:
    print(exc)
schema = cfg.ExperimentFile.model_json_schema()
print("LateSpec" in schema["$defs"])
"""


def test_a_law_registered_after_the_schema_was_built_validates_and_is_in_the_schema(tmp_path):
    path = ROOT / "experiments" / "liu2006_elevation_step.yaml"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    env.pop("HELILAB_PLUGINS", None)
    done = subprocess.run([sys.executable, "-c", LATE_LAW.format(path=str(path))], env=env, capture_output=True,
                          text=True, timeout=120, stdin=subprocess.DEVNULL)
    assert done.returncode == 0, done.stderr
    refused, in_schema = done.stdout.splitlines()
    assert refused == "x.yaml: fleet[0].controller: unknown controller type 'later'; known: dzul, late, " \
                      "state_feedback, tracker"
    assert in_schema == "True"


def test_an_unknown_backend_is_refused_in_one_line_naming_the_known_ones(tmp_path):
    doc = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())
    doc["backend"] = "warp"
    path = tmp_path / "warp.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    for args in (["run", str(path), "--out", str(tmp_path / "o")], ["compare", str(path), "--out", str(tmp_path / "c")],
                 ["run", str(ROOT / "experiments" / "liu2006_elevation_step.yaml"), "--out", str(tmp_path / "b"),
                  "--backend", "warp"]):
        done = subprocess.run([sys.executable, "-m", "fleet.cli", *args], env=env, capture_output=True, text=True,
                              timeout=300, stdin=subprocess.DEVNULL, cwd=tmp_path)
        assert done.returncode == 2, done.stderr
        assert done.stderr.strip().splitlines() == [done.stderr.strip()]  # one line
        assert "unknown backend 'warp'; known: bus, sim" in done.stderr


@pytest.mark.bus
@pytest.mark.slow
def test_an_installed_plugin_driver_flies_a_rig_by_its_entry_point(tmp_path):
    """``fleet rig --driver bench``: a driver of the installed package, found by its ``helilab.drivers``
    entry point alone (no ``HELILAB_PLUGINS``), flies a lockstep bus run equal to the simulation."""
    from fleet.bus.session import free_tcp_port, tcp_endpoint
    from procs import kill_pid, stop
    from vehicles import get_type, load_param_set

    env = plugin_env(tmp_path)
    endpoint = tcp_endpoint(free_tcp_port())
    doc = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())
    doc["name"] = f"bench-{os.getpid()}"
    doc["fleet"] = doc["fleet"][:1]
    doc["design"]["strategies"] = ["serial"]
    doc["run"] = {"duration": 1.0, "control_rate": 200.0}
    simulated = tmp_path / "sim.yaml"
    simulated.write_text(yaml.safe_dump(doc))
    doc["backend"] = {"type": "bus", "mode": "lockstep", "connect": [endpoint], "remote_rigs": ["heli1"],
                      "rig_timeout": 60}
    on_bus = tmp_path / "bus.yaml"
    on_bus.write_text(yaml.safe_dump(doc))
    vt = get_type("tandem3dof")
    (tmp_path / "heli1.yaml").write_text(yaml.safe_dump({"vehicle": "tandem3dof",
                                                          "params": load_param_set(vt.default_param_set, vt)}))
    cli = [sys.executable, "-m", "fleet.cli"]
    with open(tmp_path / "router.log", "w") as router_log, open(tmp_path / "rig.log", "w") as rig_log:
        router = subprocess.Popen([*cli, "router", "--listen", endpoint], stdout=router_log, stderr=subprocess.STDOUT,
                                  stdin=subprocess.DEVNULL, env=env, cwd=tmp_path)
        rig = subprocess.Popen([*cli, "rig", "--vehicle", "tandem3dof", "--id", "heli1", "--params",
                                str(tmp_path / "heli1.yaml"), "--driver", "bench", "--fleet", doc["name"], "--connect",
                                endpoint, "--once"], stdout=rig_log, stderr=subprocess.STDOUT,
                               stdin=subprocess.DEVNULL, env=env, cwd=tmp_path)
    try:
        for path, out in ((on_bus, tmp_path / "bus"), (simulated, tmp_path / "sim")):
            done = subprocess.run([*cli, "run", str(path), "--out", str(out), "--quiet"], capture_output=True,
                                  text=True, timeout=300, env=env, cwd=tmp_path, stdin=subprocess.DEVNULL)
            assert done.returncode == 0, done.stderr + (tmp_path / "rig.log").read_text()
        rig.wait(timeout=30)
    finally:
        for proc in (rig, router):
            stop(proc)
            kill_pid(proc.pid)
    assert "driver bench" in (tmp_path / "rig.log").read_text()
    reports = {k: json.loads((tmp_path / k / "report.json").read_text()) for k in ("bus", "sim")}
    assert reports["bus"]["status"] == "completed"
    assert reports["bus"]["errors"] == reports["sim"]["errors"]  # the truth plant under another name, bit for bit
