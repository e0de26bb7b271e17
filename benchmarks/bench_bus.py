"""Realtime bus runs in both process layouts against the floors of the same machine, one run.

Realtime runs of the serial strategy on loopback (the supervisor hosts the router; lowlatency
transport and host tuning as ``fleet run`` uses them), for N = 3 at 1 kHz, N = 10 at 500 Hz and
N = 30 at 200 Hz, each in the ``hosts`` layout (one rig host + one controller host) and the
``per-vehicle`` layout (one rig and one agent process per vehicle). Per run: deadline misses
(a command that had not arrived when the next tick was due), state -> command latency at the
rigs (rig -> router -> controller -> router -> rig; lost commands count as infinitely late, so a
percentile that falls on them prints "lost"), and the CPU (user + system, every thread, from
each process's own clock over its tick loop) of all helilab processes per tick.

Floors, measured in the same run with the same host tuning (0 us CPU wake-up latency held):

* the machine: a bare loop at the control rate that only sleeps to its next tick (no bus, no
  Python work): the share of ticks it starts more than a period late is the miss rate no process
  at that rate on this host can beat;
* zenoh CPU: a bare exchange between two processes through a router process-local to the
  bench (as ``fleet run`` hosts it), at the same rate, one sample each way per tick, no work:
  CPU per tick of the three (the issue's "two-process floor");
* zenoh latency: a raw two-process ping-pong round trip on loopback.

The hosts layout runs twice: as ``fleet run`` starts it (the two hosts linked directly as zenoh
peers, bundles of states and commands) and routed (``backend.direct: false``: every sample through
the router, as on a secured bus).

Usage: ``python3 benchmarks/bench_bus.py [--seconds 5] [--cases 3@1000,10@500,30@200]
[--layouts hosts,hosts-routed,per-vehicle]``.
"""

from __future__ import annotations

import argparse
import copy
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_bus_pingpong  # noqa: E402

from floors import sleep_loop_lateness  # noqa: E402  (benchmarks/floors.py)
from fleet.bus.hosttuning import CpuWakeLatency, reduce_timer_slack  # noqa: E402
from fleet.bus.backend import BusBackend  # noqa: E402
from fleet.bus.supervisor import BusPlan, BusRunError  # noqa: E402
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
    late = sleep_loop_lateness(int(seconds / period), period, time.time)
    gaps, last, end = [], time.perf_counter(), time.perf_counter() + seconds
    while (now := time.perf_counter()) < end:
        if now - last > 2e-4:
            gaps.append(now - last)
        last = now
    gaps = np.array(gaps or [0.0])
    return {"late_us": np.percentile(late * 1e6, [50, 99]).tolist() + [late.max() * 1e6],
            "late_percent": 100.0 * np.mean(late > period),
            "stolen_percent": 100.0 * gaps.sum() / seconds, "longest_stall_ms": gaps.max() * 1e3}


#: how the two processes of :func:`exchange_floor` reach each other: through the router (as clients),
#: linked directly as peers (only the greater zenoh id dials: fleet.bus.session.DIRECT_PEER), or
#: linked directly with zenoh's default of both dialling at once (the link race, for comparison)
LINKS = ("routed", "direct", "direct-both-dial")
BOTH_DIAL = {"scouting/gossip/autoconnect_strategy": {"to_router": "always", "to_peer": "always"}}


def _exchange_role(role: str, endpoint: str, rate: float, seconds: float, link: str) -> None:
    """A child of :func:`exchange_floor`: ``rig`` publishes one sample per tick and waits for the
    answer; ``echo`` answers every sample. Both print their CPU seconds over the exchange; ``rig``
    also whether it had a direct link when it started ticking and the first tick answered."""
    import select

    from fleet.bus.session import open_client, open_peer

    reduce_timer_slack()
    session = open_client([endpoint], 30, lowlatency=True) if link == "routed" else \
        open_peer([endpoint], lowlatency=True, extra=BOTH_DIAL if link == "direct-both-dial" else None)
    with CpuWakeLatency(), session:
        if role == "echo":
            pub = session.declare_publisher("bench/cmd", express=True)
            cpu0 = time.process_time()
            with session.declare_subscriber("bench/state", lambda sample: pub.put(sample.payload)):
                print("ready", flush=True)
                select.select([sys.stdin], [], [], seconds + 120)  # until the bench closes our stdin
            print(f"cpu {time.process_time() - cpu0}", flush=True)
            return
        got = threading.Event()
        pub = session.declare_publisher("bench/state", express=True)
        sub = session.declare_subscriber("bench/cmd", lambda _: got.set())
        deadline = time.monotonic() + 10
        while not pub.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.3)
        linked = int(bool(session.info.peers_zid()))
        period, ticks, answered, first = 1.0 / rate, int(seconds * rate), 0, -1
        data = bytes(64)
        cpu0, t0 = time.process_time(), time.time() + 0.01
        for k in range(ticks):
            left = t0 + k * period - time.time()
            if left > 0:
                time.sleep(left)
            got.clear()
            pub.put(data)
            if got.wait(period):
                answered += 1
                first = k if first < 0 else first
        print(f"cpu {time.process_time() - cpu0} ticks {ticks} answered {answered} linked {linked} first {first}",
              flush=True)
        sub.undeclare()


def exchange_floor(rate: float, seconds: float, direct: bool = False, link: str | None = None) -> dict:
    """CPU per tick (us) of a bare two-process exchange through a router in this process (``direct``:
    the two link directly as peers, as ``--direct`` hosts do; the router only introduces them; ``link``
    one of :data:`LINKS` overrides ``direct``). Also the share of exchanges answered within the
    period, whether the rig had a direct link and the first tick answered (-1: none)."""
    from fleet.bus.session import GOSSIP, free_tcp_port, open_session, tcp_endpoint

    link = link or ("direct" if direct else "routed")
    if link not in LINKS:
        raise ValueError(f"link {link!r}: expected one of {', '.join(LINKS)}")
    endpoint = tcp_endpoint(free_tcp_port())
    argv = [sys.executable, __file__, "--exchange-role"]
    tail = [str(rate), str(seconds), link]
    with open_session(listen=[endpoint], mode="router", lowlatency=True, extra=GOSSIP):
        echo = subprocess.Popen(argv + ["echo", endpoint, *tail], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                text=True)
        try:
            assert echo.stdout.readline().startswith("ready"), "the echo process did not start"
            cpu0 = time.process_time()
            rig = subprocess.run(argv + ["rig", endpoint, *tail], capture_output=True, text=True,
                                 timeout=seconds + 120, check=False)
            router_cpu = time.process_time() - cpu0
            echo.stdin.close()
            echo_out = echo.stdout.read()
            echo.wait(timeout=30)
        finally:
            if echo.poll() is None:
                os.kill(echo.pid, signal.SIGKILL)
                echo.wait()
    fields = rig.stdout.split()
    rig_cpu, ticks, answered, linked, first = float(fields[1]), int(fields[3]), int(fields[5]), int(fields[7]), \
        int(fields[9])
    echo_cpu = float(echo_out.split()[1])
    per = lambda cpu: cpu / ticks * 1e6  # noqa: E731
    return {"rig": per(rig_cpu), "echo": per(echo_cpu), "router": per(router_cpu),
            "total": per(rig_cpu + echo_cpu + router_cpu), "answered_percent": 100.0 * answered / ticks,
            "linked": bool(linked), "first_answered": first}


def us(value) -> str:
    return "lost" if value is None else f"{value:.0f}"


def bus_run(N: int, rate: float, seconds: float, layout: str) -> dict:
    """One realtime serial run; its timing section and wall time. ``layout``: ``hosts`` (as fleet run
    starts them: linked directly), ``hosts-routed`` (the same through the router) or ``per-vehicle``."""
    exp = experiment(N, rate, seconds)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        # measuring latency, not safety: neither the watchdog nor the envelope may end the run
        # (rig_timeout: 61 processes of N = 30 per vehicle take minutes to start on 2 cores)
        # (the envelope merges onto the type's defaults state by state: every state is widened)
        limits = exp.vehicles[0].vtype.safety_defaults
        plan = BusPlan(mode="realtime", layout=layout.removesuffix("-routed"), direct=layout == "hosts",
                       rig_timeout=600.0,
                       safety={"watchdog_time": 30.0, "startup_grace": 30.0,
                               "envelope": {k: [-1e6, 1e6] for k in limits.get("envelope", {})},
                               "inputs": {k: [-1e6, 1e6] for k in limits.get("inputs", {})}})
        try:
            _, report = run_strategy(exp, prepare(exp), "serial", progress=False, backend=BusBackend(plan, Path(tmp)))
        except BusRunError as exc:
            return {"status": f"failed: {exc}", "timing": None, "wall": time.perf_counter() - t0}
        wall = time.perf_counter() - t0
    return {"status": report["status"], "timing": report["timing"], "wall": wall}


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--exchange-role":
        _exchange_role(sys.argv[2], sys.argv[3], float(sys.argv[4]), float(sys.argv[5]), sys.argv[6])
        return
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated (= wall) seconds per realtime run")
    ap.add_argument("--cases", default="3@1000,10@500,30@200", help="N@rate_hz, comma-separated")
    ap.add_argument("--layouts", default="hosts,hosts-routed,per-vehicle",
                    help="comma-separated: hosts (linked directly, as fleet run starts them), hosts-routed, per-vehicle")
    args = ap.parse_args()
    cases = [(int(c.split("@")[0]), float(c.split("@")[1])) for c in args.cases.split(",")]
    layouts = args.layouts.split(",")
    reduce_timer_slack()
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}; {os.cpu_count()} CPUs", flush=True)
    floors = {}
    with CpuWakeLatency() as wake:
        for rate in sorted({r for _, r in cases}, reverse=True):
            floors[rate] = {"loop": machine_floor(args.seconds, 1.0 / rate), "exchange": exchange_floor(rate, args.seconds),
                            "direct": exchange_floor(rate, args.seconds, direct=True)}
        floor_args = bench_bus_pingpong.parser().parse_args(["--sizes", "64", "-n", "2000"])
        rtt = bench_bus_pingpong.ping([], floor_args)[64]
    print(f"host tuning: CPU wake-up latency request {wake.state}")
    print(f"raw zenoh ping-pong RTT (latency floor): p50 {np.percentile(rtt, 50):.0f} us, "
          f"p99 {np.percentile(rtt, 99):.0f} us, max {rtt.max():.0f} us")
    print("| floor at rate | bare loop late p50/p99 us | bare loop misses | exchange CPU us/tick through the router "
          "(rig+echo+router) | the same, direct peer link |")
    print("|---|---|---|---|---|")
    exchange = lambda ex: (f"{ex['total']:.0f} ({ex['rig']:.0f}+{ex['echo']:.0f}+{ex['router']:.0f}; "  # noqa: E731
                           f"{ex['answered_percent']:.1f} % answered within the period)")
    for rate, f in floors.items():
        loop = f["loop"]
        print(f"| {rate:g} Hz | {loop['late_us'][0]:.0f} / {loop['late_us'][1]:.0f} | {loop['late_percent']:.2f} % | "
              f"{exchange(f['exchange'])} | {exchange(f['direct'])} |", flush=True)
    print("| run | layout | status | misses | floor | p50 us | p99 us | latency / ping-pong (p50, p99) | "
          "CPU us/tick all (rigs+agents+supervisor) | CPU / exchange floor (routed, direct) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    ratio = lambda v, floor: "lost" if v is None else f"{v / floor:.1f}x"  # noqa: E731
    for N, rate in cases:
        for layout in layouts:
            r = bus_run(N, rate, args.seconds, layout)
            t = r["timing"]
            if t is None:
                print(f"| N={N} at {rate:g} Hz ({r['wall']:.0f} s wall) | {layout} | {r['status'][:200]} |", flush=True)
                continue
            lat = t["latency_us"] or {"p50": None, "p99": None}
            cpu = t.get("cpu_us_per_tick", {})
            f = floors[rate]
            print(f"| N={N} at {rate:g} Hz ({r['wall']:.0f} s wall) | {layout} | {r['status'][:40]} | "
                  f"{t['miss_percent']:.2f} % | {f['loop']['late_percent']:.2f} % | {us(lat['p50'])} | {us(lat['p99'])} | "
                  f"{ratio(lat['p50'], np.percentile(rtt, 50))}, {ratio(lat['p99'], np.percentile(rtt, 99))} | "
                  f"{cpu.get('total', float('nan')):.0f} ({cpu.get('rigs', 0):.0f}+{cpu.get('agents', 0):.0f}+"
                  f"{cpu.get('supervisor', 0):.0f}) | {cpu.get('total', float('nan')) / f['exchange']['total']:.2f}x, "
                  f"{cpu.get('total', float('nan')) / f['direct']['total']:.2f}x |",
                  flush=True)
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
