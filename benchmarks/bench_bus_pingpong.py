"""Raw zenoh ping-pong on loopback between two processes: the latency floor of the bus.

The pong process echoes every ``bench/ping`` sample on ``bench/pong`` from its subscriber
callback, as an agent will answer a state with a command. The ping process measures the
round trip (RTT) for payloads of 8..256 bytes and prints p50/p99/max in microseconds;
state -> command latency can be compared against this RTT.

    python3 benchmarks/bench_bus_pingpong.py                 # default zenoh settings
    python3 benchmarks/bench_bus_pingpong.py --express --priority real_time --lowlatency
    python3 benchmarks/bench_bus_pingpong.py --sweep         # compare the latency knobs

``--recv event`` (default) waits on a threading.Event set by the subscriber callback;
``--recv poll`` spins on ``try_recv`` (one core busy) and shows what thread wake-ups cost.
``--pin 0`` runs both processes on CPU 0, ``--pin 0,1`` ping on CPU 0 and pong on CPU 1.
"""

from __future__ import annotations

import argparse
import os
import select
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable

import numpy as np
import zenoh

from fleet import wire
from fleet.bus.session import free_tcp_port, open_session, tcp_endpoint

PING, PONG = "bench/ping", "bench/pong"
PRIORITIES = ("real_time", "interactive_high", "interactive_low", "data_high", "data", "data_low", "background")
PONG_LIFETIME = 600.0  # a forgotten pong process ends by itself
SWEEP = (
    ("default", []),
    ("express", ["--express"]),
    ("priority=real_time", ["--priority", "real_time"]),
    ("congestion=block", ["--congestion", "block"]),
    ("no batching", ["--no-batching"]),
    ("lowlatency transport", ["--lowlatency"]),
    ("express+real_time+lowlatency", ["--express", "--priority", "real_time", "--lowlatency"]),
    ("direct callbacks", ["--direct"]),
    ("direct+express+lowlatency", ["--direct", "--express", "--lowlatency"]),
)


def add_knobs(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--express", action="store_true", help="publishers send without batching delay")
    parser.add_argument("--priority", choices=PRIORITIES, default="data")
    parser.add_argument("--congestion", choices=["drop", "block"], default="drop")
    parser.add_argument("--no-batching", action="store_true", help="transport/link/tx/queue/batching/enabled=false")
    parser.add_argument("--lowlatency", action="store_true", help="transport/unicast/lowlatency=true (qos off)")
    parser.add_argument("--direct", action="store_true",
                        help="run subscriber callbacks on zenoh's receiving thread (Callback(indirect=False))")


def knob_argv(args: argparse.Namespace) -> list[str]:
    """The command-line flags of the non-default knobs in ``args`` (passed on to pong)."""
    argv = [flag for flag, on in (("--express", args.express), ("--no-batching", args.no_batching),
                                  ("--lowlatency", args.lowlatency), ("--direct", args.direct)) if on]
    if args.priority != "data":
        argv += ["--priority", args.priority]
    if args.congestion != "drop":
        argv += ["--congestion", args.congestion]
    return argv


def knobs(args: argparse.Namespace) -> tuple[dict, dict]:
    """(publisher keyword arguments, zenoh config extras) for the chosen knobs."""
    publisher = {
        "express": args.express,
        "priority": getattr(zenoh.Priority, args.priority.upper()),  # pyo3 enums: no Priority[...]
        "congestion_control": getattr(zenoh.CongestionControl, args.congestion.upper()),
    }
    extra: dict = {}
    if args.no_batching:
        extra["transport/link/tx/queue/batching/enabled"] = False
    if args.lowlatency:
        extra["transport/unicast/lowlatency"] = True
        extra["transport/unicast/qos/enabled"] = False
    return publisher, extra


def pin(cpus: list[int] | None, which: int) -> None:
    """Pin every thread of this process to ``cpus[which]`` (or the only CPU given)."""
    if cpus:
        cpu = {cpus[min(which, len(cpus) - 1)]}
        for tid in os.listdir("/proc/self/task"):
            os.sched_setaffinity(int(tid), cpu)


def pong(endpoint: str, args: argparse.Namespace) -> None:
    pin(args.pin, 1)
    publisher, extra = knobs(args)
    with open_session(listen=[endpoint], extra=extra) as session:
        pub = session.declare_publisher(PONG, **publisher)
        with session.declare_subscriber(PING, handler(lambda sample: pub.put(sample.payload), args)):
            print("ready", flush=True)
            select.select([sys.stdin], [], [], PONG_LIFETIME)  # until the ping side closes our stdin


def handler(callback: Callable, args: argparse.Namespace):
    """The subscriber handler for ``callback``: zenoh-python's default runs it on a Python thread
    of its own (one more thread wake-up per sample); ``--direct`` runs it on the receiving thread."""
    return zenoh.handlers.Callback(callback, indirect=False) if args.direct else callback


def round_trip(session: zenoh.Session, pub: zenoh.Publisher, recv: str, args: argparse.Namespace) -> tuple[Callable[[bytes], int], object]:
    """A function timing one round trip in ns (TimeoutError after 1 s), and its subscriber."""
    if recv == "poll":
        sub = session.declare_subscriber(PONG)

        def once(data: bytes) -> int:
            t0 = time.perf_counter_ns()
            pub.put(data)
            deadline = t0 + 1_000_000_000
            while sub.try_recv() is None:
                if time.perf_counter_ns() > deadline:
                    raise TimeoutError("no pong within 1 s")
            return time.perf_counter_ns() - t0
        return once, sub

    got = threading.Event()
    sub = session.declare_subscriber(PONG, handler(lambda _: got.set(), args))

    def once(data: bytes) -> int:
        got.clear()
        t0 = time.perf_counter_ns()
        pub.put(data)
        if not got.wait(1.0):
            raise TimeoutError("no pong within 1 s")
        return time.perf_counter_ns() - t0
    return once, sub


def ping(knob_argv: list[str], args: argparse.Namespace) -> dict[int, np.ndarray]:
    """Start a pong process with the same knobs, measure every size; RTTs in microseconds."""
    knob_args = parser().parse_args(knob_argv)
    publisher, extra = knobs(knob_args)
    endpoint = tcp_endpoint(free_tcp_port())
    pinning = ["--pin", ",".join(map(str, args.pin))] if args.pin else []
    proc = subprocess.Popen([sys.executable, __file__, "--pong", endpoint, *pinning, *knob_argv],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 15)
        if not ready or not proc.stdout.readline().startswith("ready"):
            raise RuntimeError("pong process did not start")
        with open_session(connect=[endpoint], extra=extra) as session:
            pub = session.declare_publisher(PING, **publisher)
            once, sub = round_trip(session, pub, args.recv, knob_args)
            deadline = time.monotonic() + 5
            while not pub.matching_status.matching and time.monotonic() < deadline:
                time.sleep(0.005)
            results = {}
            for size in args.sizes:
                data = bytes(i % 251 for i in range(size))
                warm_end = time.monotonic() + args.warmup
                for _ in range(100_000):
                    once(data)
                    if time.monotonic() > warm_end:
                        break
                results[size] = np.array([once(data) for _ in range(args.samples)]) / 1000.0
            sub.undeclare()
        return results
    finally:
        proc.stdin.close()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)


def report(name: str, results: dict[int, np.ndarray]) -> None:
    for size, rtt in results.items():
        p50, p99 = np.percentile(rtt, [50, 99])
        print(f"{name:<30} {size:>5}  {p50:>8.1f} {p99:>8.1f} {rtt.max():>9.1f}   {p50 / 2:>8.1f}", flush=True)


def wire_cost(n_values: int = 6, repeat: int = 20_000) -> float:
    """Mean encode+decode time of one message with ``n_values`` floats, in microseconds."""
    msg = wire.Message(wire.Kind.STATE, np.zeros(n_values), vehicle=0, seq=1, tick=1, t_sim=0.0)
    t0 = time.perf_counter_ns()
    for _ in range(repeat):
        wire.decode(wire.encode(msg))
    return (time.perf_counter_ns() - t0) / repeat / 1000.0


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("-n", "--samples", type=int, default=2000, help="round trips per payload size")
    p.add_argument("--sizes", type=lambda s: [int(x) for x in s.split(",")], default=[8, 16, 32, 64, 128, 256],
                   help="payload sizes in bytes, comma-separated")
    p.add_argument("--warmup", type=float, default=0.3, help="warm-up seconds per size")
    p.add_argument("--recv", choices=["event", "poll"], default="event", help="how the ping side waits")
    p.add_argument("--sweep", action="store_true", help="run every knob combination of SWEEP")
    p.add_argument("--pin", type=lambda s: [int(x) for x in s.split(",")], metavar="CPU[,CPU]",
                   help="pin ping (and pong) to these CPUs")
    p.add_argument("--pong", metavar="ENDPOINT", help=argparse.SUPPRESS)
    add_knobs(p)
    return p


def main() -> None:
    args = parser().parse_args()
    if args.pong:
        pong(args.pong, args)
        return
    pin(args.pin, 0)
    zenoh.init_log_from_env_or("error")
    print(f"zenoh ping-pong over tcp/127.0.0.1, two processes, {args.samples} round trips per size, "
          f"recv={args.recv}, pin={args.pin or 'no'}, {os.cpu_count()} CPUs")
    print(f"{'configuration':<30} {'bytes':>5}  {'p50 RTT':>8} {'p99 RTT':>8} {'max RTT':>9}   {'p50 RTT/2':>8}  (us)")
    chosen = knob_argv(args)
    for name, argv in SWEEP if args.sweep else ((" ".join(chosen) or "default", chosen),):
        report(name, ping(argv, args))
    print(f"wire encode+decode, 6-value state message: {wire_cost():.2f} us")


if __name__ == "__main__":
    main()
