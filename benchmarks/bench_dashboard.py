"""What a connected ``fleet dashboard`` costs the rigs: deadline misses of one realtime run with
and without it, measured in the same session.

The same realtime experiment (N = 3 tandem3dof, serial strategy, every rig and agent its own
process, joined to a ``fleet router`` on loopback) is flown alternately without a dashboard and
with ``fleet dashboard`` subscribed (its tap reads the rigs' ``truth``, about 100 messages per
second per rig, which the router then delivers twice), ``--repeat`` pairs so that the host's
drift over the session shows and the medians compare like with like; then once with the
dashboard and a headless Chromium showing the page (the charts drawing on the same two cores).
Printed per run: deadline misses (rig ticks whose command came after the next tick was due),
commands lost, latency p50/p99 at the rigs, overruns, the dashboard's CPU seconds over its whole
life and the browser's (rusage); ratios are against the first baseline.

Usage: ``python3 benchmarks/bench_dashboard.py [--rate 500] [--seconds 5] [--repeat 2] [--no-browser]``.
"""

from __future__ import annotations

import argparse
import copy
import os
import re
import resource
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from fleet.bus.session import free_tcp_port, tcp_endpoint
from fleet.bus.supervisor import BusPlan
from fleet.experiment import resolve_experiment
from fleet.pipeline import prepare, run_strategy

ROOT = Path(__file__).resolve().parents[1]


def experiment(rate: float, seconds: float, endpoint: str, workdir: Path):
    doc = copy.deepcopy(yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text()))
    doc["name"] = f"bench-dashboard-{os.getpid()}"
    doc["design"]["strategies"] = ["serial"]
    doc["run"] = {"duration": seconds, "control_rate": rate, "integration_step": 1.0 / rate}
    doc["outputs"] = {"figures": False}
    doc["backend"] = {"type": "bus", "mode": "realtime", "connect": [endpoint]}
    return resolve_experiment(doc, workdir / "bench.yaml")


def fleet_process(args: list[str], log: Path) -> subprocess.Popen:
    with open(log, "w") as out:
        return subprocess.Popen([sys.executable, "-m", "fleet.cli", *args], stdout=out, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL)


def end(proc: subprocess.Popen) -> float:
    """SIGTERM, wait, and the process's CPU seconds (user + system) from rusage."""
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGTERM)
    try:
        _, _, usage = os.wait4(proc.pid, 0)
    except ChildProcessError:
        return float("nan")
    return usage.ru_utime + usage.ru_stime


class Dashboard:
    """``fleet dashboard`` on the run's fleet, optionally with a headless Chromium on the page."""

    def __init__(self, endpoint: str, fleet: str, workdir: Path, browser: bool):
        port = free_tcp_port()
        self.log = workdir / "dashboard.log"
        self.proc = fleet_process(["dashboard", "--connect", endpoint, "--fleet", fleet, "--listen",
                                   f"127.0.0.1:{port}", "--stop-port", str(free_tcp_port())], self.log)
        deadline = time.monotonic() + 60
        while "stop token" not in self.log.read_text():
            if time.monotonic() > deadline or self.proc.poll() is not None:
                raise RuntimeError(f"the dashboard did not start: {self.log.read_text()}")
            time.sleep(0.2)
        self.browser = self.playwright = None
        if browser:
            from playwright.sync_api import sync_playwright

            self.playwright = sync_playwright().start()
            self.browser = self.playwright.chromium.launch(executable_path="/usr/bin/chromium", args=[
                "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"])
            self.page = self.browser.new_page(viewport={"width": 1300, "height": 1100})
            token = re.findall(r"stop token (\S+)", self.log.read_text())[0]  # the page's data needs it
            self.page.goto(f"http://127.0.0.1:{port}/#token={token}")

    def frames(self) -> int | None:
        return self.page.evaluate("() => window.helilab.frames") if self.browser else None

    def close(self) -> tuple[float, float | None]:
        self.frames_seen = self.frames()
        browser_cpu = None
        if self.browser:  # Chromium and the Playwright driver are reaped here: RUSAGE_CHILDREN grows by their CPU
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            self.browser.close()
            self.playwright.stop()
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            browser_cpu = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
        cpu_dashboard = end(self.proc)
        return cpu_dashboard, browser_cpu


def proc_cpu(pid: int) -> float:
    """CPU seconds (user + system) a live process has used so far, from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def fly(exp, prep, workdir: Path, endpoint: str, dashboard: str, browser: bool) -> dict:
    dash = Dashboard(endpoint, exp.name, workdir, browser) if dashboard else None
    try:
        if dash:
            time.sleep(2.0)  # the tap subscribed, the page connected
            before = proc_cpu(dash.proc.pid)
        t0 = time.monotonic()
        _, report = run_strategy(exp, prep, "serial", progress=False, workdir=workdir / "bus",
                                 bus=BusPlan(mode="realtime", connect=[endpoint], safety={"watchdog_time": 2.0}))
        run_cpu = 100 * (proc_cpu(dash.proc.pid) - before) / (time.monotonic() - t0) if dash else None
    finally:
        cpu = dash.close() if dash else (None, None)
    timing = report["timing"]
    return {"status": report["status"], "misses": timing["deadline_misses"], "miss_percent": timing["miss_percent"],
            "lost": timing["lost"], "p50": timing["latency_us"]["p50"], "p99": timing["latency_us"]["p99"],
            "overruns": timing["overruns"], "dashboard_cpu": cpu[0], "browser_cpu": cpu[1], "run_cpu": run_cpu,
            "frames": dash.frames_seen if dash else None}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rate", type=float, default=500.0, help="control rate, Hz (default 500)")
    parser.add_argument("--seconds", type=float, default=5.0, help="run duration, s (default 5)")
    parser.add_argument("--repeat", type=int, default=2, help="pairs of runs without / with the dashboard")
    parser.add_argument("--no-browser", dest="browser", action="store_false", help="skip the run with a page open")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        endpoint = tcp_endpoint(free_tcp_port())
        router = fleet_process(["router", "--listen", endpoint], tmp / "router.log")
        try:
            exp = experiment(args.rate, args.seconds, endpoint, tmp)
            prep = prepare(exp)
            plan = [("baseline", False, False), ("dashboard", True, False)] * args.repeat
            plan += [("dashboard + page", True, True)] if args.browser else []
            results = []
            for i, (name, dashboard, browser) in enumerate(plan):
                workdir = tmp / f"run{i}"
                workdir.mkdir()
                results.append((name, fly(exp, prep, workdir, endpoint, dashboard, browser)))
                print(f"{name}: {results[-1][1]}", file=sys.stderr, flush=True)
        finally:
            end(router)
    base = results[0][1]
    ticks = 3 * (int(round(args.seconds * args.rate)) + 1)
    print(f"\nN = 3 at {args.rate:g} Hz for {args.seconds:g} s ({ticks} rig ticks per run), realtime, loopback router")
    print("| run | deadline misses | miss % | x baseline | lost | p50 (us) | p99 (us) | overruns | dashboard CPU % during the run | dashboard CPU s | "
          "browser CPU s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    us = lambda v: "lost" if v is None else v if isinstance(v, str) else f"{v:.0f}"  # noqa: E731
    cpu = lambda v: "" if v is None else f"{v:.2f}"  # noqa: E731
    pct = lambda v: "" if v is None else f"{v:.1f}"  # noqa: E731
    for group in ("baseline", "dashboard"):
        runs = [r for name, r in results if name == group]
        med = {k: float(np.median([r[k] for r in runs])) for k in ("misses", "miss_percent", "lost", "overruns")}
        results.append((f"median {group} ({len(runs)} runs)", {**med, "p50": "-", "p99": "-", "dashboard_cpu": None,
                                                                "browser_cpu": None, "frames": None, "run_cpu": None}))
    for name, r in results:
        ratio = r["misses"] / base["misses"] if base["misses"] else float("nan")
        print(f"| {name} | {r['misses']:g} | {r['miss_percent']:.2f} | {ratio:.2f} | {r['lost']:g} | {us(r['p50'])} | "
              f"{us(r['p99'])} | {r['overruns']:g} | {pct(r['run_cpu'])} | {cpu(r['dashboard_cpu'])} | {cpu(r['browser_cpu'])} |")
    print(f"(host: {os.cpu_count()} CPUs, load average {' '.join(f'{x:.1f}' for x in os.getloadavg())})")
    frames = [r["frames"] for _, r in results if r["frames"] is not None]
    if frames:
        print(f"the page received {frames[0]} frames")


if __name__ == "__main__":
    main()
