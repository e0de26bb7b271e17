"""Run the test suite several times in a row with every CPU kept busy by a hog, and say how each run went.

The hog is one busy-loop process per core (``--hogs``, default ``os.cpu_count()``) at the suite's own
priority, as ``stress --cpu N`` would load the machine. The suite is the command README.md gives
(``python3 -m pytest -q``); extra pytest arguments follow ``--``. Every hog is ended by its PID when the
runs finish or the script is interrupted.

Usage::

    python3 scripts/suite_under_load.py --runs 3 --out /tmp/under-load.json [-- -x -m "not browser"]

Writes ``--out`` (JSON: per run the exit code, wall seconds, the suite's summary line, the failed test
ids, and the load average and CPU seconds (rusage of the suite's processes) it ran under). Exit code 0
only if every run passed.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

HOG = "while True:\n    pass\n"
SUITE = [sys.executable, "-m", "pytest", "-q", "-rfE"]  # README's command; -rfE lists what failed
SUMMARY = re.compile(r"^=*\s*(\d+ (passed|failed).*?)\s*=*$")
FAILED = re.compile(r"^(FAILED|ERROR) (\S+)")


def start_hogs(count: int) -> list[subprocess.Popen]:
    """``count`` busy-loop processes (a CPU each), in their own process group."""
    return [subprocess.Popen([sys.executable, "-c", HOG], stdin=subprocess.DEVNULL, start_new_session=True)
            for _ in range(count)]


def stop_hogs(hogs: list[subprocess.Popen]) -> None:
    """End every hog by its PID, then reap it (bounded: SIGKILL after 5 s)."""
    for hog in hogs:
        if hog.poll() is None:
            hog.terminate()
    for hog in hogs:
        try:
            hog.wait(timeout=5)
        except subprocess.TimeoutExpired:
            hog.kill()
            hog.wait(timeout=5)


def run_suite(extra: list[str], cwd: Path, log: Path) -> dict:
    """One run of the suite with output to ``log``; its exit code, wall time, summary and failures."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    load0 = os.getloadavg()[0]
    t0 = time.monotonic()
    with open(log, "w") as out:
        code = subprocess.call(SUITE + extra, cwd=cwd, stdout=out, stderr=subprocess.STDOUT)
    wall = time.monotonic() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    lines = log.read_text(errors="replace").splitlines()
    summary = next((m.group(1) for line in reversed(lines) if (m := SUMMARY.match(line.strip()))), None)
    failed = [m.group(2) for line in lines if (m := FAILED.match(line))]
    return {"exit_code": code, "wall_s": round(wall, 1), "summary": summary, "failed": failed,
            "cpu_s": round((after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime), 1),
            "load_average_start": round(load0, 2), "load_average_end": round(os.getloadavg()[0], 2),
            "log": str(log)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=3, help="runs of the suite in a row (default 3)")
    p.add_argument("--hogs", type=int, default=os.cpu_count() or 1, help="busy-loop processes (default: one per CPU)")
    p.add_argument("--out", type=Path, required=True, help="JSON summary to write")
    p.add_argument("--cwd", type=Path, default=Path(__file__).resolve().parents[1],
                   help="project folder to run the suite in (default: this checkout)")
    p.add_argument("extra", nargs="*", help="extra pytest arguments (after --)")
    args = p.parse_args(argv)
    if args.runs < 1 or args.hogs < 0:
        p.error("--runs must be >= 1 and --hogs >= 0")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # run the finally below on a kill too
    hogs = start_hogs(args.hogs)
    runs: list[dict] = []
    try:
        for k in range(args.runs):
            result = run_suite(args.extra, args.cwd, args.out.with_name(f"{args.out.stem}-run{k + 1}.log"))
            runs.append(result)
            print(f"run {k + 1}/{args.runs}: exit {result['exit_code']}, {result['wall_s']:.0f} s, "
                  f"{result['summary']}, load {result['load_average_end']}", flush=True)
            tmp = args.out.with_name(args.out.name + ".tmp")
            tmp.write_text(json.dumps({"hogs": args.hogs, "cpus": os.cpu_count(), "command": SUITE[1:] + args.extra,
                                       "runs": runs}, indent=2))
            os.replace(tmp, args.out)
    finally:
        stop_hogs(hogs)
    return 0 if runs and all(r["exit_code"] == 0 for r in runs) and len(runs) == args.runs else 1


if __name__ == "__main__":
    sys.exit(main())
