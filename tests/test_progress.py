"""One progress convention: a bar on a terminal, a line every few seconds anywhere else, and a note
before the simulator is compiled for the first time."""

from __future__ import annotations

import io
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from tqdm import tqdm

from fleet.progress import LineProgress, bar

ROOT = Path(__file__).resolve().parents[1]


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_bar_on_a_terminal_lines_elsewhere_nothing_when_quiet():
    assert isinstance(bar(total=3, stream=Terminal()), tqdm)
    assert isinstance(bar(total=3, stream=io.StringIO()), LineProgress)
    quiet = io.StringIO()
    with bar(total=3, stream=quiet, disable=True) as shown:
        shown.update(3)
    assert quiet.getvalue() == ""


def test_lines_come_every_few_seconds_and_end_with_done():
    out = io.StringIO()
    with LineProgress(total=40, desc="sweep x", unit="scenario", stream=out, every=3600.0) as shown:
        shown.update(10)
    assert out.getvalue() == ""  # work shorter than the period says nothing
    out = io.StringIO()
    with LineProgress(total=40, desc="sweep x", unit="scenario", stream=out, every=0.0) as shown:
        shown.update(10)
        shown.set_postfix_str("best 1.5")
        shown.update(30)
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("sweep x: 10/40 scenario (25 %), ") and "s left" in lines[0]
    assert lines[-1].startswith("sweep x: 40/40 scenario (100 %), ") and lines[-1].endswith("best 1.5, done")
    assert len(lines) == 2


def experiment(tmp_path: Path, duration: float) -> Path:
    doc = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())
    doc["run"]["duration"] = duration
    doc.setdefault("outputs", {})["figures"] = False
    path = tmp_path / "x.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def fleet(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]), **(env or {})}
    return subprocess.run([sys.executable, "-m", "fleet.cli", *args], capture_output=True, text=True, timeout=600,
                          env=env)


def test_a_run_whose_stderr_is_a_pipe_prints_progress_lines(tmp_path):
    proc = fleet("run", str(experiment(tmp_path, 3.0)), "--out", str(tmp_path / "run"),
                 env={"HELILAB_PROGRESS_EVERY": "0"})
    assert proc.returncode == 0, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if "sim s (" in line]
    assert lines[0].startswith("liu2006_elevation_step serial: 1/3 sim s (33 %)")
    assert lines[-1].startswith("liu2006_elevation_step serial: 3/3 sim s (100 %)") and lines[-1].endswith("done")
    assert "compiling the simulator" not in proc.stderr  # the session's runs filled the kernel cache
    quiet = fleet("run", str(experiment(tmp_path, 3.0)), "--out", str(tmp_path / "quiet"), "--quiet",
                  env={"HELILAB_PROGRESS_EVERY": "0"})
    assert quiet.returncode == 0 and quiet.stderr == ""


@pytest.mark.slow
def test_the_first_run_of_a_fresh_install_says_it_compiles_the_simulator(tmp_path):
    fresh = {"NUMBA_CACHE_DIR": str(tmp_path / "numba"), "HELILAB_KERNEL_CACHE": str(tmp_path / "kernels")}
    path = experiment(tmp_path, 0.2)
    first = fleet("run", str(path), "--out", str(tmp_path / "first"), env=fresh)
    assert first.returncode == 0, first.stderr
    assert any(line.startswith("compiling the simulator (first run only, about ") for line in first.stderr.splitlines())
    second = fleet("run", str(path), "--out", str(tmp_path / "second"), env=fresh)
    assert second.returncode == 0 and "compiling" not in second.stderr


def test_a_lockstep_bus_run_whose_stderr_is_a_pipe_prints_progress_lines(tmp_path):
    path = experiment(tmp_path, 1.5)
    doc = yaml.safe_load(path.read_text())
    doc["backend"] = {"type": "bus", "mode": "lockstep"}
    path.write_text(yaml.safe_dump(doc))
    proc = fleet("run", str(path), "--strategy", "decentralized", "--out", str(tmp_path / "bus"),
                 env={"HELILAB_PROGRESS_EVERY": "0"})
    assert proc.returncode == 0, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if " [bus lockstep]: " in line]
    assert lines and lines[-1].endswith("1501/1501 tick (100 %), " + lines[-1].split("(100 %), ")[1])
    assert lines[-1].endswith(", done")
