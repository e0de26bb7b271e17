"""Direct peer links between two helilab-style processes: how often they come up, and their CPU.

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

Usage: ``python3 benchmarks/bench_bus_direct.py [--starts 5] [--rate 1000] [--seconds 2]
[--links routed,direct,direct-both-dial]``.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_bus import LINKS, exchange_floor  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--starts", type=int, default=5, help="exchanges per way of linking")
    ap.add_argument("--rate", type=float, default=1000.0, help="ticks per second")
    ap.add_argument("--seconds", type=float, default=2.0, help="seconds of ticking per exchange")
    ap.add_argument("--links", default=",".join(LINKS), help=f"comma-separated: {', '.join(LINKS)}")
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
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
