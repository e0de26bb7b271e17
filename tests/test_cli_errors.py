"""A user's mistake is one line and exit code 2; anything else is a bug: its traceback, a line saying it is
a bug and where to report it, and exit code 1 (never a "configuration error" hiding a numpy failure)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from fleet.cli import main

ROOT = Path(__file__).resolve().parents[1]


def fleet(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    return subprocess.run([sys.executable, "-m", "fleet.cli", *args], env=env, capture_output=True, text=True,
                          timeout=300, stdin=subprocess.DEVNULL, cwd=cwd)


def few_poles(tmp_path: Path) -> Path:
    """Pallett's stands with a pole-placement regulator given 2 poles for 5 states (a design error)."""
    doc = yaml.safe_load((ROOT / "experiments" / "pallett_height_step.yaml").read_text())
    doc["fleet"][0]["controller"]["poles"] = [-2.0, -3.0]
    path = tmp_path / "few_poles.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


@pytest.mark.parametrize("args, message", [
    (["run", "missing.yaml", "--out", "o"], "fleet run: error: missing.yaml: cannot read experiment file: No such file"),
    (["model", "tandem3dof", "--set", "m_h"], "fleet model: error: --set 'm_h': expected KEY=VALUE"),
    (["model", "tandem3dof", "--params", "no_such_set.yaml"], "fleet model: error: "),
    (["run", "FEW_POLES", "--out", "o"], "fleet[0].controller: need 5 closed-loop poles (one per state), got 2"),
])
def test_a_user_mistake_is_one_line_and_exit_code_2(tmp_path, args, message):
    args = [str(few_poles(tmp_path)) if a == "FEW_POLES" else a for a in args]
    done = fleet(*args, cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and message in done.stderr, done.stderr
    assert "Traceback" not in done.stderr and "bug" not in done.stderr


@pytest.mark.parametrize("failure", [ValueError("operands could not be broadcast together with shapes (6,) (8,)"),
                                     OSError(9, "Bad file descriptor"), np.linalg.LinAlgError("Singular matrix")],
                         ids=["ValueError", "OSError-without-a-file", "LinAlgError"])
def test_an_injected_bug_shows_its_traceback_and_says_it_is_a_bug(monkeypatch, capsys, failure):
    import vehicles

    def broken(name):
        raise failure

    monkeypatch.setattr(vehicles, "get_type", broken)
    code = main(["model", "tandem3dof"])
    err = capsys.readouterr().err
    assert code == 1, err
    assert err.startswith("Traceback (most recent call last):") and "in broken" in err
    assert f"{type(failure).__name__}: " in err and str(failure.args[-1]) in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("fleet model: this is a bug in helilab") and "please report it" in last
    assert "error:" not in err  # not dressed up as a user's mistake


def test_a_file_the_user_names_that_cannot_be_opened_is_a_user_error(monkeypatch, capsys, tmp_path):
    import vehicles

    def unreadable(name):
        raise PermissionError(13, "Permission denied", str(tmp_path / "params.yaml"))

    monkeypatch.setattr(vehicles, "get_type", unreadable)
    assert main(["model", "tandem3dof"]) == 2
    assert capsys.readouterr().err == f"fleet model: error: {tmp_path / 'params.yaml'}: Permission denied\n"
