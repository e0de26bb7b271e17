"""Hostile WebSocket clients of a ``fleet dashboard`` from one local process (tests and benchmarks).

``python3 tests/ws_flood.py HOST PORT N [--token T]`` keeps N clients on ``ws://HOST:PORT/ws`` until
SIGTERM, each in one of three ways, in turn:

* ``handshake``: a WebSocket handshake without the token (or with the token, if given, so that the
  first ones take every page slot and the rest are refused for the limit), again as soon as it ends;
* ``reader``: connected (when let in), reads nothing at all: its TCP window fills, the server's
  queue for it must drop, not grow;
* ``idle``: a TCP connection that sends half a request and then nothing.

It prints ``READY <n>`` once every client has made its first attempt, and on SIGTERM one line
``DONE {json counts}`` (handshakes answered, refused, accepted, errors).

:class:`Aborts` is the other side of the measurement: the supervisor's view of the ABORTs the
dashboard's stop publishes, with their arrival times.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import resource
import signal
import threading
import time

import websockets

from fleet import wire
from fleet.bus.protocol import Control
from fleet.dashboard.guard import encode_token


class Aborts:
    """ABORTs arriving on ``helilab/<fleet>/abort`` (the dashboard's stop) of ``session``, with their arrival times
    (``time.perf_counter``)."""

    def __init__(self, session, fleet: str):
        self.cond = threading.Condition()
        self.times: list[float] = []
        self.sub = session.declare_subscriber(f"helilab/{fleet}/abort", self._on)

    def _on(self, sample) -> None:
        now = time.perf_counter()
        if int(wire.decode(sample.payload.to_bytes()).payload[0]) == Control.ABORT:
            with self.cond:
                self.times.append(now)
                self.cond.notify_all()

    def wait(self, count: int, timeout: float) -> float | None:
        """Arrival time of the ``count``-th ABORT, None if it did not come within ``timeout`` s."""
        with self.cond:
            self.cond.wait_for(lambda: len(self.times) >= count, timeout)
            return self.times[count - 1] if len(self.times) >= count else None


async def handshake(url: str, protocols: list[str], counts: dict, started: asyncio.Event, stop: asyncio.Event) -> None:
    while not stop.is_set():
        try:
            async with websockets.connect(url, subprotocols=protocols or None, open_timeout=10, max_size=2**20,
                                          ping_interval=None) as ws:
                counts["accepted"] += 1
                started.set()
                with contextlib.suppress(asyncio.TimeoutError):
                    await asyncio.wait_for(stop.wait(), 0.2)  # hold the slot a moment, then again
                del ws
        except websockets.InvalidStatus:
            counts["refused"] += 1
        except (OSError, asyncio.TimeoutError, websockets.WebSocketException):
            counts["errors"] += 1
            await asyncio.sleep(0.05)
        started.set()


async def reader(url: str, protocols: list[str], counts: dict, started: asyncio.Event, stop: asyncio.Event) -> None:
    """Let in (if it can), then never read: the kernel buffers fill and stay full."""
    while not stop.is_set():
        try:
            ws = await websockets.connect(url, subprotocols=protocols or None, open_timeout=10, max_size=2**20,
                                          ping_interval=None, max_queue=1)
        except websockets.InvalidStatus:
            counts["refused"] += 1
            started.set()
            await asyncio.sleep(0.2)
            continue
        except (OSError, asyncio.TimeoutError, websockets.WebSocketException):
            counts["errors"] += 1
            started.set()
            await asyncio.sleep(0.2)
            continue
        counts["accepted"] += 1
        started.set()
        ws.transport.pause_reading()  # read nothing at all
        await stop.wait()
        ws.transport.abort()


async def idle(host: str, port: int, counts: dict, started: asyncio.Event, stop: asyncio.Event) -> None:
    try:
        _, writer = await asyncio.open_connection(host, port)
        writer.write(b"GET /ws HTTP/1.1\r\nHost: ")
        counts["idle"] += 1
    except OSError:
        counts["errors"] += 1
        started.set()
        return
    started.set()
    await stop.wait()
    writer.transport.abort()


async def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("host")
    parser.add_argument("port", type=int)
    parser.add_argument("n", type=int)
    parser.add_argument("--token", default="")
    args = parser.parse_args()
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    resource.setrlimit(resource.RLIMIT_NOFILE, (min(hard, max(soft, 2 * args.n + 64)), hard))
    url = f"ws://{args.host}:{args.port}/ws"
    protocols = ["helilab", encode_token(args.token)] if args.token else ["helilab"]
    counts = {"accepted": 0, "refused": 0, "errors": 0, "idle": 0}
    stop = asyncio.Event()
    asyncio.get_running_loop().add_signal_handler(signal.SIGTERM, stop.set)
    tasks, firsts = [], []
    for i in range(args.n):
        first = asyncio.Event()
        firsts.append(first)
        kind = i % 3
        coro = (handshake(url, protocols, counts, first, stop) if kind == 0 else
                reader(url, protocols, counts, first, stop) if kind == 1 else idle(args.host, args.port, counts, first, stop))
        tasks.append(asyncio.create_task(coro))
        if i % 50 == 49:
            await asyncio.sleep(0)  # let the first ones start before the rest pile up
    with contextlib.suppress(asyncio.TimeoutError):
        await asyncio.wait_for(asyncio.gather(*(f.wait() for f in firsts)), 120)
    print(f"READY {sum(f.is_set() for f in firsts)} {json.dumps(counts)}", flush=True)
    await stop.wait()
    for task in tasks:
        task.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)
    print(f"DONE {json.dumps(counts)}", flush=True)


if __name__ == "__main__":
    asyncio.run(main())
