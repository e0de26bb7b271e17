"""A/B of the real-time host settings (fleet.bus.hosttuning.RealtimeHost), all measured in one run.

Variants: ``none`` (no setting), ``wake`` (0 us PM QoS wake-up latency: today's default),
``wake+fifo`` (SCHED_FIFO 20 on every thread), ``wake+mlockall``, ``wake+affinity`` (each process
pinned to one CPU, ``auto`` by slot: router CPU 0, ping CPU 1, pong CPU 0 on two CPUs),
``wake+fifo+affinity`` and ``all``.
Timer slack is 1 ns in every variant (bus processes always set it). For each variant, in fresh
processes:

* **sleep loop**: a bare 1 kHz loop that only sleeps to its next tick. A miss is a tick started
  more than a period late; lateness p99; CPU per tick = (utime + stime) / ticks from rusage.
* **ping-pong**: a zenoh-python router on 127.0.0.1 and two client processes (lowlatency transport,
  as bus runs use it): ping publishes one 8-byte sample per 1 ms tick, pong echoes it from its
  subscriber callback. A miss is a tick whose echo had not come back when the next tick was due
  (or that started a period late); round trip p50/p99 over the echoes; CPU per tick of each
  process from its rusage over the measured window only (marked by SIGUSR1).

The variants are interleaved (round r runs every variant, in an order rotated by r) to spread the
host's noise over all of them; figures pool all rounds, and the miss column also gives the range
over rounds. Ratios are against ``none`` of the same run. ``halts/s`` counts the idle CPUs' entries
into the haltpoll/C-state halt (sysfs cpuidle): near 0 means someone holds a wake-latency request.
Load averages are printed with every row: the figures mean little without them.

Measured 2026-12-16 on the 2-vCPU Firecracker guest (three runs, load averages 5-16 from other work;
ratios against ``none``): ``wake+fifo+affinity`` sleep-loop misses 0.02x, ping-pong misses 0.07x,
RTT p99 0.74x, CPU 0.87x; ``wake+fifo`` as few misses (0.01-0.12x) at 1.8-2.8x the CPU and 1.3-1.9x
RTT p50; ``wake+affinity`` sleep-loop p99 5-44x; ``wake+mlockall`` within the noise (0.76-2.24x)
with ~630 MB locked per process; ``wake`` within the noise (0.57-2.8x) on a host whose CPUs are
never idle. SCHED_FIFO only wins against load inside the guest: a vCPU the hypervisor deschedules
stays descheduled.

Usage: ``python3 benchmarks/bench_host_tuning.py [--seconds 3] [--rounds 4] [--variants none,wake,...]``
(root, or RLIMIT_RTPRIO / RLIMIT_MEMLOCK and write access to /dev/cpu_dma_latency, for every setting
to apply; the table says which were refused).
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import resource
import select
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fleet.bus.hosttuning import RealtimeHost, reduce_timer_slack  # noqa: E402
from floors import sleep_loop_lateness  # noqa: E402  (benchmarks/floors.py)

PERIOD = 1e-3  # s
#: each variant as a list of settings (HostSettings.parse: the ones named on at their usual values,
#: FIFO priority 20 and affinity "auto", every other one off; a mapping would keep the defaults)
VARIANTS = {
    "none": [],
    "wake": ["wake_latency"],
    "wake+fifo": ["wake_latency", "fifo"],
    "wake+mlockall": ["wake_latency", "mlockall"],
    "wake+affinity": ["wake_latency", "affinity"],
    "wake+fifo+affinity": ["wake_latency", "fifo", "affinity"],
    "all": ["wake_latency", "fifo", "mlockall", "affinity"],
}
SLOTS = {"sleep": 1, "router": 0, "ping": 1, "pong": 2}  # affinity "auto": CPU slot % n
PING, PONG = "bench/tuning/ping", "bench/tuning/pong"
CHILD_TIMEOUT = 60.0  # s for any worker process to finish by itself


def cpu_seconds() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def halts() -> int:
    """Entries into every non-polling cpuidle state of every CPU so far (0 where there is no cpuidle)."""
    total = 0
    for state in glob.glob("/sys/devices/system/cpu/cpu*/cpuidle/state*"):
        try:
            if Path(state, "name").read_text().strip() != "POLL":
                total += int(Path(state, "usage").read_text())
        except (OSError, ValueError):
            pass
    return total


# ------------------------------------------------------------------ workers (one process each)
def work_sleep(settings: dict, seconds: float) -> dict:
    reduce_timer_slack()
    ticks = int(seconds / PERIOD)
    with RealtimeHost(settings, slot=SLOTS["sleep"]) as host:
        cpu0, h0 = cpu_seconds(), halts()
        late = sleep_loop_lateness(ticks, PERIOD)
        cpu, h = cpu_seconds() - cpu0, halts() - h0
    return {"late_us": (late * 1e6).tolist(), "cpu_us_per_tick": cpu / ticks * 1e6, "halts_per_s": h / seconds,
            "states": host.states}


def serve(role: str, endpoint: str, settings: dict) -> dict:
    """Router or pong until stdin closes; CPU between the two SIGUSR1 marks that ping sends."""
    from fleet.bus.session import open_session

    reduce_timer_slack()
    marks: list[float] = []
    signal.signal(signal.SIGUSR1, lambda *_: marks.append(cpu_seconds()))
    if role == "router":
        session = open_session(listen=[endpoint], mode="router", lowlatency=True)
    else:
        session = open_session(connect=[endpoint], mode="client", lowlatency=True)
    with session:
        keep = []
        if role == "pong":
            pub = session.declare_publisher(PONG, express=True)
            keep.append(session.declare_subscriber(PING, lambda sample: pub.put(sample.payload)))
        with RealtimeHost(settings, slot=SLOTS[role]) as host:
            print("ready", flush=True)
            deadline = time.monotonic() + CHILD_TIMEOUT
            while time.monotonic() < deadline and not select.select([sys.stdin], [], [], 1.0)[0]:
                pass
    cpu = marks[1] - marks[0] if len(marks) >= 2 else float("nan")
    return {"cpu_s": cpu, "states": host.states}


def work_ping(endpoint: str, settings: dict, seconds: float, peers: list[int]) -> dict:
    from fleet.bus.session import open_session

    reduce_timer_slack()
    ticks = int(seconds / PERIOD)
    got = threading.Event()
    want = [-1]
    t_back = [0.0]

    def on_pong(sample) -> None:
        if struct.unpack("<q", sample.payload.to_bytes())[0] == want[0]:
            t_back[0] = time.monotonic()
            got.set()

    with open_session(connect=[endpoint], mode="client", lowlatency=True) as session:
        pub = session.declare_publisher(PING, express=True)
        sub = session.declare_subscriber(PONG, on_pong)
        deadline = time.monotonic() + 10
        while not pub.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.005)
        with RealtimeHost(settings, slot=SLOTS["ping"]) as host:
            def run(n: int, start: float) -> tuple[np.ndarray, np.ndarray]:
                rtt, late = np.full(n, np.nan), np.empty(n)
                for k in range(n):
                    due = start + k * PERIOD
                    left = due - time.monotonic()
                    if left > 0:
                        time.sleep(left)
                    t = time.monotonic()
                    late[k] = t - due
                    got.clear()
                    want[0] = k
                    pub.put(struct.pack("<q", k))
                    if got.wait(max(0.0, due + PERIOD - time.monotonic())):
                        rtt[k] = t_back[0] - t
                return rtt, late

            run(300, time.monotonic() + 0.01)  # warm-up
            for pid in peers:
                os.kill(pid, signal.SIGUSR1)
            cpu0 = cpu_seconds()
            rtt, late = run(ticks, time.monotonic() + 0.01)
            cpu = cpu_seconds() - cpu0
            for pid in peers:
                os.kill(pid, signal.SIGUSR1)
        sub.undeclare()
    missed = np.isnan(rtt) | (late > PERIOD)
    return {"rtt_us": (rtt[~np.isnan(rtt)] * 1e6).tolist(), "misses": int(missed.sum()), "ticks": ticks,
            "cpu_s": cpu, "states": host.states}


# ------------------------------------------------------------------ orchestration
def child(argv: list[str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, __file__, *argv], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})


def finish(proc: subprocess.Popen) -> dict:
    if not proc.stdin.closed:
        proc.stdin.close()  # router and pong end when their stdin closes
    try:
        proc.wait(timeout=CHILD_TIMEOUT)  # its output (one JSON line) fits in the pipe
    except subprocess.TimeoutExpired:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=5)
        raise RuntimeError(f"worker {proc.args[2:4]} did not finish within {CHILD_TIMEOUT:g} s") from None
    lines = [line for line in proc.stdout.read().splitlines() if line.startswith("{")]
    if proc.returncode != 0 or not lines:
        raise RuntimeError(f"worker {proc.args[2:4]} failed (exit {proc.returncode})")
    return json.loads(lines[-1])


def await_ready(proc: subprocess.Popen) -> None:
    ready, _, _ = select.select([proc.stdout], [], [], 20)
    if not ready or proc.stdout.readline().strip() != "ready":
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=5)
        raise RuntimeError(f"worker {proc.args[2:4]} did not start")


def one_variant(name: str, seconds: float) -> dict:
    from fleet.bus.session import free_tcp_port, tcp_endpoint

    settings = json.dumps(VARIANTS[name])
    load0 = os.getloadavg()[0]
    sleep = finish(child(["--work", "sleep", "--settings", settings, "--seconds", str(seconds)]))
    endpoint = tcp_endpoint(free_tcp_port())
    servers = []
    try:
        for role in ("router", "pong"):
            servers.append(child(["--work", role, "--endpoint", endpoint, "--settings", settings]))
            await_ready(servers[-1])
        ping = finish(child(["--work", "ping", "--endpoint", endpoint, "--settings", settings, "--seconds",
                             str(seconds), "--peers", ",".join(str(p.pid) for p in servers)]))
    finally:
        for proc in servers:
            proc.stdin.close()
    router, pong = (finish(p) for p in servers)
    return {"sleep": sleep, "ping": ping, "router": router, "pong": pong, "load": (load0 + os.getloadavg()[0]) / 2}


def summarize(runs: list[dict]) -> dict:
    late = np.concatenate([r["sleep"]["late_us"] for r in runs])
    rtt = np.concatenate([r["ping"]["rtt_us"] for r in runs])
    ticks = sum(r["ping"]["ticks"] for r in runs)
    per_round = [100 * np.mean(np.array(r["sleep"]["late_us"]) > PERIOD * 1e6) for r in runs]
    pp_round = [100 * r["ping"]["misses"] / r["ping"]["ticks"] for r in runs]
    cpu = {role: 1e6 * sum(r[role]["cpu_s"] for r in runs) / ticks for role in ("ping", "pong", "router")}
    return {
        "sleep_miss": 100 * np.mean(late > PERIOD * 1e6), "sleep_miss_range": (min(per_round), max(per_round)),
        "sleep_p99": float(np.percentile(late, 99)),
        "sleep_cpu": float(np.mean([r["sleep"]["cpu_us_per_tick"] for r in runs])),
        "halts": float(np.mean([r["sleep"]["halts_per_s"] for r in runs])),
        "pp_miss": 100 * sum(r["ping"]["misses"] for r in runs) / ticks, "pp_miss_range": (min(pp_round), max(pp_round)),
        "rtt_p50": float(np.percentile(rtt, 50)) if rtt.size else float("nan"),
        "rtt_p99": float(np.percentile(rtt, 99)) if rtt.size else float("nan"),
        "cpu": cpu, "load": (min(r["load"] for r in runs), max(r["load"] for r in runs)),
        "states": {role: runs[-1][role]["states"] for role in ("sleep", "ping", "pong", "router")},
    }


def ratio(value: float, base: float) -> str:
    return f"{value / base:.2f}" if base > 0 else ("1.00" if value == base else "inf")


def print_table(results: dict[str, dict]) -> None:
    base = results.get("none") or next(iter(results.values()))
    print("\n| variant | load avg (1 min) | sleep misses % (rounds) | sleep late p99 us | sleep CPU us/tick | "
          "halts/s | ping-pong misses % (rounds) | RTT p50 / p99 us | CPU us/tick ping / pong / router |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, s in results.items():
        c = s["cpu"]
        print(f"| {name} | {s['load'][0]:.2f}-{s['load'][1]:.2f} | {s['sleep_miss']:.2f} "
              f"({s['sleep_miss_range'][0]:.1f}-{s['sleep_miss_range'][1]:.1f}) | {s['sleep_p99']:.0f} | "
              f"{s['sleep_cpu']:.1f} | {s['halts']:.0f} | {s['pp_miss']:.2f} ({s['pp_miss_range'][0]:.1f}-"
              f"{s['pp_miss_range'][1]:.1f}) | {s['rtt_p50']:.0f} / {s['rtt_p99']:.0f} | "
              f"{c['ping']:.0f} / {c['pong']:.0f} / {c['router']:.0f} |")
    print("\nratios against 'none' (below 1: better)")
    print("| variant | sleep misses | sleep p99 | ping-pong misses | RTT p50 | RTT p99 | CPU ping+pong+router |")
    print("|---|---|---|---|---|---|---|")
    for name, s in results.items():
        total, btotal = sum(s["cpu"].values()), sum(base["cpu"].values())
        print(f"| {name} | {ratio(s['sleep_miss'], base['sleep_miss'])} | {ratio(s['sleep_p99'], base['sleep_p99'])} | "
              f"{ratio(s['pp_miss'], base['pp_miss'])} | {ratio(s['rtt_p50'], base['rtt_p50'])} | "
              f"{ratio(s['rtt_p99'], base['rtt_p99'])} | {ratio(total, btotal)} |")
    print("\nwhat each setting did (last round):")
    for name, s in results.items():
        applied = {k: v for k, v in s["states"]["ping"].items() if v != "off" and k != "timer_slack_ns"}
        print(f"  {name}: {applied or 'nothing'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=3.0, help="measured seconds per loop and variant and round")
    ap.add_argument("--rounds", type=int, default=4, help="interleaved rounds (every variant once per round)")
    ap.add_argument("--variants", default=",".join(VARIANTS), help=f"comma-separated subset of {', '.join(VARIANTS)}")
    ap.add_argument("--json", type=Path, help="also write the summary to this file")
    ap.add_argument("--work", help=argparse.SUPPRESS)
    ap.add_argument("--settings", help=argparse.SUPPRESS)
    ap.add_argument("--endpoint", help=argparse.SUPPRESS)
    ap.add_argument("--peers", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.work:
        settings = json.loads(args.settings)
        if args.work == "sleep":
            out = work_sleep(settings, args.seconds)
        elif args.work == "ping":
            out = work_ping(args.endpoint, settings, args.seconds, [int(p) for p in args.peers.split(",")])
        else:
            out = serve(args.work, args.endpoint, settings)
        print(json.dumps(out), flush=True)
        return
    names = args.variants.split(",")
    unknown = [n for n in names if n not in VARIANTS]
    if unknown:
        ap.error(f"unknown variant {unknown[0]!r} (known: {', '.join(VARIANTS)})")
    from tqdm import tqdm

    print(f"{os.cpu_count()} CPUs, {args.rounds} rounds x {len(names)} variants x ({args.seconds:g} s sleep loop + "
          f"{args.seconds:g} s ping-pong) at 1 kHz; load average at start {os.getloadavg()}")
    runs: dict[str, list[dict]] = {n: [] for n in names}
    with tqdm(total=args.rounds * len(names), desc="variants", unit="run") as bar:
        for r in range(args.rounds):
            for i in range(len(names)):
                name = names[(i + r) % len(names)]
                runs[name].append(one_variant(name, args.seconds))
                bar.update()
    results = {n: summarize(runs[n]) for n in names}
    print(f"load average at end {os.getloadavg()}")
    print_table(results)
    if args.json:
        tmp = args.json.with_suffix(".tmp")
        tmp.write_text(json.dumps(results, indent=1))
        tmp.rename(args.json)


if __name__ == "__main__":
    main()
