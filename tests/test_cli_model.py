"""``fleet --help`` and ``fleet model`` from a real process."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest


def fleet(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fleet.cli", *args], capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("vehicle", ["tandem3dof", "vstand_yaw", "vstand_rotor"])
def test_model_json_has_the_documented_keys(vehicle):
    proc = fleet("model", vehicle, "--json")
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    for key in ("vehicle", "states", "inputs", "outputs", "x0", "u0", "A", "B", "H"):
        assert key in data
    A, B, H = (np.array(data[k]) for k in "ABH")
    assert A.shape == (len(data["states"]),) * 2 and B.shape == (len(data["states"]), len(data["inputs"]))
    assert H.shape == (len(data["outputs"]), len(data["states"]))


def test_model_table_and_overrides():
    proc = fleet("model", "tandem3dof", "--set", "m_h=1.6")
    assert proc.returncode == 0
    # hover voltage per motor of the heavier body: 2 K_f V l_a = g (m_h l_a - m_w l_w) (the elevation
    # equation at rest, Liu & Nowotny eq 2), with Table 1's g = 9.8, l_a = 0.65, m_w = 1.87, l_w = 0.47,
    # K_f = 0.625 and m_h = 1.6: 9.8 (1.04 - 0.8789) / 0.8125 = 1.943114 V
    hover = 9.8 * (1.6 * 0.65 - 1.87 * 0.47) / (2 * 0.625 * 0.65)
    printed = {line.split()[1]: float(line.split()[2]) for line in proc.stdout.splitlines() if line.strip().startswith("u0 ")}
    assert printed == {"V_f": pytest.approx(hover, rel=1e-5), "V_b": pytest.approx(hover, rel=1e-5)}
    heavy = json.loads(fleet("model", "tandem3dof", "--set", "m_h=1.6", "--json").stdout)
    assert heavy["u0"] == pytest.approx([hover, hover], rel=1e-12)
    data = json.loads(fleet("model", "tandem3dof", "--json").stdout)
    assert data["B"][3][0] == pytest.approx(0.398, rel=0.01)
    assert data["B"][4][0] == pytest.approx(2.44, rel=0.01)
    assert data["A"][5][1] == pytest.approx(-0.526, rel=0.01)


@pytest.mark.parametrize("args, message", [
    (["model", "quadcopter"], "unknown vehicle type 'quadcopter'"),
    (["model", "tandem3dof", "--set", "m_h=-1"], "params.m_h: must be > 0, got -1"),
    (["model", "tandem3dof", "--set", "mass=1"], "params.mass: unknown parameter"),
    (["model", "tandem3dof", "--set", "m_h"], "expected KEY=VALUE"),
    (["model", "tandem3dof", "--params", "nowhere.yaml"], "parameter set 'nowhere.yaml'"),
])
def test_model_refuses_bad_input(args, message):
    proc = fleet(*args)
    assert proc.returncode == 2 and message in proc.stderr
