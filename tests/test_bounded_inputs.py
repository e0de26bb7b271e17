"""Hostile configuration files get one clear line naming the file, before anything is allocated:
control characters in any configuration file, overflowing numbers, sweep files and parameter-set
files beyond their bounds (nesting, scenarios, steps, samples). Memory-hungry cases run in a
subprocess under an address-space limit, so the old code fails the test instead of the machine."""

from __future__ import annotations

import resource
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

import fleet

ROOT = Path(__file__).resolve().parents[1]
#: the tree whose fleet package is imported (subprocesses run the same code)
CODE = Path(fleet.__file__).resolve().parents[1]
ELEVATION = ROOT / "experiments" / "liu2006_elevation_step.yaml"
#: address space of a limited subprocess: far more than a refusal needs, far less than the blow-ups
LIMIT = 3 * 1024**3


def fleet(*args: str, cwd: Path, limit: int = LIMIT, timeout: float = 120.0) -> subprocess.CompletedProcess:
    """``python -m fleet.cli ARGS`` in a subprocess with RLIMIT_AS ``limit`` bytes."""
    def cap():
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    return subprocess.run([sys.executable, "-m", "fleet.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, preexec_fn=cap, env={"PYTHONPATH": str(CODE), "PATH": "/usr/bin:/bin",
                                                                "NUMBA_CACHE_DIR": str(cwd / "numba")})


def one_error_line(proc: subprocess.CompletedProcess, command: str, names: str) -> str:
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    assert "Traceback" not in proc.stderr, proc.stderr[-2000:]
    lines = [ln for ln in proc.stderr.splitlines() if not ln.startswith(f"fleet {command}: warning:")]
    assert len(lines) == 1 and lines[0].startswith(f"fleet {command}: error: "), proc.stderr
    assert names in lines[0], lines[0]
    return lines[0]


# ------------------------------------------------------------ control characters, overflow
def test_control_character_in_an_experiment_is_one_line(tmp_path):
    path = tmp_path / "x.yaml"
    path.write_text(ELEVATION.read_text().replace("name: ", "name: \x07", 1))
    line = one_error_line(fleet("run", str(path), "--out", str(tmp_path / "out"), cwd=tmp_path), "run", str(path))
    assert "#x0007" in line


def test_control_character_in_a_rig_configuration_is_one_line(tmp_path):
    path = tmp_path / "rig.yaml"
    path.write_text("safety:\n  max_elevation: \x01\n")
    proc = fleet("rig", "--id", "heli1", "--vehicle", "tandem3dof", "--fleet", "lab", "--rig-config", str(path),
                 cwd=tmp_path)
    assert "#x0001" in one_error_line(proc, "rig", str(path))


def test_control_character_in_a_security_file_is_one_line(tmp_path):
    path = tmp_path / "security.yaml"
    path.write_text("acl:\n  \x1b: []\n")
    one_error_line(fleet("router", "--security", str(path), cwd=tmp_path), "router", str(path))


def test_an_astronomical_delay_is_refused_not_overflowed(tmp_path):
    doc = yaml.safe_load(ELEVATION.read_text())
    doc["plant"]["delay"] = 1e308
    path = tmp_path / "x.yaml"
    path.write_text(yaml.safe_dump(doc))
    line = one_error_line(fleet("run", str(path), "--out", str(tmp_path / "out"), cwd=tmp_path), "run", str(path))
    assert "plant.delay" in line and "not shorter than the run" in line


# ------------------------------------------------------------------------ sweep files
NESTED = "parameters: " + "[" * 5000 + "]" * 5000 + "\n"


@pytest.mark.parametrize("text, expected", [
    ("parameters:\n  m: {target: params.m_h, low: 1, high: 2, steps: 1.0e+9}\n",
     "parameters.m.steps: Input should be less than or equal to 10000, got 1000000000"),
    ("mode: random\nsamples: 1.0e+10\nparameters:\n  m: {target: params.m_h, distribution: uniform, low: 1, high: 2}\n",
     "samples: Input should be less than or equal to 100000, got 10000000000"),
    ("parameters:\n" + "".join(f"  {n}: {{target: {t}, low: 0.001, high: 0.002, steps: 5000}}\n"
                               for n, t in (("a", "params.m_h"), ("b", "params.K_f"), ("c", "plant.delay"))),
     "this grid would have 125,000,000,000 scenarios (5,000 x 5,000 x 5,000); the limit is 100,000"),
    (NESTED, "nested more than 64 levels deep"),
    ("parameters:\n  m: {target: params.m_h, values: [.nan]}\n", "parameters.m.values[0]"),
], ids=["steps", "samples", "grid", "nesting", "nan"])
def test_sweep_files_beyond_their_bounds_are_refused_before_allocating(tmp_path, text, expected):
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text(text)
    proc = fleet("sweep", str(ELEVATION), "--over", str(sweep), "--out", str(tmp_path / "out"), "--engine", "serial",
                 "--quiet", cwd=tmp_path)
    assert expected in one_error_line(proc, "sweep", str(sweep))


def test_scenarios_times_vehicles_are_bounded_before_drawing(tmp_path):
    from fleet.sweep.run import plan
    from fleet.sweep.spec import SweepError

    sweep = tmp_path / "sweep.yaml"
    sweep.write_text("mode: random\nsamples: 100000\nparameters:\n" + "".join(
        f"  p{k}: {{target: params.m_h, distribution: uniform, low: 1, high: 1.01, relative: true}}\n"
        for k in range(10)))
    with pytest.raises(SweepError, match=r"100,000 scenarios writing 30 values each .* the limit is 2,000,000"):
        plan(ELEVATION, sweep)


def test_a_tuning_robust_sweep_file_is_bounded_too(tmp_path):
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text(NESTED)
    proc = fleet("tune", str(ELEVATION), "--out", str(tmp_path / "out"), "--robust", str(sweep), "--trials", "1",
                 "--quiet", cwd=tmp_path)
    assert "nested more than 64 levels deep" in one_error_line(proc, "tune", str(sweep))


@pytest.mark.parametrize("text, expected", [
    ("vehicle: tandem3dof\nparams: " + "[" * 5000 + "]" * 5000 + "\n", "nested more than 64 levels deep"),
    ("vehicle: tandem3dof\nparams: {m_h: \x07}\n", "#x0007"),
    ("a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n" + "".join(
        f"{chr(98 + k)}: &{chr(98 + k)} [{', '.join(['*' + chr(97 + k)] * 10)}]\n" for k in range(7)),
     "expands to more than"),
], ids=["nesting", "control", "aliases"])
def test_parameter_set_files_are_read_bounded(tmp_path, text, expected):
    params = tmp_path / "set.yaml"
    params.write_text(text)
    exp = tmp_path / "x.yaml"
    exp.write_text(ELEVATION.read_text().replace("params: tandem3dof-liu2006", f"params: {params}"))
    line = one_error_line(fleet("run", str(exp), "--out", str(tmp_path / "out"), cwd=tmp_path), "run", str(params))
    assert expected in line and "fleet[0].params" in line


def test_fleet_model_reads_a_parameter_set_file_bounded(tmp_path):
    params = tmp_path / "set.yaml"
    params.write_text("vehicle: tandem3dof\nparams: " + "[" * 5000 + "]" * 5000 + "\n")
    proc = fleet("model", "tandem3dof", "--params", str(params), cwd=tmp_path)
    assert "nested more than 64 levels deep" in one_error_line(proc, "model", str(params))


def test_fleet_rig_reads_its_parameter_set_file_bounded(tmp_path):
    """``fleet rig --params FILE`` reads the file like every other configuration file, before joining the bus."""
    params = tmp_path / "set.yaml"
    params.write_text("a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n" + "".join(
        f"{chr(98 + k)}: &{chr(98 + k)} [{', '.join(['*' + chr(97 + k)] * 10)}]\n" for k in range(7)))
    proc = fleet("rig", "--vehicle", "tandem3dof", "--id", "heli1", "--params", str(params), "--fleet", "lab",
                 "--connect", "tcp/127.0.0.1:9", cwd=tmp_path)
    line = one_error_line(proc, "rig", str(params))
    assert "expands to more than" in line and "rig heli1" in line
