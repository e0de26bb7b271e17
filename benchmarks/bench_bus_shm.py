"""Does zenoh shared memory lower the CPU per tick or the latency of helilab's per-host bundles?

A bare two-process exchange on loopback, as :func:`bench_bus.exchange_floor` measures the floor: a
``rig`` process publishes one sample per tick (``--rate``, default 1 kHz) and waits up to one period
for the answer; an ``echo`` process answers every sample with a new sample of the same size; no
other work. The payload sizes are those of one tick's bundle: N x (48-byte header +
8 n bytes), about 300 B for N = 3 and 3 KB for N = 30. Four variants per size:

* link ``routed``: both processes are zenoh clients of a router in this bench process (the router
  forwards every sample, as on a secured bus); ``direct``: both are peers linked to each other
  directly (:data:`fleet.bus.session.DIRECT_PEER`; the router only introduces them);
* payload ``bytes``: an ordinary ``bytes`` payload (the receiver copies it out with
  ``ZBytes.to_bytes``, as the bundle decoder does); ``shm``: each process allocates every sample
  from its own :class:`zenoh.shm.ShmProvider` (``BlockOn(GarbageCollect())``), writes it and puts
  the ``ZShmMut``; the receiver also copies the payload out.

Both processes count the samples that arrived as shared memory (``sample.payload.as_shm()`` is not
None): an ``shm`` variant whose samples did not arrive as SHM measured nothing and is flagged, and
so is a ``bytes`` variant whose samples did (zenoh's ``transport_optimization`` moves puts above
``message_size_threshold``, 3072 B by default, into SHM on its own).

Per variant and round: CPU us per tick (user + system, all threads, ``time.process_time`` of each
process over the measured ticks) of rig, echo, router and their total; the share of ticks answered
within the period; the round trip (rig put -> echo's answer in the rig's callback) p50/p99 in us,
a lost answer counting as infinitely late; and, per link and size, the ratio shm / bytes of the
CPU total and of the RTT p50. Rounds interleave all variants, so drifting load shows as scatter
between rounds rather than as a difference between variants. Host tuning as the floor uses it:
1 ns timer slack and a held 0 us CPU wake-up latency request (PM QoS) in every process.

Usage: ``python3 benchmarks/bench_bus_shm.py [--seconds 5] [--rate 1000] [--rounds 3]
[--sizes 300,3000]``.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from fleet.bus.hosttuning import CpuWakeLatency, reduce_timer_slack

LINKS = ("routed", "direct")
PAYLOADS = ("bytes", "shm")
WARMUP_S = 0.5  #: exchange before the measured ticks (links settle, zenoh's lazy SHM setup happens)
PROVIDER_BYTES = 1 << 20  #: each process's SHM pool
STARTUP_TIMEOUT_S = 60.0


def _session(link: str, endpoint: str):
    from fleet.bus.session import open_client, open_peer

    return open_client([endpoint], 30, lowlatency=True) if link == "routed" else open_peer([endpoint], lowlatency=True)


class _Writer:
    """Builds one outgoing payload of ``size`` bytes, ordinary ``bytes`` or a fresh SHM buffer."""

    def __init__(self, payload: str, size: int):
        self.size = size
        if payload == "shm":
            from zenoh import shm

            self._provider = shm.ShmProvider.default_backend(PROVIDER_BYTES)
            self._policy = shm.BlockOn(shm.GarbageCollect())
        else:
            self._provider = None

    def __call__(self, data: bytes):
        if self._provider is None:
            return data
        buf = self._provider.alloc(self.size, policy=self._policy)
        buf[:] = data
        return buf


def _role(role: str, endpoint: str, rate: float, seconds: float, link: str, payload: str, size: int) -> None:
    """A child process. ``echo`` answers every ``bench/state`` sample on ``bench/cmd`` and takes
    ``start``/``stop`` lines on stdin to bracket its CPU; ``rig`` runs the ticks, prints ``start`` and
    ``stop`` around the measured ones, then one JSON line of its results."""
    reduce_timer_slack()
    write = _Writer(payload, size)
    with CpuWakeLatency() as wake, _session(link, endpoint) as session:
        if role == "echo":
            counts = {"received": 0, "shm": 0}
            pub = session.declare_publisher("bench/cmd", express=True)

            def answer(sample) -> None:
                counts["received"] += 1
                counts["shm"] += sample.payload.as_shm() is not None
                pub.put(write(sample.payload.to_bytes()))

            with session.declare_subscriber("bench/state", answer):
                print("ready", flush=True)
                marks = {}
                for line in sys.stdin:  # the bench closes our stdin at the end (bounded by its timeouts)
                    marks[line.strip()] = (time.process_time(), dict(counts))
            (cpu0, c0), (cpu1, c1) = marks["start"], marks["stop"]
            print(json.dumps({"cpu": cpu1 - cpu0, "received": c1["received"] - c0["received"],
                              "shm": c1["shm"] - c0["shm"], "wake": wake.state}), flush=True)
            return
        period, warm, ticks = 1.0 / rate, int(WARMUP_S * rate), int(seconds * rate)
        arrival = np.full(warm + ticks, np.nan)
        shm_in = np.zeros(warm + ticks, dtype=bool)
        current = [-1]
        got = threading.Event()

        def on_answer(sample) -> None:
            now = time.perf_counter()
            seq = int.from_bytes(sample.payload.to_bytes()[:8], "little")
            if 0 <= seq < arrival.size:
                arrival[seq], shm_in[seq] = now, sample.payload.as_shm() is not None
                if seq == current[0]:
                    got.set()

        pub = session.declare_publisher("bench/state", express=True)
        sub = session.declare_subscriber("bench/cmd", on_answer)
        deadline = time.monotonic() + 10
        while not pub.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.3)
        linked = bool(session.info.peers_zid())
        tail = bytes(size - 8)
        sent = np.full(warm + ticks, np.nan)
        cpu0, t0 = 0.0, time.perf_counter() + 0.01
        for k in range(warm + ticks):
            if k == warm:
                print("start", flush=True)
                cpu0 = time.process_time()
            left = t0 + k * period - time.perf_counter()
            if left > 0:
                time.sleep(left)
            got.clear()
            current[0] = k
            data = write(k.to_bytes(8, "little") + tail)
            sent[k] = time.perf_counter()
            pub.put(data)
            got.wait(period)
        cpu = time.process_time() - cpu0
        print("stop", flush=True)
        time.sleep(0.05)  # late answers of the last ticks
        sub.undeclare()
        rtt = (arrival - sent)[warm:]
        print(json.dumps({"cpu": cpu, "ticks": ticks, "rtt_us": np.nan_to_num(rtt * 1e6, nan=np.inf).tolist(),
                          "shm": int(shm_in[warm:].sum()), "received": int(np.isfinite(rtt).sum()),
                          "linked": linked, "wake": wake.state}), flush=True)


class _Lines:
    """Lines of a child's stdout, each waited for at most ``timeout`` s."""

    def __init__(self, proc: subprocess.Popen):
        self._q: queue.Queue[str] = queue.Queue()
        threading.Thread(target=lambda: [self._q.put(line) for line in proc.stdout], daemon=True).start()

    def next(self, timeout: float) -> str:
        try:
            return self._q.get(timeout=timeout)
        except queue.Empty:
            raise TimeoutError(f"no line from a child within {timeout:g} s") from None


def _end(proc: subprocess.Popen) -> None:
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)


def exchange(link: str, payload: str, size: int, rate: float, seconds: float) -> dict:
    """One variant: both children against a router in this process; returns the measurements."""
    from fleet.bus.session import GOSSIP, free_tcp_port, open_session, tcp_endpoint

    endpoint = tcp_endpoint(free_tcp_port())
    argv = [sys.executable, __file__, "--role"]
    tail = [endpoint, str(rate), str(seconds), link, payload, str(size)]
    children: list[subprocess.Popen] = []
    try:
        with open_session(listen=[endpoint], mode="router", lowlatency=True, extra=GOSSIP):
            echo = subprocess.Popen(argv + ["echo", *tail], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
            children.append(echo)
            echo_lines = _Lines(echo)
            if echo_lines.next(STARTUP_TIMEOUT_S).strip() != "ready":
                raise RuntimeError("the echo process did not start")
            rig = subprocess.Popen(argv + ["rig", *tail], stdout=subprocess.PIPE, text=True)
            children.append(rig)
            rig_lines = _Lines(rig)
            if rig_lines.next(STARTUP_TIMEOUT_S).strip() != "start":
                raise RuntimeError("the rig process did not start ticking")
            echo.stdin.write("start\n")
            echo.stdin.flush()
            cpu0 = time.process_time()
            if rig_lines.next(seconds * 3 + 30).strip() != "stop":
                raise RuntimeError("the rig process did not finish its ticks")
            router_cpu = time.process_time() - cpu0
            echo.stdin.write("stop\n")
            echo.stdin.flush()
            rig_out = json.loads(rig_lines.next(30))
            echo.stdin.close()
            echo_out = json.loads(echo_lines.next(30))
    finally:
        for proc in children:
            _end(proc)
    ticks = rig_out["ticks"]
    rtt = np.array(rig_out["rtt_us"])
    per = lambda cpu: cpu / ticks * 1e6
    return {"link": link, "payload": payload, "size": size, "rig": per(rig_out["cpu"]), "echo": per(echo_out["cpu"]),
            "router": per(router_cpu), "total": per(rig_out["cpu"] + echo_out["cpu"] + router_cpu),
            "answered_percent": 100.0 * np.mean(rtt <= 1e6 / rate),
            "rtt_p50": float(np.percentile(rtt, 50)), "rtt_p99": float(np.percentile(rtt, 99)),
            "shm_at_echo": f"{echo_out['shm']}/{echo_out['received']}", "shm_at_rig": f"{rig_out['shm']}/{rig_out['received']}",
            "shm_ok": _shm_as_expected(payload, echo_out, rig_out), "linked": rig_out["linked"],
            "wake": rig_out["wake"]}


def _shm_as_expected(payload: str, echo_out: dict, rig_out: dict) -> bool:
    """True when every sample arrived as SHM in an ``shm`` variant, and none did in a ``bytes`` one."""
    if payload == "shm":
        return echo_out["shm"] == echo_out["received"] > 0 and rig_out["shm"] == rig_out["received"] > 0
    return echo_out["shm"] == 0 and rig_out["shm"] == 0


def _us(value: float) -> str:
    return "lost" if not np.isfinite(value) else f"{value:.0f}"


def _row(r: dict) -> str:
    flag = "" if r["shm_ok"] else "  !! SHM not as intended: this variant measured nothing"
    link_flag = "" if r["link"] == "routed" or r["linked"] else "  !! no direct link"
    return (f"{r['link']:>7} {r['size']:>5} {r['payload']:>5} | {r['rig']:6.1f} {r['echo']:6.1f} {r['router']:6.1f} "
            f"{r['total']:6.1f} | {r['answered_percent']:6.2f} | {_us(r['rtt_p50']):>5} {_us(r['rtt_p99']):>5} | "
            f"{r['shm_at_echo']:>9} {r['shm_at_rig']:>9}{flag}{link_flag}")


HEADER = (f"{'link':>7} {'B':>5} {'pay':>5} | {'rig':>6} {'echo':>6} {'router':>6} {'total':>6} | {'ans%':>6} | "
          f"{'p50':>5} {'p99':>5} | {'shm@echo':>9} {'shm@rig':>9}\n"
          f"{'':>19} | {'CPU us per tick':^27} | {'':6} | {'RTT us':^11} | {'SHM samples / received':^19}")


def _loadavg() -> str:
    return Path("/proc/loadavg").read_text().strip()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     epilog="Prints per round and variant: CPU us per tick (rig, echo, router, "
                                            "total), %% answered within the period, RTT p50/p99 us, SHM samples; "
                                            "then the medians over rounds and the ratios shm/bytes.")
    parser.add_argument("--seconds", type=float, default=5.0, help="measured ticks per variant, s (default 5)")
    parser.add_argument("--rate", type=float, default=1000.0, help="ticks per second (default 1000)")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds of all variants (default 3)")
    parser.add_argument("--sizes", default="300,3000", help="payload sizes in bytes, comma separated (>= 8)")
    parser.add_argument("--role", nargs=7, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role:
        role, endpoint, rate, seconds, link, payload, size = args.role
        _role(role, endpoint, float(rate), float(seconds), link, payload, int(size))
        return
    sizes = [int(s) for s in args.sizes.split(",")]
    if min(sizes) < 8 or args.rounds < 1 or args.seconds <= 0 or args.rate <= 0:
        parser.error("--sizes must be >= 8 bytes, --rounds >= 1, --seconds and --rate > 0")
    from importlib.metadata import version

    import zenoh
    from tqdm import tqdm

    print(f"eclipse-zenoh {version('eclipse-zenoh')}; transport/shared_memory default: "
          f"{zenoh.Config().get_json('transport/shared_memory')}")
    print(f"loadavg before: {_loadavg()}")
    variants = [(link, payload, size) for size in sizes for link in LINKS for payload in PAYLOADS]
    results: list[list[dict]] = []
    with tqdm(total=args.rounds * len(variants), desc="variants", file=sys.stderr) as bar:
        for rnd in range(args.rounds):
            order = variants if rnd % 2 == 0 else variants[::-1]  # alternate order: no variant always first
            results.append([])
            for link, payload, size in order:
                results[-1].append(exchange(link, payload, size, args.rate, args.seconds))
                bar.update()
    print(f"loadavg after:  {_loadavg()}")
    print(f"host tuning in the children: CPU wake latency {results[0][0]['wake']}, timer slack 1 ns")
    print(f"\n{args.rate:g} Hz, {args.seconds:g} s per variant, one sample each way per tick")
    for rnd, rows in enumerate(results):
        print(f"\nround {rnd + 1}\n{HEADER}")
        for r in sorted(rows, key=lambda r: variants.index((r["link"], r["payload"], r["size"]))):
            print(_row(r))
    print(f"\nmedian over {len(results)} rounds\n{HEADER}")
    for link, payload, size in variants:
        same = [r for rows in results for r in rows if (r["link"], r["payload"], r["size"]) == (link, payload, size)]
        median = {key: float(np.median([r[key] for r in same])) for key in
                  ("rig", "echo", "router", "total", "answered_percent", "rtt_p50", "rtt_p99")}
        print(_row({**same[0], **median, "shm_ok": all(r["shm_ok"] for r in same),
                    "linked": all(r["linked"] for r in same)}))
    print("\nratio shm / bytes per round (CPU total; RTT p50)")
    for link, size in [(link, size) for size in sizes for link in LINKS]:
        cells = []
        for rows in results:
            pick = {r["payload"]: r for r in rows if r["link"] == link and r["size"] == size}
            cells.append(f"{pick['shm']['total'] / pick['bytes']['total']:.2f}; "
                         f"{pick['shm']['rtt_p50'] / pick['bytes']['rtt_p50']:.2f}")
        print(f"{link:>7} {size:>5} B: " + "   ".join(cells))


if __name__ == "__main__":
    main()
