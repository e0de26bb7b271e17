"""Ctrl-C pressed again and again while ``fleet run`` writes its report (real SIGINTs to a real
process, in-process simulation and bus): the writing is not cut short, ``report.json`` says
``interrupted at t = ...``, ``log.npz`` is there, no temporary file is left, exit code 130."""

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
from test_interrupt import check_folder, long_experiment

ROOT = Path(__file__).resolve().parents[1]


def interrupt_repeatedly(args: list[str], ready: bytes, timeout: float = 180.0, flying: Path | None = None
                         ) -> tuple[int, str]:
    """Run ``fleet ARGS`` with stderr on a pty; once ``ready`` shows there (or in the file ``flying``),
    SIGINT every 20 ms until it exits: the first ends the run, the others fall into the writing."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))  # tqdm draws nothing 0 wide
    proc = subprocess.Popen([sys.executable, "-m", "fleet.cli", *args], stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=slave)
    os.close(slave)
    seen, sent = b"", 0
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if select.select([master], [], [], 0.02)[0]:
                try:
                    seen += os.read(master, 65536)
                except OSError:
                    break
            go = ready in seen if flying is None else flying.is_file() and ready in flying.read_bytes()
            if sent or go:
                try:
                    os.kill(proc.pid, signal.SIGINT)
                    sent += 1
                except ProcessLookupError:
                    break
        code = proc.wait(timeout=60)
        while select.select([master], [], [], 0.1)[0]:
            try:
                chunk = os.read(master, 65536)
            except OSError:
                break
            if not chunk:
                break
            seen += chunk
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)
        os.close(master)
    text = seen.decode(errors="replace")
    assert sent > 1, text[-2000:]
    return code, text


@pytest.mark.slow
def test_ctrl_c_again_and_again_while_the_report_is_written(tmp_path):
    out = tmp_path / "out"
    path = long_experiment(tmp_path, ["serial"])
    doc = yaml.safe_load(path.read_text())
    doc.setdefault("outputs", {})["figures"] = True  # the figure makes the writing take a while
    path.write_text(yaml.safe_dump(doc))
    code, text = interrupt_repeatedly(["run", str(path), "--out", str(out)], b"sim s", timeout=120)
    assert code == 130, text[-2000:]
    assert "Traceback" not in text, text[-2000:]
    check_folder(out, 2000.0)


@pytest.mark.bus
@pytest.mark.slow
@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_ctrl_c_again_and_again_in_a_bus_run(tmp_path, mode):
    doc = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())
    doc["run"]["duration"] = 30.0
    doc["design"]["strategies"] = ["serial"]
    doc["backend"] = {"type": "bus", "mode": mode}
    path = tmp_path / "bus.yaml"
    path.write_text(yaml.safe_dump(doc))
    out = tmp_path / "out"
    # the rig host says "running run N" once the run flies (its log is in out/bus)
    code, text = interrupt_repeatedly(["run", str(path), "--out", str(out)], b"running run",
                                      flying=out / "bus" / "host-rig.log")
    assert code == 130, text[-2000:]
    assert "Traceback" not in text, text[-2000:]
    report = json.loads((out / "report.json").read_text())
    assert report["status"].startswith("interrupted at t = "), report["status"]
    with np.load(out / "log.npz") as log:
        assert json.loads(str(log["meta"]))["status"] == report["status"] and np.isfinite(log["t"]).all()
    assert not [p.name for p in out.iterdir() if ".tmp" in p.name or p.name.startswith(".")]


def test_signals_faster_than_stderr_takes_a_line_are_counted_not_nested(monkeypatch):
    """A SIGINT whose handler comes while the previous one's line is still being written (a slow or
    blocked stderr) only counts: printing in its turn, each handler one frame deeper, ended in
    RecursionError when Ctrl-C was held down."""
    import builtins

    from fleet.interrupts import Interrupts

    guard = Interrupts()
    guard.doing = "writing report.json, log.npz"
    lines = []
    real_print = builtins.print

    def slow_stderr(*args, **kwargs):  # the next signal arrives in the middle of every line
        if kwargs.get("file") is not sys.stderr:
            return real_print(*args, **kwargs)
        lines.append(args)
        if guard.count < 5000:
            guard._count(signal.SIGINT, None)

    monkeypatch.setattr(builtins, "print", slow_stderr)
    guard._count(signal.SIGINT, None)
    assert guard.count == 2 and len(lines) == 1
    guard._count(signal.SIGINT, None)  # a later signal, after the line: said again
    assert guard.count == 4 and len(lines) == 2
