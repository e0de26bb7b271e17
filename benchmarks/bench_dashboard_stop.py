"""Time from the dashboard's STOP to the ABORT on the bus, with and without 1000 hostile WebSocket clients.

One ``fleet router`` on loopback, one ``fleet dashboard`` on every fleet (``--fleet *``), and this
process as the supervisor: it publishes a START on ``helilab/<fleet>/control`` (the dashboard learns
the run number) and subscribes to that key. A *press* is what the page's STOP button does: one
``POST /stop`` with the token as its body, to the stop endpoint; its time is from just before the
request to the ABORT's arrival in this process's subscriber. Scenarios, in one session:

* ``floor``: this process publishing the same ABORT itself (the bus's own latency, router included);
* ``baseline``: presses with no other client;
* ``hostile, no token``: ``--clients`` (1000) clients from one other process (``tests/ws_flood.py``):
  a third re-handshake ``/ws`` without the token, a third hold a connection without reading, a third
  hold half a request;
* ``hostile, token leaked``: the same with the token, so that the first ones take every page slot,
  never read, and the rest are refused for the limit.

Printed per scenario: STOP -> ABORT p50 / p95 / max (ms) and p50 against the baseline, the stop
endpoint's answer p50, ``/api/info`` p50 / max (the page server, which the flood does load), and the
CPU of the dashboard and of the flood process over the scenario (from /proc, % of one core).

Usage: ``python3 benchmarks/bench_dashboard_stop.py [--clients 1000] [--presses 20]``.
"""

from __future__ import annotations

import argparse
import http.client
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from bench_dashboard import end, fleet_process, proc_cpu

from fleet import wire
from fleet.bus.protocol import Control, Outbox
from fleet.bus.session import free_tcp_port, open_client, tcp_endpoint

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from ws_flood import Aborts  # noqa: E402  the supervisor's view of the ABORTs, as the test measures it
FLEET = "benchstop"


def wait_log(path: Path, pattern: str, proc: subprocess.Popen, timeout: float = 60.0) -> re.Match:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = re.search(pattern, path.read_text())
        if found:
            return found
        if proc.poll() is not None:
            break
        time.sleep(0.1)
    raise RuntimeError(f"{pattern!r} not in {path} within {timeout:g} s: {path.read_text()[-2000:]}")


def request(port: int, method: str, path: str, body: str | None = None, headers: dict | None = None,
            timeout: float = 120.0) -> tuple[int, float]:
    """Status and seconds of one HTTP request to 127.0.0.1:``port``."""
    t0 = time.perf_counter()
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=timeout)
    try:
        conn.request(method, path, body=body, headers=headers or {})
        status = conn.getresponse().status
    finally:
        conn.close()
    return status, time.perf_counter() - t0


def scenario(name: str, presses: int, aborts: Aborts, dash_pid: int, flood_pid: int | None, ports: tuple[int, int],
             token: str, control: Outbox | None = None) -> dict:
    page_port, stop_port = ports
    cpu0 = proc_cpu(dash_pid), proc_cpu(flood_pid) if flood_pid else 0.0
    t_start = time.monotonic()
    latencies, answers, infos = [], [], []
    for _ in range(presses):
        count = len(aborts.times) + 1
        t0 = time.perf_counter()
        if control is not None:  # the floor: the same message straight onto the bus
            control.send([Control.ABORT, 1])
        else:
            status, seconds = request(stop_port, "POST", "/stop", body=token)
            if status != 200:
                raise RuntimeError(f"{name}: the stop answered {status}")
            answers.append(seconds)
        arrived = aborts.wait(count, timeout=60)
        if arrived is None:
            raise RuntimeError(f"{name}: no ABORT within 60 s of the press")
        latencies.append(arrived - t0)
        if control is None:
            status, seconds = request(page_port, "GET", "/api/info", headers={"X-Helilab-Token": token})
            infos.append(seconds if status == 200 else float("nan"))
        time.sleep(0.2)
    wall = time.monotonic() - t_start
    ms = 1e3 * np.array(latencies)
    return {"name": name, "p50": float(np.median(ms)), "p95": float(np.percentile(ms, 95)), "max": float(ms.max()),
            "answer": 1e3 * float(np.median(answers)) if answers else None,
            "answer_max": 1e3 * float(np.max(answers)) if answers else None,
            "info_p50": 1e3 * float(np.nanmedian(infos)) if infos else None,
            "info_max": 1e3 * float(np.nanmax(infos)) if infos else None,
            "dash_cpu": 100 * (proc_cpu(dash_pid) - cpu0[0]) / wall,
            "flood_cpu": 100 * (proc_cpu(flood_pid) - cpu0[1]) / wall if flood_pid else None}


def flood(port: int, clients: int, token: str | None, log: Path) -> subprocess.Popen:
    args = [sys.executable, str(ROOT / "tests" / "ws_flood.py"), "127.0.0.1", str(port), str(clients)]
    with open(log, "w") as out:
        proc = subprocess.Popen(args + (["--token", token] if token else []), stdout=out, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL)
    wait_log(log, r"READY \d+", proc, timeout=180)
    time.sleep(1.0)  # the steady state of the flood, not its first wave
    return proc


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--clients", type=int, default=1000, help="hostile WebSocket clients (default 1000)")
    parser.add_argument("--presses", type=int, default=20, help="stops per scenario (default 20)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        endpoint = tcp_endpoint(free_tcp_port())
        router = fleet_process(["router", "--listen", endpoint], tmp / "router.log")
        page_port = free_tcp_port()
        dash = fleet_process(["dashboard", "--connect", endpoint, "--listen", f"127.0.0.1:{page_port}",
                              "--stop-port", str(free_tcp_port())],
                             tmp / "dashboard.log")
        session = open_client([endpoint], timeout=30.0)
        results = []
        try:
            token = wait_log(tmp / "dashboard.log", r"stop token (\S+)", dash).group(1)
            stop_port = int(wait_log(tmp / "dashboard.log", r"stop endpoint http://[^:]+:(\d+)/", dash).group(1))
            aborts = Aborts(session, FLEET)
            control = Outbox(session, f"helilab/{FLEET}/control", wire.Kind.CONTROL)
            deadline = time.monotonic() + 30
            while request(stop_port, "POST", "/stop", body=token)[0] != 200:  # until the tap knows the fleet
                control.send([Control.START, 1, 0.0])
                if time.monotonic() > deadline:
                    raise RuntimeError("the dashboard never learnt the fleet")
                time.sleep(0.2)
            aborts.wait(1, timeout=10)
            ports = (page_port, stop_port)
            results.append(scenario("floor (bus only)", args.presses, aborts, dash.pid, None, ports, token, control))
            results.append(scenario("baseline (no other client)", args.presses, aborts, dash.pid, None, ports, token))
            for label, leaked in (("no token", None), ("token leaked", token)):
                attacker = flood(page_port, args.clients, leaked, tmp / f"flood-{label}.log")
                try:
                    results.append(scenario(f"{args.clients} hostile clients, {label}", args.presses, aborts,
                                            dash.pid, attacker.pid, ports, token))
                finally:
                    end(attacker)
                    print(f"flood ({label}): {(tmp / f'flood-{label}.log').read_text().strip()}", file=sys.stderr)
            control.close()
        finally:
            session.close()
            end(dash)
            end(router)
    base = results[1]["p50"]
    fmt = lambda v: "-" if v is None else f"{v:.1f}"  # noqa: E731
    print(f"\nSTOP -> ABORT on the bus, {args.presses} presses per scenario (loopback router, `--fleet *`)")
    print("| scenario | p50 (ms) | p95 (ms) | max (ms) | p50 x baseline | stop answered p50 / max (ms) | /api/info p50 / max (ms) "
          "| dashboard CPU % | flood CPU % |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in results:
        print(f"| {r['name']} | {r['p50']:.1f} | {r['p95']:.1f} | {r['max']:.1f} | {r['p50'] / base:.2f} | "
              f"{fmt(r['answer'])} / {fmt(r['answer_max'])} | {fmt(r['info_p50'])} / {fmt(r['info_max'])} | {r['dash_cpu']:.0f} | "
              f"{fmt(r['flood_cpu'])} |")
    print(f"(host: {os.cpu_count()} CPUs, load average {' '.join(f'{x:.1f}' for x in os.getloadavg())})")


if __name__ == "__main__":
    main()
