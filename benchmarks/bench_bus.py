"""State -> command latency of realtime bus runs against two floors, all measured in one run.

Realtime runs of the serial strategy on loopback (the supervisor hosts the router; every rig
and agent is a separate process; lowlatency transport and host tuning as ``fleet run`` uses
them): N = 3 at 1 kHz and N = 10 at 500 Hz. The latency is measured at each rig, from
publishing state(k) to receiving cmd(k) (rig -> router -> agent -> router -> rig); a deadline
miss is a command that had not arrived when the next tick was due. Lost commands (none within
two periods) count as infinitely late, so a percentile that falls on them prints "lost".

Floors, measured first with the same host tuning (0 us CPU wake-up latency held):

* the machine: a bare 1 kHz loop that only sleeps to its next tick (no bus, no Python work):
  the share of ticks it starts more than a period late is the miss rate no 1 kHz process on
  this host can beat; a busy loop's gaps show how long the host takes the CPU away;
* zenoh: a raw two-process ping-pong round trip on loopback.

Usage: ``python3 benchmarks/bench_bus.py [--seconds 5]``.
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_bus_pingpong  # noqa: E402

from fleet.bus.hosttuning import CpuWakeLatency, reduce_timer_slack  # noqa: E402
from fleet.bus.backend import BusBackend
from fleet.bus.supervisor import BusPlan  # noqa: E402
from fleet.experiment import resolve_experiment  # noqa: E402
from fleet.pipeline import prepare, run_strategy  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def experiment(N: int, rate: float, seconds: float):
    doc = copy.deepcopy(yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text()))
    doc["name"] = f"bench-bus-{N}-{int(rate)}"
    doc["fleet"] = [{"id": f"heli{i + 1}", "type": "tandem3dof"} for i in range(N)]
    doc["design"]["strategies"] = ["serial"]
    doc["run"] = {"duration": seconds, "control_rate": rate, "integration_step": 1.0 / rate}
    return resolve_experiment(doc, ROOT / "experiments" / "bench.yaml")


def machine_floor(seconds: float, period: float = 1e-3) -> dict:
    """A bare realtime loop (sleep to the next tick, nothing else) and a busy loop's gaps."""
    ticks = int(seconds / period)
    late = np.empty(ticks)
    t0 = time.time() + 0.01
    for k in range(ticks):
        due = t0 + k * period
        left = due - time.time()
        if left > 0:
            time.sleep(left)
        late[k] = time.time() - due
    gaps, last, end = [], time.perf_counter(), time.perf_counter() + seconds
    while (now := time.perf_counter()) < end:
        if now - last > 2e-4:
            gaps.append(now - last)
        last = now
    gaps = np.array(gaps or [0.0])
    return {"late_us": np.percentile(late * 1e6, [50, 99]).tolist() + [late.max() * 1e6],
            "late_percent": 100.0 * np.mean(late > period),
            "stolen_percent": 100.0 * gaps.sum() / seconds, "longest_stall_ms": gaps.max() * 1e3}


def us(value) -> str:
    return "lost" if value is None else f"{value:.0f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated (= wall) seconds per realtime run")
    args = ap.parse_args()
    reduce_timer_slack()
    with CpuWakeLatency() as wake:
        floor = machine_floor(args.seconds)
        floor_args = bench_bus_pingpong.parser().parse_args(["--sizes", "64", "-n", "2000"])
        rtt = bench_bus_pingpong.ping([], floor_args)[64]
    print(f"host tuning: CPU wake-up latency request {wake.state}; {os.cpu_count()} CPUs")
    print(f"machine floor, bare 1 kHz sleep loop: late p50 {floor['late_us'][0]:.0f} us, p99 {floor['late_us'][1]:.0f}"
          f" us, max {floor['late_us'][2]:.0f} us; ticks more than a period late: {floor['late_percent']:.2f} %")
    print(f"machine floor, busy loop: {floor['stolen_percent']:.2f} % of the time in gaps > 0.2 ms "
          f"(longest {floor['longest_stall_ms']:.1f} ms)")
    rows = [("raw zenoh ping-pong RTT (floor)", "-", *np.percentile(rtt, [50, 99]), rtt.max(), "-", "-", "-", "-")]
    for N, rate in ((3, 1000.0), (10, 500.0)):
        exp = experiment(N, rate, args.seconds)
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            # measuring latency, not safety: neither the watchdog nor the envelope may end the run
            plan = BusPlan(mode="realtime", safety={"watchdog_time": 30.0, "startup_grace": 30.0,
                                                    "envelope": {}, "inputs": {}})
            _, report = run_strategy(exp, prepare(exp), "serial", progress=False, backend=BusBackend(plan, Path(tmp)))
            wall = time.perf_counter() - t0
        t = report["timing"]
        lat = t["latency_us"] or {"p50": None, "p99": None, "max": None}
        rows.append((f"realtime N={N} at {rate:g} Hz ({wall:.0f} s wall)", report["status"][:60], lat["p50"],
                     lat["p99"], lat["max"], f"{t['deadline_misses']} ({t['miss_percent']:.2f} %)", t["late"],
                     t["lost"], t["overruns"]))
    print("| run | status | p50 us | p99 us | max us | misses | late | lost | overruns |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, status, p50, p99, mx, misses, late, lost, overruns in rows:
        print(f"| {name} | {status} | {us(p50)} | {us(p99)} | {us(mx)} | {misses} | {late} | {lost} | {overruns} |")


if __name__ == "__main__":
    main()
