"""A full disk and damaged run folders: nothing recorded is lost or left truncated.

The disk-full tests mount a 2 MiB tmpfs (needs root; skipped with the reason otherwise,
unmounted in teardown) and run real `fleet run` processes writing there.
"""

from __future__ import annotations

import copy
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from procs import safe_events

from fleet.chunks import read_chunks

pytestmark = pytest.mark.bus

ROOT = Path(__file__).resolve().parents[1]
BASE = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())


@pytest.fixture
def small_disk(tmp_path) -> Path:
    """A 2 MiB tmpfs mounted at tmp_path/small."""
    if shutil.which("mount") is None or os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root and the mount command")
    mnt = tmp_path / "small"
    mnt.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mnt)], capture_output=True,
                          text=True, timeout=30)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True, timeout=30)


def experiment(tmp_path: Path, duration: float, rate: float, **doc_changes) -> Path:
    doc = copy.deepcopy(BASE)
    doc["name"] = f"disk-{os.getpid()}-{int(time.monotonic() * 1e3) % 100000}"
    doc["design"]["strategies"] = ["serial"]
    doc["run"] = {"duration": duration, "control_rate": rate}
    doc.update(doc_changes)
    path = tmp_path / "disk.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def fleet(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fleet.cli", *args], capture_output=True, text=True, timeout=timeout)


def test_a_bus_run_whose_disk_fills_up_aborts_cleanly_and_keeps_what_it_recorded(tmp_path, small_disk):
    """The recorder's chunk file fills the disk: the run aborts (every rig lands) with the reason
    in the console and in report.json; the chunks recorded so far stay readable."""
    path = experiment(tmp_path, duration=60.0, rate=1000.0, backend={"type": "bus", "mode": "lockstep"})
    out = small_disk / "out"
    run = fleet("run", str(path), "--out", str(out), "--quiet", timeout=400)
    assert run.returncode == 1, run.stdout + run.stderr
    assert "Traceback" not in run.stderr and "No space left on device" in run.stderr, run.stderr
    assert "aborted: recorder: cannot write" in run.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["status"].startswith("aborted: recorder: cannot write") and report["duration"] > 1.0, report["status"]
    events = safe_events(out)
    assert set(events) == {"heli1", "heli2", "heli3"} and all(e["landed"] for e in events.values()), events
    records, torn = read_chunks(out / "bus" / "truth.chunks")
    assert len(records) > 100 and torn == 0
    assert not list(out.glob(".*.tmp-*")) and not (out / "bus" / "truth.chunks.reserve").exists()
    print(f"MEASURED disk full: stopped at t = {report['duration']:.2f} s with {len(records)} records; "
          f"rigs safe after {max(e['t_safe'] - e['t_trigger'] for e in events.values()):.2f} s")
    copy_dir = tmp_path / "copy"  # somewhere with room: fleet report rebuilds the run from the chunks
    shutil.copytree(out, copy_dir)
    rebuilt = fleet("report", str(copy_dir))
    assert rebuilt.returncode == 0 and "aborted: recorder" in rebuilt.stdout, rebuilt.stdout + rebuilt.stderr


def test_a_simulation_that_cannot_write_its_log_leaves_no_truncated_file(tmp_path, small_disk):
    """A disk with room for report.json but not for log.npz: a clear error, no traceback, and no
    truncated log.npz (nor a temporary file) that `fleet report` would choke on."""
    path = experiment(tmp_path, duration=30.0, rate=1000.0)
    out = small_disk / "sim"
    out.mkdir()
    free = shutil.disk_usage(small_disk).free
    (small_disk / "filler").write_bytes(bytes(max(0, free - 96 * 1024)))
    run = fleet("run", str(path), "--out", str(out), "--quiet")
    assert run.returncode == 1 and "Traceback" not in run.stderr, run.stderr
    assert "cannot write log.npz (No space left on device)" in run.stderr, run.stderr
    assert len(run.stderr.strip().splitlines()) == 1, run.stderr
    assert not (out / "log.npz").exists() and not list(out.glob(".*.tmp-*")), list(out.iterdir())
    assert json.loads((out / "report.json").read_text())["status"] == "completed"
    report = fleet("report", str(out))
    assert report.returncode == 1 and "Traceback" not in report.stderr
    assert "nothing to rebuild the report from" in report.stderr, report.stderr


def test_fleet_report_names_what_is_damaged_in_a_run_folder(tmp_path):
    out = tmp_path / "out"
    run = fleet("run", str(experiment(tmp_path, duration=0.5, rate=200.0)), "--out", str(out), "--quiet")
    assert run.returncode == 0, run.stderr
    data = (out / "log.npz").read_bytes()
    (out / "log.npz").write_bytes(data[: len(data) // 2])  # e.g. a copy cut short
    report = fleet("report", str(out))
    assert report.returncode == 1 and "Traceback" not in report.stderr, report.stderr
    assert f"{out / 'log.npz'}: damaged" in report.stderr


def test_report_json_is_written_after_a_log_that_took_its_room_has_failed(tmp_path, small_disk):
    """The log is written on its own thread while report.json is: on a full disk it can take the room
    report.json needed, then fail and free it. report.json (which holds the reason of an abort) is then
    written again, once the log is done."""
    import errno

    from fleet.commands.run import LogWriter, write_outputs
    from fleet.experiment import load_experiment
    from fleet.sim.harness import empty_log

    exp = load_experiment(experiment(tmp_path, duration=1.0, rate=100.0))
    out = small_disk / "out"
    out.mkdir()
    hog = out / ".log.tmp-hog.npz"  # the log's temporary file, grown until the disk is full

    class LogThatFillsTheDisk(LogWriter):
        def start(self, log) -> None:
            with open(hog, "wb") as f:
                try:
                    while True:
                        f.write(bytes(64 * 1024))
                        f.flush()
                except OSError:
                    pass

        def error(self, log) -> OSError:
            hog.unlink()  # as fleet.output.atomic removes a failed write's temporary file
            return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    log = empty_log(exp, "aborted: recorder: cannot write", "the disk is full")
    report = {"experiment": exp.name, "status": log.status, "message": log.message}
    with LogThatFillsTheDisk(out, exp, "serial") as writer:
        unwritten = write_outputs(out, exp, "serial", log, report, figure=False, log_write=writer)
    assert unwritten == ["log.npz (No space left on device)"]
    assert json.loads((out / "report.json").read_text())["status"] == "aborted: recorder: cannot write"
    assert not list(out.glob(".*.tmp-*"))
