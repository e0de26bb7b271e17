"""Starting and ending the real processes the bus tests run (every one ended by its PID)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

from waits import wait_until


def fleet_process(*args: str, log: Path) -> subprocess.Popen:
    """``python -m fleet.cli ARGS`` with stdout and stderr into ``log``."""
    with open(log, "w") as out:
        return subprocess.Popen([sys.executable, "-m", "fleet.cli", *args], stdout=out, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL)


def stop(proc: subprocess.Popen, grace: float = 10.0) -> None:
    """SIGTERM (the process lands and closes cleanly), SIGKILL after ``grace`` seconds."""
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)


def as_hardware(pid: int, priority: int = 30) -> str:
    """Every thread of process ``pid`` on SCHED_FIFO ``priority`` (above the 20 and 21 of helilab's
    realtime processes, below threaded IRQs), where permitted: a stand-in of hardware, which no CPU load
    delays, then keeps its clock on a loaded host. Threads it starts later inherit it. Says what it got
    (where not permitted, the stand-in runs as a normal process)."""
    param = os.sched_param(priority)
    try:
        for tid in os.listdir(f"/proc/{pid}/task"):
            try:
                os.sched_setscheduler(int(tid), os.SCHED_FIFO, param)
            except ProcessLookupError:
                pass  # the thread ended meanwhile
    except (AttributeError, OSError) as exc:  # not Linux, or not permitted (no CAP_SYS_NICE, RLIMIT_RTPRIO)
        return f"normal (SCHED_FIFO {priority}: {exc})"
    return f"SCHED_FIFO {priority}"


def kill_pid(pid: int) -> None:
    """SIGKILL a process by PID if it still exists."""
    try:
        os.kill(pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def safe_events(out: Path, logs: list[Path] | None = None) -> dict[str, dict]:
    """The rigs' ``safe_state`` events by vehicle, from ``logs`` (default: the rig logs of run ``out``)."""
    events = {}
    for log in (out / "bus").glob("*-rig.log") if logs is None else logs:
        for line in log.read_text().splitlines():
            if line.startswith("{") and '"safe_state"' in line:
                event = json.loads(line)
                events[event["vehicle"]] = event
    return events


def wait_safe(out: Path, vehicles: set[str], timeout: float, logs: list[Path] | None = None) -> dict[str, dict]:
    """:func:`safe_events` once every one of ``vehicles`` is safe (polled every 0.2 s); AssertionError
    naming those still missing after ``timeout`` s."""
    wait_until(lambda: vehicles <= set(safe_events(out, logs)), timeout,
               f"a safe_state event of each of {sorted(vehicles)}", 0.2,
               lambda: f"missing {sorted(vehicles - set(safe_events(out, logs)))}")
    return safe_events(out, logs)
