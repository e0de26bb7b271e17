"""Direct peer links: how often two processes' link comes up, their CPU, and a realtime hosts run over them.

Repeats :func:`bench_bus.exchange_floor` (a router in this process, two zenoh-python processes,
one 64-byte sample each way per tick at ``--rate``, lowlatency transport) ``--starts`` times for
each way of linking the two:

* ``routed``: both are clients of the router (every sample takes the router hop);
* ``direct``: both are peers the router's gossip introduces, and only the one with the greater zenoh
  id dials the other (:data:`fleet.bus.session.DIRECT_PEER`, what ``--direct`` uses);
* ``direct-both-dial``: the same with zenoh's default strategy, both dial at once. On the lowlatency
  transport (one link per peer) the second link is refused and its teardown kills the first: in
  about one start in three the two never link, and since a router does not forward between two
  peers it introduced to each other, no sample arrives at all (the earlier ``--direct`` failure).

Per start: linked (the rig saw a direct link before ticking), share answered within the period,
first tick answered (-1: none). Per way: starts linked, starts without any answer, CPU per tick (us, user + system from each process's own clock, rig+echo+router), median over
the starts answered at all. The load average is printed before and after.

Then ``--runs`` realtime serial runs of N = ``--vehicles`` at ``--rate`` in the hosts layout, each
way alternately: a rig host of every vehicle and a controller host of all, started as ``fleet rig``
and ``fleet agent`` processes (``--direct`` or not) on a router with gossip hosted in this process,
where the supervisor runs as its client (so this process's CPU holds supervisor, recorder and
router, as in ``fleet run``; the rigs' watchdog and envelope are relaxed as in bench_bus.py).
Per run: status, deadline misses, state -> command latency p50/p99 at the rigs, CPU per tick.
(``fleet run`` itself starts its hosts without ``--direct``: fleet.bus.supervisor.Supervisor.spawn.)

Usage: ``python3 benchmarks/bench_bus_direct.py [--starts 5] [--rate 1000] [--seconds 2]
[--links routed,direct,direct-both-dial] [--runs 2] [--vehicles 3] [--run-seconds 5]``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent))
import yaml  # noqa: E402
from bench_bus import LINKS, exchange_floor, experiment, us  # noqa: E402

from fleet.bus.backend import BusBackend  # noqa: E402
from fleet.bus.session import GOSSIP, free_tcp_port, open_session, tcp_endpoint  # noqa: E402
from fleet.bus.supervisor import BusPlan, BusRunError  # noqa: E402
from fleet.pipeline import prepare, run_strategy  # noqa: E402


def hosts_run(N: int, rate: float, seconds: float, direct: bool) -> dict:
    """One realtime serial run of hand-started hosts (``--direct`` or not) through a router here."""
    exp = experiment(N, rate, seconds)
    ids = [v.id for v in exp.vehicles]
    limits = exp.vehicles[0].vtype.safety_defaults  # measuring latency: neither watchdog nor envelope may end it
    safety = {"watchdog_time": 30.0, "startup_grace": 30.0,
              "envelope": {k: [-1e6, 1e6] for k in limits.get("envelope", {})},
              "inputs": {k: [-1e6, 1e6] for k in limits.get("inputs", {})}}
    endpoint = tcp_endpoint(free_tcp_port())
    with tempfile.TemporaryDirectory() as tmp, \
            open_session(listen=[endpoint], mode="router", lowlatency=True, extra=GOSSIP):
        work = Path(tmp)
        (work / "rig-config.yaml").write_text(yaml.safe_dump({"safety": safety}))
        rig = ["rig", "--vehicle", "tandem3dof", "--rig-config", str(work / "rig-config.yaml")]
        for v in exp.vehicles:
            (work / f"{v.id}.yaml").write_text(yaml.safe_dump({"vehicle": v.vtype.name, "params": dict(v.params)}))
            rig += ["--id", v.id, "--params", str(work / f"{v.id}.yaml")]
        common = ["--fleet", exp.name, "--connect", endpoint, "--once"] + (["--direct"] if direct else [])
        procs = []
        for name, argv in (("rig", rig), ("agent", ["agent", "--all"])):
            with open(work / f"{name}.log", "w") as log:
                procs.append(subprocess.Popen([sys.executable, "-m", "fleet.cli", *argv, *common],
                                              stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT))
        t0 = time.perf_counter()
        try:
            plan = BusPlan(mode="realtime", connect=[endpoint], remote_rigs=ids, remote_agents=ids, rig_timeout=120.0)
            _, report = run_strategy(exp, prepare(exp), "serial", progress=False, backend=BusBackend(plan, work / "bus"))
            result = {"status": report["status"], "timing": report["timing"]}
        except BusRunError as exc:
            result = {"status": f"failed: {exc}", "timing": None}
        finally:
            for proc in procs:
                try:
                    proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
        result["wall"] = time.perf_counter() - t0
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--starts", type=int, default=5, help="exchanges per way of linking")
    ap.add_argument("--rate", type=float, default=1000.0, help="ticks per second")
    ap.add_argument("--seconds", type=float, default=2.0, help="seconds of ticking per exchange")
    ap.add_argument("--links", default=",".join(LINKS), help=f"comma-separated: {', '.join(LINKS)}")
    ap.add_argument("--runs", type=int, default=2, help="realtime hosts runs per way (routed, direct); 0: none")
    ap.add_argument("--vehicles", type=int, default=3, help="N of the realtime hosts runs")
    ap.add_argument("--run-seconds", type=float, default=5.0, help="seconds of each realtime hosts run")
    args = ap.parse_args()
    links = args.links.split(",")
    bad = [x for x in links if x not in LINKS]
    if bad:
        ap.error(f"--links: unknown {', '.join(bad)} (expected {', '.join(LINKS)})")
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}; {os.cpu_count()} CPUs", flush=True)
    results = {x: [] for x in links}
    with tqdm(total=len(links) * args.starts, unit="exchange", disable=not sys.stderr.isatty()) as bar:
        for _ in range(args.starts):
            for link in links:  # interleaved, so a burst of load hits every way alike
                results[link].append(exchange_floor(args.rate, args.seconds, link=link))
                bar.update()
    print(f"| link ({args.rate:g} Hz, {args.seconds:g} s) | starts | linked | starts with no answer at all | "
          "first tick answered per start | answered % per start | CPU us/tick rig+echo+router (median of answered starts) |")
    print("|---|---|---|---|---|---|---|")
    for link, runs in results.items():
        answered = [r for r in runs if r["answered_percent"] > 0]
        cpu = {k: float(np.median([r[k] for r in answered])) if answered else float("nan")
               for k in ("total", "rig", "echo", "router")}
        linked = "-" if link == "routed" else str(sum(r["linked"] for r in runs))
        firsts = " ".join(str(r["first_answered"]) for r in runs)
        shares = " ".join(f"{r['answered_percent']:.1f}" for r in runs)
        print(f"| {link} | {len(runs)} | {linked} | {len(runs) - len(answered)} | {firsts} | {shares} | "
              f"{cpu['total']:.0f} ({cpu['rig']:.0f}+{cpu['echo']:.0f}+{cpu['router']:.0f}) |", flush=True)
    if args.runs > 0:
        print(f"| hosts run N={args.vehicles} at {args.rate:g} Hz, {args.run_seconds:g} s | status | misses | "
              "p50 us | p99 us | CPU us/tick all (rigs+agents+supervisor with router) | load 1 min |")
        print("|---|---|---|---|---|---|---|")
        for _ in range(args.runs):
            for direct in (False, True):
                r = hosts_run(args.vehicles, args.rate, args.run_seconds, direct)
                t, way = r["timing"], "direct" if direct else "routed"
                load = f"{os.getloadavg()[0]:.2f}"
                if t is None:
                    print(f"| {way} ({r['wall']:.0f} s wall) | {r['status'][:300]} | | | | | {load} |", flush=True)
                    continue
                lat, cpu = t["latency_us"] or {"p50": None, "p99": None}, t.get("cpu_us_per_tick", {})
                print(f"| {way} ({r['wall']:.0f} s wall) | {r['status'][:60]} | {t['miss_percent']:.2f} % | "
                      f"{us(lat['p50'])} | {us(lat['p99'])} | {cpu.get('total', float('nan')):.0f} "
                      f"({cpu.get('rigs', 0):.0f}+{cpu.get('agents', 0):.0f}+{cpu.get('supervisor', 0):.0f}) | "
                      f"{load} |", flush=True)
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
