"""Host settings that realtime bus runs ask for: CPU wake-up latency and timer slack.

A process blocked on a socket or a timer wakes on a CPU that is usually idle. When idle CPUs
halt (deep C-states on lab PCs, ``haltpoll`` in KVM/Firecracker guests), every such wake-up
costs tens to hundreds of microseconds; a 1 kHz loop wakes several processes per tick.
Linux's PM QoS interface lets a process ask that idle CPUs stay responsive while it holds
``/dev/cpu_dma_latency`` open with a 0 us request (as ``cyclictest`` and tuned's
``latency-performance`` profile do); idle CPUs then poll instead of halting, at the price
of power. Measured on the 2-core development VM: raw zenoh ping-pong RTT p50 235 -> 51 us.

Timer slack (``prctl(PR_SET_TIMERSLACK)``, 50 us by default) lets the kernel defer a sleeping
thread's wake-up; realtime processes set it to 1 ns so a rig wakes on its tick. Threads
inherit it, so it is set before the zenoh session (and its threads) exists.

Both need nothing but Linux: without permission (``/dev/cpu_dma_latency`` is root-only
unless a lab grants access) the run goes on and :class:`CpuWakeLatency` says why in
:attr:`~CpuWakeLatency.state`, which the run report carries.
"""

from __future__ import annotations

import ctypes
import os
import struct
import sys

PM_QOS_DEVICE = "/dev/cpu_dma_latency"
PR_SET_TIMERSLACK = 29  # <linux/prctl.h>


def reduce_timer_slack(slack_ns: int = 1) -> bool:
    """Set this thread's timer slack (inherited by threads it starts); False where unsupported."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        return ctypes.CDLL(None, use_errno=True).prctl(PR_SET_TIMERSLACK, slack_ns, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


class CpuWakeLatency:
    """Hold a PM QoS request for 0 us CPU wake-up latency while in the ``with`` block.

    ``enabled=False`` makes it a no-op (``state == "off"``). :attr:`state` is ``"held"``
    or the reason it is not (e.g. ``"not permitted: /dev/cpu_dma_latency ..."``).
    """

    def __init__(self, enabled: bool = True, device: str = PM_QOS_DEVICE):
        self.enabled, self.device = enabled, device
        self._fd: int | None = None
        self.state = "off"

    def __enter__(self) -> "CpuWakeLatency":
        if not self.enabled:
            return self
        try:
            fd = os.open(self.device, os.O_WRONLY)
        except FileNotFoundError:
            self.state = f"unavailable: no {self.device} (not Linux, or PM QoS not built in)"
            return self
        except PermissionError:
            self.state = f"not permitted: {self.device} is not writable by this user (root, or grant write access)"
            return self
        except OSError as exc:
            self.state = f"unavailable: {self.device}: {exc.strerror}"
            return self
        try:
            os.write(fd, struct.pack("i", 0))  # the request lasts as long as the descriptor stays open
        except OSError as exc:
            os.close(fd)
            self.state = f"refused: {self.device}: {exc.strerror}"
            return self
        self._fd, self.state = fd, "held"
        return self

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
