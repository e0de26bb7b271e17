"""Ctrl-C during an in-process ``fleet run`` / ``fleet compare``: one line on
stderr and no traceback, exit code 130, report.json marked ``interrupted at t = ...`` and log.npz up
to that tick. The command runs on a pseudo-terminal so that its progress bar shows when it simulates;
SIGINT is sent once the bar is there."""

from __future__ import annotations

import fcntl
import json
import os
import pty
import select
import signal
import struct
import subprocess
import sys
import termios
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]


DURATION, PERIOD = 6000.0, 0.01  # s: the long run, and its control period (100 Hz)


def long_experiment(tmp_path: Path, strategies: list[str]) -> Path:
    doc = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())
    doc["run"]["duration"] = DURATION
    # 40 RK4 steps per 10 ms control period: about 10 s of simulation on this two-core host, so the
    # interrupt (1 s after the progress bar shows, which it does after 1 s) falls inside the run, and
    # at 100 Hz the log written after it stays small (a 1 kHz log of the same span took 50 s to write)
    doc["run"]["control_rate"] = 1.0 / PERIOD
    doc["run"]["integration_step"] = 0.00025
    doc["design"]["strategies"] = {name: doc["design"]["strategies"].get(name) for name in strategies}
    path = tmp_path / "long.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def interrupt_when_simulating(args: list[str], timeout: float = 120.0) -> tuple[int, str]:
    """Run ``fleet ARGS`` with stderr on a pty, SIGINT once the progress bar shows 'sim s'."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))  # tqdm draws nothing 0 wide
    proc = subprocess.Popen([sys.executable, "-m", "fleet.cli", *args], stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=slave)
    os.close(slave)
    seen, sent = b"", False
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            ready, _, _ = select.select([master], [], [], 0.2)
            if ready:
                try:
                    chunk = os.read(master, 4096)
                except OSError:  # the child closed the terminal
                    break
                if not chunk:
                    break
                seen += chunk
            if not sent and b"sim s" in seen:
                time.sleep(1.0)  # a few chunks into the run
                os.kill(proc.pid, signal.SIGINT)
                sent = True
            if proc.poll() is not None and not ready:
                break
        code = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)
        os.close(master)
    assert sent, f"the run never showed its progress bar: {seen.decode(errors='replace')[-2000:]}"
    return code, seen.decode(errors="replace")


def check_folder(folder: Path, duration: float) -> float:
    report = json.loads((folder / "report.json").read_text())
    assert report["status"].startswith("interrupted at t = "), report["status"]
    t_stop = float(report["status"].split("=")[1].split()[0])
    assert 0.0 < t_stop < duration
    with np.load(folder / "log.npz") as log:
        t = log["t"]
        meta = json.loads(str(log["meta"]))
        assert meta["status"] == report["status"]
        assert t.size > 0 and np.isfinite(t).all() and np.isfinite(log["z"]).all()
        assert t[-1] == pytest.approx(t_stop - PERIOD, abs=1e-6)  # last logged tick: the one before t_stop
    assert not [p.name for p in folder.iterdir() if ".tmp" in p.name or p.name.startswith(".")]
    return t_stop


@pytest.mark.slow
def test_ctrl_c_during_run(tmp_path):
    out = tmp_path / "out"
    code, stderr = interrupt_when_simulating(["run", str(long_experiment(tmp_path, ["serial"])), "--out", str(out)])
    assert code == 130
    assert "liu2006_elevation_step serial:" in stderr  # the progress bar names experiment and strategy
    assert "Traceback" not in stderr
    lines = [ln for ln in stderr.replace("\r", "\n").splitlines() if "error" in ln or "interrupted" in ln]
    assert len(lines) == 2 and "interrupted at t = " in lines[1], stderr[-2000:]
    assert lines[0].startswith("fleet run: interrupted: writing report.json, log.npz")  # what it still does
    assert "fleet run: error: " in lines[1]  # the one prefix of every error
    check_folder(out, DURATION)


@pytest.mark.slow
def test_ctrl_c_during_compare(tmp_path):
    out = tmp_path / "out"
    code, stderr = interrupt_when_simulating(["compare", str(long_experiment(tmp_path, ["serial", "decentralized"])),
                                              "--out", str(out)])
    assert code == 130
    assert "Traceback" not in stderr
    check_folder(out / "serial", DURATION)
    compared = json.loads((out / "compare.json").read_text())
    assert list(compared) == ["serial"]  # the strategy after the interrupt is not flown
    assert not (out / "decentralized").exists()
