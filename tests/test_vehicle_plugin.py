"""A vehicle type from outside helilab: registered by its own module, flown with no edit elsewhere.

The test writes a one-axis pendulum type (numba rhs and Jacobian, trim, limits, an inline
parameter set) to a module in a temporary directory, names it in ``HELILAB_PLUGINS`` and runs
an experiment of two pendulums in a serial chain with ``fleet run`` in the simulator and on the
bus (lockstep: real router, rig and agent processes, which learn the type from the same
environment); the bus run must equal the simulation bit for bit. Every process runs with its own
kernel cache (``HELILAB_KERNEL_CACHE``) so that the user's cache is not touched.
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

ROOT = Path(__file__).resolve().parents[1]
PLUGINS = ROOT / "tests" / "plugins" / "helilab_testplugins" / "helilab_testplugins"
MODULE = "helilab_test_pendulum"

PENDULUM = (PLUGINS / "pendulum.py").read_text()  # the test plug-in package's module, flown here from a bare file

EXPERIMENT = {
    "name": "pendulum_chain",
    "description": "two pendulums in a serial chain (vehicle plugin test)",
    "fleet": [{"id": "pend1", "type": "pendulum"}, {"id": "pend2", "type": "pendulum", "params": {"set": "pendulum-lab", "m": 0.22}}],
    "topology": "serial",
    "design": {"Q": [10.0, 1.0, 100.0], "R": [1.0], "strategies": ["serial"]},
    "reference": {"angle": [{"step": {"time": 0.1, "magnitude": 5.0}}]},
    "plant": {"model": "nonlinear", "saturation": True, "seed": 3, "noise": {"angle": 0.01}, "encoder_counts": 4096},
    "run": {"duration": 1.0, "control_rate": 500, "integration_step": 0.001},
}


@pytest.fixture
def plugin_env(tmp_path):
    (tmp_path / "plugin").mkdir()
    (tmp_path / "plugin" / f"{MODULE}.py").write_text(PENDULUM)
    path = os.pathsep.join([str(tmp_path / "plugin"), str(ROOT), os.environ.get("PYTHONPATH", "")])
    return {**os.environ, "PYTHONPATH": path, "HELILAB_PLUGINS": MODULE,
            "HELILAB_KERNEL_CACHE": str(tmp_path / "kernels")}


def fleet(env, *args, timeout=600):
    out = subprocess.run([sys.executable, "-m", "fleet.cli", *args], env=env, capture_output=True, text=True,
                         timeout=timeout, stdin=subprocess.DEVNULL)
    assert out.returncode == 0, out.stdout + out.stderr
    return out


def test_plugin_vehicle_flies_in_simulation_and_lockstep_bus_run(tmp_path, plugin_env):
    experiment = tmp_path / "pendulum_chain.yaml"
    experiment.write_text(yaml.safe_dump(EXPERIMENT, sort_keys=False))
    listed = fleet(plugin_env, "model", "pendulum", "--json")
    model = json.loads(listed.stdout)
    assert model["states"] == ["angle", "rate"] and model["u0"][0] == pytest.approx(0.2 * 9.81 * 0.3 * np.sin(0.3))

    fleet(plugin_env, "run", str(experiment), "--out", str(tmp_path / "sim"), "--backend", "sim")
    fleet(plugin_env, "run", str(experiment), "--out", str(tmp_path / "bus"), "--backend", "bus", "--mode", "lockstep")

    sim = json.loads((tmp_path / "sim" / "report.json").read_text())
    bus = json.loads((tmp_path / "bus" / "report.json").read_text())
    assert bus["status"] == "completed", bus.get("message")
    assert sim["errors"] == bus["errors"]
    with np.load(tmp_path / "sim" / "log.npz") as a, np.load(tmp_path / "bus" / "log.npz") as b:
        np.testing.assert_array_equal(a["x"], b["x"])
        np.testing.assert_array_equal(a["u"], b["u"])
        # both flew: pend1 towards the 5 deg (0.087 rad) step, pend2 after pend1
        z = a["z"][-1, :, 0]
        assert 0.5 * 0.087 < z[0] < 1.2 * 0.087 and 0.2 * z[0] < z[1] < z[0]
    assert (tmp_path / "kernels").is_dir()  # the run's kernels went to its own cache


def test_listing_vehicle_types_imports_no_numerics():
    code = ("import sys, fleet.cli, vehicles; names = vehicles.type_names(); "
            "heavy = sorted(m for m in ('numba', 'numpy', 'scipy') if m in sys.modules); "
            "print(','.join(names)); print(','.join(heavy))")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    env.pop("HELILAB_PLUGINS", None)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    names, heavy = out.stdout.splitlines()
    assert names.split(",")[:3] == ["tandem3dof", "vstand_yaw", "vstand_rotor"]
    assert heavy == ""


def test_entry_point_type_is_listed_without_importing_it(tmp_path):
    """A package's ``helilab.vehicles`` entry point names the type; its module loads on first get_type."""
    (tmp_path / f"{MODULE}.py").write_text(PENDULUM)
    info = tmp_path / "helilab_test_pendulum-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: helilab-test-pendulum\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[helilab.vehicles]\npendulum = {MODULE}\n")
    code = ("import sys, vehicles; names = vehicles.type_names(); "
            f"print(','.join(names)); print('numba' in sys.modules, {MODULE!r} in sys.modules); "
            "t = vehicles.get_type('pendulum'); print(t.description, vehicles.type_names().index('pendulum'))")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT), os.environ.get("PYTHONPATH", "")]),
           "HELILAB_KERNEL_CACHE": str(tmp_path / "kernels")}
    env.pop("HELILAB_PLUGINS", None)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    names, loaded, described = out.stdout.splitlines()
    assert names.split(",")[:3] == ["tandem3dof", "vstand_yaw", "vstand_rotor"] and "pendulum" in names.split(",")
    assert loaded == "False False"
    assert described.startswith("one-axis pendulum") and int(described.split()[-1]) >= 3


def test_unknown_type_and_unimportable_plugin_are_named():
    import vehicles
    from vehicles.base import VehicleType

    class Local(VehicleType):  # kernels of a class inside a function cannot be cached or imported by rigs
        name = "local_type"
        check_physical = trim = input_limits = None

    with pytest.raises(vehicles.ModelError, match="define .*Local at the top level of an importable module"):
        vehicles.register(Local())
    assert "local_type" not in vehicles.type_names()

    with pytest.raises(vehicles.ModelError, match=r"unknown vehicle type 'glider'; known: .*tandem3dof"):
        vehicles.get_type("glider")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "HELILAB_PLUGINS": "no_such_helilab_plugin"}
    out = subprocess.run([sys.executable, "-m", "fleet.cli", "model", "tandem3dof"], env=env, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode != 0
    assert "HELILAB_PLUGINS: cannot import plugin module 'no_such_helilab_plugin'" in out.stderr
    assert "Traceback" not in out.stderr
