"""Ctrl-C at every phase of a real ``fleet run`` / ``fleet compare`` (real SIGINTs to real processes,
stderr a pipe as in a log file): every interrupt leaves a report.json marked interrupted with what was
flown (nothing, before the tick loop), and the process says on stderr what it is still doing.
Signals are sent when a condition is seen (a file in the output folder, a line on stderr)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Callable

import numpy as np
import pytest
import yaml

from waits import wait_until

ROOT = Path(__file__).resolve().parents[1]


def experiment(tmp_path: Path, duration: float, strategies: list[str], figures: bool = False, **extra) -> Path:
    doc = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())
    doc["run"]["duration"] = duration
    doc["design"]["strategies"] = {name: doc["design"]["strategies"].get(name) for name in strategies}
    doc.setdefault("outputs", {})["figures"] = figures
    doc.update(extra)
    path = tmp_path / "x.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


class Fleet:
    """``fleet ARGS`` with stdout and stderr on pipes; stderr lines collected with their arrival times."""

    def __init__(self, *args: str):
        env = {**os.environ, "HELILAB_PROGRESS_EVERY": "0",
               "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
        self.proc = subprocess.Popen([sys.executable, "-m", "fleet.cli", *args], stdin=subprocess.DEVNULL,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
        self.args = args
        self.lines: list[tuple[float, str]] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            self.lines.append((time.monotonic(), line.rstrip("\n")))

    def wait_for(self, condition: Callable[[], bool], timeout: float = 120.0) -> None:
        """Until ``condition()`` holds; fails at once if the process exits first, either way with its stderr."""
        def met() -> bool:
            if condition():
                return True
            assert self.proc.poll() is None, "exited before the condition: " + self.text()[-2000:]
            return False
        wait_until(met, timeout, f"the condition during `fleet {' '.join(self.args)}`",
                   detail=lambda: self.text()[-2000:])

    def saw(self, text: str) -> bool:
        return any(text in line for _, line in self.lines)

    def interrupt(self) -> float:
        self.proc.send_signal(signal.SIGINT)
        return time.monotonic()

    def finish(self, timeout: float = 120.0) -> tuple[int, float]:
        try:
            code = self.proc.wait(timeout=timeout)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait(timeout=10)
        ended = time.monotonic()
        self._reader.join(timeout=10)
        return code, ended

    def text(self) -> str:
        return "\n".join(line for _, line in self.lines)

    def first(self, text: str) -> float:
        return next(t for t, line in self.lines if text in line)


def report(folder: Path) -> dict:
    return json.loads((folder / "report.json").read_text())


def assert_nothing_flown(folder: Path) -> None:
    rep = report(folder)
    assert rep["status"] == "interrupted before tick 0", rep["status"]
    assert "nothing was flown" in rep["message"]
    with np.load(folder / "log.npz") as log:
        assert log["t"].size == 0 and json.loads(str(log["meta"]))["status"] == rep["status"]
    assert not [p.name for p in folder.iterdir() if ".tmp" in p.name or p.name.startswith(".")]


def test_ctrl_c_before_the_tick_loop_leaves_a_report_marked_interrupted(tmp_path):
    out = tmp_path / "out"
    run = Fleet("run", str(experiment(tmp_path, 5.0, ["decentralized"])), "--out", str(out))
    run.wait_for(lambda: (out / "experiment.yaml").is_file())  # written before the linearisation and design
    run.interrupt()
    code, _ = run.finish()
    assert code == 130, run.text()
    assert_nothing_flown(out)
    assert run.saw(f"fleet run: interrupted: writing report.json, log.npz in {out} (nothing was flown)")
    assert run.saw("fleet run: error: ") and "Traceback" not in run.text()


def test_ctrl_c_in_the_tick_loop_says_at_once_what_is_still_written(tmp_path):
    out = tmp_path / "out"
    run = Fleet("run", str(experiment(tmp_path, 2000.0, ["serial"], figures=True)), "--out", str(out))
    run.wait_for(lambda: run.saw(" sim s ("))
    sent = run.interrupt()
    code, ended = run.finish()
    assert code == 130, run.text()
    said = run.first("fleet run: interrupted: writing report.json, log.npz, liu2006_elevation_step-serial.png in ")
    assert sent < said < ended and said - sent < 0.5 * (ended - sent) + 1.0, (said - sent, ended - sent)
    rep = report(out)
    assert rep["status"].startswith("interrupted at t = ") and (out / "liu2006_elevation_step-serial.png").is_file()
    assert "(the run up to t = " in run.text()


def test_ctrl_c_while_writing_keeps_every_file_whole_and_says_what_it_still_writes(tmp_path):
    out = tmp_path / "out"
    run = Fleet("run", str(experiment(tmp_path, 3.0, ["serial"], figures=True)), "--out", str(out))
    run.wait_for(lambda: (out / "report.json").is_file())  # the first file written; then log.npz, the figure
    run.interrupt()
    code, _ = run.finish()
    assert code == 130, run.text()
    assert run.saw("fleet run: interrupted: still writing report.json, log.npz, liu2006_elevation_step-serial.png")
    assert report(out)["status"] == "completed"  # the whole run was flown; it is written whole
    with np.load(out / "log.npz") as log:
        assert log["t"].size == 3001
    assert (out / "liu2006_elevation_step-serial.png").stat().st_size > 10_000
    assert not [p.name for p in out.iterdir() if ".tmp" in p.name or p.name.startswith(".")]


def test_ctrl_c_while_a_comparison_is_designed_leaves_an_interrupted_first_report(tmp_path):
    out = tmp_path / "out"
    run = Fleet("compare", str(experiment(tmp_path, 5.0, ["serial", "decentralized"])), "--out", str(out))
    run.wait_for(lambda: (out / "experiment.yaml").is_file())
    run.interrupt()
    code, _ = run.finish()
    assert code == 130, run.text()
    assert_nothing_flown(out / "serial")
    assert list(json.loads((out / "compare.json").read_text())) == ["serial"]
    assert not (out / "decentralized").exists()


def test_ctrl_c_in_a_comparisons_tick_loop_says_what_it_still_writes(tmp_path):
    out = tmp_path / "out"
    run = Fleet("compare", str(experiment(tmp_path, 2000.0, ["serial", "decentralized"])), "--out", str(out))
    run.wait_for(lambda: run.saw(" sim s ("))
    run.interrupt()
    code, _ = run.finish()
    assert code == 130, run.text()
    assert run.saw(f"fleet compare: interrupted: writing report.json, log.npz in {out / 'serial'} (the run up to t = ")
    assert run.saw(f"fleet compare: interrupted: writing compare.json in {out}")
    assert report(out / "serial")["status"].startswith("interrupted at t = ")
    assert list(json.loads((out / "compare.json").read_text())) == ["serial"]


@pytest.mark.bus
def test_ctrl_c_while_a_bus_run_starts_its_rigs_leaves_a_report_marked_interrupted(tmp_path):
    out = tmp_path / "out"
    path = experiment(tmp_path, 5.0, ["decentralized"], backend={"type": "bus", "mode": "lockstep"})
    run = Fleet("run", str(path), "--out", str(out))
    run.wait_for(lambda: any((out / "bus").glob("*params.yaml")) if (out / "bus").is_dir() else False)
    run.interrupt()  # the rig processes are starting: no tick has been flown
    code, _ = run.finish()
    assert code == 130, run.text()
    assert_nothing_flown(out)
    assert run.saw(f"fleet run: interrupted: writing report.json, log.npz in {out} (nothing was flown)")


@pytest.mark.bus
def test_ctrl_c_in_a_bus_runs_tick_loop_says_what_it_still_writes(tmp_path):
    out = tmp_path / "out"
    path = experiment(tmp_path, 30.0, ["decentralized"], backend={"type": "bus", "mode": "lockstep"})
    run = Fleet("run", str(path), "--out", str(out))
    run.wait_for(lambda: run.saw(" [bus lockstep]: "))
    run.interrupt()
    code, _ = run.finish()
    assert code == 130, run.text()
    assert run.saw(f"fleet run: interrupted: writing report.json, log.npz in {out} (the run up to t = ")
    assert report(out)["status"].startswith("interrupted at t = ")
