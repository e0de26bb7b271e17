"""The stand-in board's watchdog, in a process of its own (as the board's watchdog is hardware of
its own): it outlives the rig process, so a rig killed with SIGKILL still has its outputs dropped.

Started by :class:`quanser.hardware.HIL` with a pipe on stdin; lines ``start TIMEOUT``, ``reload``,
``stop``. When ``TIMEOUT`` s pass without a reload (or the pipe closes, the rig having died, and
the timeout then passes), the board sets its analog outputs to their expiration state and appends
``[wall time s, "expired", seconds since the last reload, *expiration volts]`` to the file ``argv[1]``.
"""

from __future__ import annotations

import json
import os
import select
import sys
import time


def main(log_path: str, volts: list[float]) -> None:
    timeout = None
    last = time.monotonic()
    alive = True
    while True:
        wait = None if timeout is None else max(0.0, last + timeout - time.monotonic())
        if not alive:
            if timeout is None:
                return
            time.sleep(wait)
        else:
            ready, _, _ = select.select([sys.stdin], [], [], wait)
            if ready:
                line = sys.stdin.readline()
                if not line:
                    alive = False
                    continue
                word, *rest = line.split()
                if word == "start":
                    timeout, last = float(rest[0]), time.monotonic()
                elif word == "reload":
                    last = time.monotonic()
                elif word == "stop":
                    timeout = None
                continue
        if timeout is not None and time.monotonic() - last >= timeout:
            with open(log_path, "a") as log:
                log.write(json.dumps([time.time(), "expired", time.monotonic() - last, *volts]) + "\n")
                log.flush()
                os.fsync(log.fileno())
            return


if __name__ == "__main__":
    main(sys.argv[1], json.loads(sys.argv[2]))
