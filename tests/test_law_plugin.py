"""A control law from outside helilab: its own module registers its model, builder and compiled kernel,
and the controller kernel's law dispatch is generated to call it, with no edit elsewhere.

The test writes the law (an LQ regulator plus a constant input bias added by its kernel each tick) to
a module in a temporary directory, imports it before the command line, and flies a pallett-style
fleet of two stands with ``fleet run`` in the simulator, in a process with its own kernel cache. With
a zero bias the law must fly exactly as the built-in ``state_feedback`` LQ law (same gains), and with
a bias every command of the first tick must differ from it by that bias.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
PLUGINS = ROOT / "tests" / "plugins" / "helilab_testplugins" / "helilab_testplugins"
MODULE = "helilab_test_biased_law"

LAW = (PLUGINS / "biased_law.py").read_text()  # the test plug-in package's module, flown here from a bare file


def experiment(controller: dict) -> dict:
    doc = yaml.safe_load((ROOT / "experiments" / "pallett_height_step.yaml").read_text())
    doc["fleet"] = [{"id": f"stand{k}", "type": "vstand_rotor", "params": {"set": "vstand_rotor-pallett", "z0": 0.75},
                     "controller": controller} for k in (1, 2)]
    doc["topology"] = {"edges": [{"follower": "stand1", "source": "reference"},
                                 {"follower": "stand2", "source": "reference"}]}
    doc["plant"]["input_resolution"] = 0.0
    doc["run"]["duration"] = 2.0
    return doc


@pytest.mark.slow
def test_a_law_registered_by_its_own_module_flies_through_the_generated_dispatch(tmp_path):
    (tmp_path / "plugin").mkdir()
    (tmp_path / "plugin" / f"{MODULE}.py").write_text(LAW)
    env = {**os.environ, "HELILAB_KERNEL_CACHE": str(tmp_path / "kernels"),
           "PYTHONPATH": os.pathsep.join([str(tmp_path / "plugin"), str(ROOT), os.environ.get("PYTHONPATH", "")])}
    runs = {"lq": {"type": "state_feedback", "design": "lq", "Q": 500, "R": 0.25},
            "zero": {"type": "biased_lq", "Q": 500, "R": 0.25, "bias": 0.0},
            "biased": {"type": "biased_lq", "Q": 500, "R": 0.25, "bias": 3.0}}
    for name, controller in runs.items():
        path = tmp_path / f"{name}.yaml"
        path.write_text(yaml.safe_dump(experiment(controller), sort_keys=False))
        code = (f"import {MODULE}\nfrom fleet.cli import main\n"
                f"raise SystemExit(main(['run', {str(path)!r}, '--out', {str(tmp_path / name)!r}, '--quiet']))")
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=900,
                             stdin=subprocess.DEVNULL, cwd=tmp_path)
        assert out.returncode == 0, out.stdout + out.stderr
    generated = list((tmp_path / "kernels").glob("plant_*.py"))
    assert generated and f"from {MODULE} import bias_kernel as _law_" in generated[0].read_text()
    with np.load(tmp_path / "lq" / "log.npz") as a, np.load(tmp_path / "zero" / "log.npz") as b, \
            np.load(tmp_path / "biased" / "log.npz") as c:
        np.testing.assert_array_equal(a["u"], b["u"])
        np.testing.assert_array_equal(a["x"], b["x"])
        np.testing.assert_allclose(c["u"][0] - a["u"][0], 3.0, rtol=0, atol=1e-12)
