"""A lab's own rig driver, defined in this file and flown with no other edit: registered under a name
(``HELILAB_PLUGINS`` imports this module in the rig process), chosen with ``fleet rig --driver``,
flown through the real command line. The driver integrates the vehicle's own nonlinear model (RK4)."""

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

from fleet.bus.drivers import Capabilities, Driver, DriverContext, DriverError
from fleet.bus.drivers.registry import driver_names, get_driver, register

ROOT = Path(__file__).resolve().parents[1]


class TableTopDriver(Driver):
    """A simulated bench plant: the vehicle type's own ``f`` (RK4, one step per period), no noise."""

    capabilities = Capabilities(hardware=False)

    def __init__(self, ctx: DriverContext):
        self.vt, self.Ts = ctx.vtype, ctx.exp.control_period
        self.params = self.vt.make_params([ctx.exp.vehicles[ctx.index].params])
        self.trim = (ctx.model.x0.copy(), ctx.model.u0.copy())
        self.x, self.u = self.trim[0] + ctx.exp.vehicles[ctx.index].initial, self.trim[1].copy()

    @classmethod
    def build(cls, ctx: DriverContext) -> "TableTopDriver":
        return cls(ctx)

    def open(self) -> None:
        pass

    def read_sensors(self) -> np.ndarray:
        return self.x.copy()

    def write_actuators(self, u: np.ndarray) -> None:
        self.u = np.asarray(u, dtype=float).copy()

    def initial_input(self) -> np.ndarray:
        return self.trim[1].copy()

    def step(self) -> None:
        f = lambda x: self.vt.f(x[None, :], self.u[None, :], self.params)[0]  # noqa: E731
        h, x = self.Ts, self.x
        k1 = f(x)
        k2 = f(x + h / 2 * k1)
        k3 = f(x + h / 2 * k2)
        self.x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + f(x + h * k3))


register("tabletop", TableTopDriver)


def test_the_registry_knows_built_in_and_plugin_drivers_by_name():
    assert {"tabletop"} <= set(driver_names())
    assert get_driver("tabletop") is TableTopDriver and TableTopDriver.name == "tabletop"
    with pytest.raises(DriverError, match=r"unknown driver 'arduino'; known: .*tabletop"):
        get_driver("arduino")
    with pytest.raises(DriverError, match="already registered"):
        register("tabletop", type("Other", (TableTopDriver,), {}))


@pytest.mark.bus
@pytest.mark.slow
def test_a_driver_defined_in_a_test_file_flies_through_the_command_line(tmp_path):
    from fleet.bus.session import free_tcp_port, tcp_endpoint
    from procs import fleet_process, kill_pid, stop

    endpoint = tcp_endpoint(free_tcp_port())
    doc = copy.deepcopy(yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text()))
    doc["name"] = f"plugin-{os.getpid()}-{int(time.monotonic() * 1e3) % 100000}"
    doc["fleet"] = doc["fleet"][:1]
    doc["design"]["strategies"] = ["serial"]
    doc["run"] = {"duration": 1.0, "control_rate": 200.0}
    doc["backend"] = {"type": "bus", "mode": "lockstep", "connect": [endpoint], "remote_rigs": ["heli1"],
                      "rig_timeout": 60}
    path = tmp_path / "exp.yaml"
    path.write_text(yaml.safe_dump(doc))
    from vehicles import get_type, load_param_set

    vt = get_type("tandem3dof")
    (tmp_path / "heli1.yaml").write_text(yaml.safe_dump({"vehicle": "tandem3dof",
                                                          "params": load_param_set(vt.default_param_set, vt)}))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "tests"), str(ROOT)]),
           "HELILAB_PLUGINS": "test_driver_plugin"}
    router = fleet_process("router", "--listen", endpoint, log=tmp_path / "router.log")
    with open(tmp_path / "rig.log", "w") as log:
        rig = subprocess.Popen([sys.executable, "-m", "fleet.cli", "rig", "--vehicle", "tandem3dof", "--id", "heli1",
                                "--params", str(tmp_path / "heli1.yaml"), "--driver", "tabletop", "--fleet",
                                doc["name"], "--connect", endpoint, "--once"],
                               stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env)
    try:
        run = subprocess.run([sys.executable, "-m", "fleet.cli", "run", str(path), "--out", str(tmp_path / "out"),
                              "--quiet"], capture_output=True, text=True, timeout=240)
        assert run.returncode == 0, run.stderr + (tmp_path / "rig.log").read_text()
        rig.wait(timeout=30)
    finally:
        for proc in (rig, router):
            stop(proc)
            kill_pid(proc.pid)
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["status"] == "completed"
    assert "driver tabletop" in (tmp_path / "rig.log").read_text()
