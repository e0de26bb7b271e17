"""Small experiments and processes for the sweep tests."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
ELEVATION = ROOT / "experiments" / "liu2006_elevation_step.yaml"


def short_experiment(tmp_path: Path, duration: float = 2.0) -> Path:
    """The shipped elevation experiment, shortened (the step comes at t = 1 s)."""
    doc = yaml.safe_load(ELEVATION.read_text())
    doc["run"]["duration"] = duration
    path = tmp_path / "elevation.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def write_yaml(path: Path, doc: dict) -> Path:
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def env() -> dict:
    return {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}


def start(args: list[str], log: Path) -> subprocess.Popen:
    out = open(log, "wb")
    return subprocess.Popen(args, stdout=out, stderr=subprocess.STDOUT, env=env(), start_new_session=True)


def stop(proc: subprocess.Popen, timeout: float = 10.0) -> None:
    """End a process the test started, by its PID (its own process group: a dask worker's children too)."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout)


PYTHON = sys.executable
