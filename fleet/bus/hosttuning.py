"""Host settings that realtime bus runs ask for: CPU wake-up latency, timer slack, and the
real-time settings SCHED_FIFO, mlockall and CPU affinity (one context manager: :class:`RealtimeHost`).

A process blocked on a socket or a timer wakes on a CPU that is usually idle. When idle CPUs
halt (deep C-states on lab PCs, ``haltpoll`` in KVM/Firecracker guests), every such wake-up
costs tens to hundreds of microseconds; a 1 kHz loop wakes several processes per tick.
Linux's PM QoS interface lets a process ask that idle CPUs stay responsive while it holds
``/dev/cpu_dma_latency`` open with a 0 us request (as ``cyclictest`` and tuned's
``latency-performance`` profile do); idle CPUs then poll instead of halting, at the price
of power. Measured on the 2-core development VM: raw zenoh ping-pong RTT p50 235 -> 51 us.

Timer slack (``prctl(PR_SET_TIMERSLACK)``, 50 us by default) lets the kernel defer a sleeping
thread's wake-up; realtime processes set it to 1 ns so a rig wakes on its tick. Threads
inherit it, so it is set before the zenoh session (and its threads) exists
(:class:`fleet.bus.node.BusNode` does; :class:`RealtimeHost` only reports it).

The real-time settings (see :class:`HostSettings`), applied to *every thread* of the process
(zenoh's threads exist before a run starts; threads started later inherit them):

* ``fifo``: ``SCHED_FIFO`` at that priority (1..99): a runnable thread preempts every normal
  one at once. Needs CAP_SYS_NICE or ``RLIMIT_RTPRIO`` >= the priority. Lockstep runs never ask
  for it (they wait for each other, not for a clock). A FIFO thread that spins starves every
  normal process but for Linux's RT throttling (``sched_rt_runtime_us``: 5 % left to them); seen
  here when FIFO was put on rigs *during start-up* (two rigs at 92 % CPU, load average 72). So it
  is entered only around the tick loop, and a guard thread one priority higher takes the process
  off FIFO ("dropped: ...") once it uses more than :data:`SPIN_LIMIT` of a CPU over :data:`SPIN_WINDOW`.
* ``mlockall``: ``mlockall(MCL_CURRENT | MCL_FUTURE)``: no page fault on a page the process
  once had. Needs CAP_IPC_LOCK or an ``RLIMIT_MEMLOCK`` above the process's size.
* ``affinity``: pin the process to one CPU (``auto``: CPU ``slot % n`` of the n it may use, where
  the caller gives the slot; skipped without one, and on a one-CPU host), or to a list of CPUs.
  No permission needed for oneself. Measured best (bench_host_tuning): the router and the
  controller side on one CPU, the rig side on the other, i.e. slots supervisor 0, rig host 1,
  controller host 2 (per-vehicle layout: rig i 2i+1, agent i 2i+2).

Each one that is not permitted is *refused*, not raised: the run goes on and the state says
why. Everything is restored when the ``with`` block ends (policy and priority, affinity, locks).

What the run report's ``timing.host_tuning`` carries (the supervisor assembles it): one entry
per helilab process, keyed ``"supervisor"`` (the router and recorder host), ``"<vehicle>-rig"``,
``"<vehicle>-agent"``, each :attr:`RealtimeHost.states`, e.g.::

    {"wake_latency": "held", "fifo": "SCHED_FIFO 20 on 14 threads", "mlockall": "off",
     "affinity": "refused: ...", "timer_slack_ns": "1"}

Every value is ``"off"`` (not selected, or not a realtime run), what was applied, or
``"refused: ..."`` / ``"not permitted: ..."`` / ``"unavailable: ..."`` / ``"skipped: ..."`` with the reason.
"""

from __future__ import annotations

import ctypes
import errno
import json
import os
import struct
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any

from vehicles.errors import UserError

PM_QOS_DEVICE = "/dev/cpu_dma_latency"
PR_SET_TIMERSLACK = 29  # <linux/prctl.h>
PR_GET_TIMERSLACK = 30
MCL_CURRENT, MCL_FUTURE = 1, 2  # <sys/mman.h>
FIFO_PRIORITY = 20  # what ``fifo: true`` or a bare ``fifo`` asks for: above kernel threads' default 1..,
#                     below the 50 of threaded IRQ handlers, so the NIC and timer IRQs still run first
SETTINGS = ("wake_latency", "fifo", "mlockall", "affinity")
SPIN_LIMIT = 0.9  # of one CPU, averaged over SPIN_WINDOW: a process on SCHED_FIFO above it is taken off it
SPIN_WINDOW = 1.0  # s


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


class HostTuningError(UserError, ValueError):
    """A host tuning selection that cannot be understood; the message names the key."""


@dataclass(frozen=True)
class HostSettings:
    """The host settings a realtime process asks for (see the module docstring).

    ``fifo`` is a ``SCHED_FIFO`` priority (0 = off); ``affinity`` is None (off), ``"auto"``, or
    a tuple of CPU numbers.
    """

    wake_latency: bool = True
    fifo: int = 0
    mlockall: bool = False
    affinity: str | tuple[int, ...] | None = None

    @classmethod
    def parse(cls, value: Any, where: str = "backend.host_tuning") -> "HostSettings":
        """Settings from a configuration value: ``true`` (:data:`DEFAULT`), ``false`` (all off), a
        list of setting names (those on at their usual values, the others off), or a mapping
        ``{wake_latency: bool, fifo: bool | priority, mlockall: bool, affinity: off | auto | [CPU, ...]}``
        (keys left out keep their :data:`DEFAULT`); also a pydantic model of that mapping."""
        if isinstance(value, HostSettings):
            return value
        if isinstance(value, bool):
            return DEFAULT if value else OFF
        if hasattr(value, "model_dump"):
            value = value.model_dump(exclude_none=True)
        if isinstance(value, Mapping):
            unknown = [k for k in value if k not in SETTINGS]
            if unknown:
                raise HostTuningError(f"{where}: unknown setting {unknown[0]!r} (known: {', '.join(SETTINGS)})")
            return replace(DEFAULT, **{k: _setting(k, v, f"{where}.{k}") for k, v in value.items()})
        if isinstance(value, Sequence) and not isinstance(value, str):
            names = list(value)
            for name in names:
                if name not in SETTINGS:
                    raise HostTuningError(f"{where}: unknown setting {name!r} (known: {', '.join(SETTINGS)})")
            return replace(OFF, **{k: _setting(k, True, f"{where}.{k}") for k in names})
        raise HostTuningError(f"{where}: expected true, false, a list of settings or a mapping, got {value!r}")

    def to_config(self) -> dict[str, Any]:
        """Plain JSON for a bus run's configuration; :meth:`parse` reads it back."""
        d = asdict(self)
        d["affinity"] = list(self.affinity) if isinstance(self.affinity, tuple) else (self.affinity or "off")
        return d


def _setting(name: str, value: Any, where: str) -> Any:
    """One setting's value, normalised (``fifo`` to a priority, ``affinity`` to None/"auto"/CPUs)."""
    if name in ("wake_latency", "mlockall"):
        if not isinstance(value, bool):
            raise HostTuningError(f"{where}: expected true or false, got {value!r}")
        return value
    if name == "fifo":
        if isinstance(value, bool):
            return FIFO_PRIORITY if value else 0
        if not isinstance(value, int) or not 0 <= value <= 99:
            raise HostTuningError(f"{where}: expected true, false or a SCHED_FIFO priority 1..99 (0 = off), got {value!r}")
        return value
    if value is None or value is False or value == "off":
        return None
    if value is True or value == "auto":
        return "auto"
    if (isinstance(value, Sequence) and not isinstance(value, str) and value
            and all(isinstance(c, int) and not isinstance(c, bool) and c >= 0 for c in value)):
        return tuple(sorted(set(value)))
    raise HostTuningError(f"{where}: expected off, auto or a non-empty list of CPU numbers, got {value!r}")


#: what ``host_tuning: true`` means: the settings the A/B benchmark found to help, measured on the
#: 2-vCPU development VM under load averages 5-16 (benchmarks/bench_host_tuning.py, three runs, ratios
#: against no setting): SCHED_FIFO with each process pinned cut the 1 kHz sleep loop's misses to
#: 0.02x and the router ping-pong's to 0.07x at 0.87x the CPU and 0.74x the RTT p99; FIFO unpinned
#: cut misses as much but cost 1.8-2.8x the CPU; pinning alone hurt (sleep-loop p99 5-44x); mlockall
#: did not measurably help and locks ~630 MB per process; the wake-latency request made no
#: difference on the loaded host (its CPUs were never idle) and is kept for the idle one
#: (ping-pong RTT p50 235 -> 51 us).
DEFAULT = HostSettings(wake_latency=True, fifo=FIFO_PRIORITY, mlockall=False, affinity="auto")
OFF = HostSettings(wake_latency=False)


def _threads() -> list[int]:
    """Thread ids of this process (just 0, "the calling thread", where /proc is missing)."""
    try:
        return sorted(int(t) for t in os.listdir("/proc/self/task"))
    except OSError:
        return [0]


def _status_kb(field: str) -> int:
    """A ``kB`` field of /proc/self/status (e.g. VmLck, VmRSS), 0 where unavailable."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return 0


def _locked_ranges() -> list[tuple[int, int]]:
    """Address ranges (start, end) of this process's mappings with locked pages (/proc/self/smaps)."""
    ranges, current = [], None
    try:
        with open("/proc/self/smaps") as f:
            for line in f:
                head = line.split(maxsplit=1)[0]
                if "-" in head and not head.endswith(":"):
                    start, end = head.split("-")
                    current = (int(start, 16), int(end, 16))
                elif head == "Locked:" and current is not None and int(line.split()[1]) > 0:
                    ranges.append(current)
    except (OSError, ValueError, IndexError):
        pass
    return ranges


def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(None, use_errno=True)


class RealtimeHost:
    """Apply the selected :class:`HostSettings` to this process while in the ``with`` block.

    ``settings`` is anything :meth:`HostSettings.parse` reads (the bus configuration's JSON value).
    ``enabled=False`` (lockstep runs) applies nothing. ``slot`` picks the CPU of ``affinity: auto``
    (supervisor 0, rig host 1, controller host 2; per-vehicle: rig i 2i+1, agent i 2i+2). :attr:`states` maps each setting
    to what happened (see the module docstring); :attr:`state` is ``"held"`` when every selected
    setting applied, ``"off"`` when none was selected, else the settings that did not apply
    (the same meaning as :attr:`CpuWakeLatency.state`, so callers that log it keep working).

        with RealtimeHost(config.get("host_tuning", True), enabled=realtime, slot=1) as host:
            if host.state not in ("held", "off"):
                self.info(f"host settings: {host.state}")
            ...  # the tick loop; host.states goes to the run report's timing.host_tuning
    """

    def __init__(self, settings: HostSettings | Any = True, enabled: bool = True, slot: int | None = None,
                 device: str = PM_QOS_DEVICE):
        self.settings = HostSettings.parse(settings)
        self.enabled, self.slot = enabled, slot
        self._wake = CpuWakeLatency(enabled and self.settings.wake_latency, device)
        self._policies: dict[int, tuple[int, os.sched_param]] = {}
        self._cpus: dict[int, set[int]] = {}
        self._locked = False
        self._kept: list[tuple[int, int]] = []
        self._guard: threading.Thread | None = None
        self._guard_stop = threading.Event()
        self._policy_lock = threading.Lock()
        self.states: dict[str, str] = dict.fromkeys(SETTINGS, "off")

    @property
    def state(self) -> str:
        selected = [k for k, v in self.states.items() if k in SETTINGS and v != "off"]
        problems = [f"{k} {v}" for k, v in self.states.items() if k in SETTINGS and _not_applied(v)]
        return "; ".join(problems) if problems else ("held" if selected else "off")

    def __enter__(self) -> "RealtimeHost":
        if not self.enabled:
            return self
        s = self.settings
        if not sys.platform.startswith("linux"):  # Windows, macOS: the run flies without them
            selected = {"wake_latency": s.wake_latency, "mlockall": s.mlockall, "affinity": s.affinity is not None,
                        "fifo": bool(s.fifo)}
            why = f"unavailable: Linux-only (this is {sys.platform})"
            self.states.update({k: why for k, on in selected.items() if on})
            self.states["timer_slack_ns"] = "unavailable"
            return self
        self._wake.__enter__()
        self.states["wake_latency"] = self._wake.state
        if s.mlockall:
            self.states["mlockall"] = self._lock_memory()
        if s.affinity is not None:
            self.states["affinity"] = self._pin(s.affinity)
        if s.fifo:
            self.states["fifo"] = self._fifo(s.fifo)
        slack = _libc().prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0) if sys.platform.startswith("linux") else -1
        self.states["timer_slack_ns"] = str(slack) if slack >= 0 else "unavailable"
        return self

    def __exit__(self, *exc) -> None:
        if self._guard is not None:
            self._guard_stop.set()
            self._guard.join(5 * SPIN_WINDOW)
            self._guard = None
        self._restore_policies()
        default_cpus = self._cpus.get(os.getpid())
        if self._cpus:
            for tid in _threads():
                try:
                    os.sched_setaffinity(tid, self._cpus.get(tid, default_cpus))
                except OSError:
                    pass
            self._cpus = {}
        if self._locked:
            libc = _libc()
            libc.munlockall()
            for start, end in self._kept:
                libc.mlock(ctypes.c_void_p(start), ctypes.c_size_t(end - start))
            self._locked = False
        self._wake.__exit__(*exc)

    def _restore_policies(self) -> None:
        with self._policy_lock:
            default_policy = self._policies.get(os.getpid())
            for tid in _threads() if self._policies else ():  # threads started in the block inherited it
                policy, param = self._policies.get(tid, default_policy)
                try:
                    os.sched_setscheduler(tid, policy, param)
                except OSError:
                    pass  # the thread ended
            self._policies = {}

    def _watch_spin(self, priority: int) -> None:
        """Take the process off SCHED_FIFO should it use more than SPIN_LIMIT of a CPU: a FIFO thread
        that spins (a busy wait, a retry loop) starves every normal process of its CPU but for the
        kernel's RT throttling. Runs one priority above the others, so a spinning thread cannot stop it."""
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(min(priority + 1, os.sched_get_priority_max(os.SCHED_FIFO))))
        except OSError:
            pass
        last_cpu, last_t = _process_cpu(), time.monotonic()
        while not self._guard_stop.wait(SPIN_WINDOW):
            cpu, t = _process_cpu(), time.monotonic()
            share = (cpu - last_cpu) / max(t - last_t, 1e-9)
            if share > SPIN_LIMIT:
                self._restore_policies()
                self.states["fifo"] = (f"dropped: SCHED_FIFO {priority} taken off after the process used "
                                       f"{share:.0%} of a CPU for {t - last_t:.1f} s (a spinning real-time thread "
                                       f"starves the host)")
                return
            last_cpu, last_t = cpu, t

    # ------------------------------------------------------------------ settings
    def _fifo(self, priority: int) -> str:
        lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
        if not lo <= priority <= hi:
            return f"refused: SCHED_FIFO priority {priority} outside {lo}..{hi}"
        done = {}
        for tid in _threads():
            try:
                before = (os.sched_getscheduler(tid), os.sched_getparam(tid))
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
            except ProcessLookupError:
                continue  # the thread ended meanwhile
            except OSError as exc:
                for t, (policy, param) in done.items():  # all threads or none
                    try:
                        os.sched_setscheduler(t, policy, param)
                    except OSError:
                        pass
                if exc.errno == errno.EPERM:
                    return (f"refused: SCHED_FIFO {priority}: {exc.strerror} (needs CAP_SYS_NICE or "
                            f"RLIMIT_RTPRIO >= {priority}; e.g. limits.conf '@lab - rtprio {priority}')")
                return f"unavailable: SCHED_FIFO {priority}: {exc.strerror}"
            done[tid] = before
        self._policies = done
        self._guard_stop.clear()
        self._guard = threading.Thread(target=self._watch_spin, args=(priority,), name="fifo-spin-guard", daemon=True)
        self._guard.start()
        return f"SCHED_FIFO {priority} on {len(done)} threads"

    def _lock_memory(self) -> str:
        if not sys.platform.startswith("linux"):
            return "unavailable: mlockall is Linux-only here"
        self._kept = _locked_ranges()  # e.g. zenoh's shared-memory page: locked again after munlockall
        libc = _libc()
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
            code = ctypes.get_errno()
            if code in (errno.EPERM, errno.ENOMEM):
                return (f"refused: mlockall: {os.strerror(code)} (needs CAP_IPC_LOCK or RLIMIT_MEMLOCK above "
                        f"the process's {_status_kb('VmSize') // 1024} MB)")
            return f"unavailable: mlockall: {os.strerror(code)}"
        self._locked = True
        return f"locked {_status_kb('VmLck') // 1024} MB (current and future pages)"

    def _pin(self, affinity: str | tuple[int, ...]) -> str:
        allowed = sorted(os.sched_getaffinity(0))
        if affinity == "auto":
            if len(allowed) < 2:
                return f"skipped: only CPU {allowed[0]} to run on"
            if self.slot is None:  # pinning every process to wherever it runs now could stack them on one CPU
                return "skipped: affinity auto needs the process's slot (RealtimeHost(..., slot=N))"
            cpus = {allowed[self.slot % len(allowed)]}
        else:
            cpus = set(affinity) & set(allowed)
            if not cpus:
                return f"refused: CPUs {list(affinity)} not among the allowed {allowed}"
        done = {}
        for tid in _threads():
            try:
                before = os.sched_getaffinity(tid)
                os.sched_setaffinity(tid, cpus)
            except ProcessLookupError:
                continue
            except OSError as exc:
                for t, was in done.items():
                    try:
                        os.sched_setaffinity(t, was)
                    except OSError:
                        pass
                what = "refused" if exc.errno == errno.EPERM else "unavailable"
                return f"{what}: CPU affinity {sorted(cpus)}: {exc.strerror}"
            done[tid] = before
        self._cpus = done
        return f"CPU {','.join(map(str, sorted(cpus)))} on {len(done)} threads"


#: prefix of the run-log line in which a rig or controller process reports its :attr:`RealtimeHost.states`
HOST_SETTINGS = "host settings: "


def settings_line(states: dict[str, str]) -> str:
    """The run-log text of a process's host settings (read back by :func:`settings_from_log`)."""
    return HOST_SETTINGS + json.dumps(states, sort_keys=True)


def settings_from_log(lines: Sequence[str]) -> dict[str, dict[str, str]]:
    """``{"rig heli1": states, "agent heli2": states, ...}`` from the run's log lines
    (``info: <role> <vehicle>: host settings: {...}``); malformed lines are skipped."""
    out = {}
    for line in lines:
        head, sep, body = line.partition(": " + HOST_SETTINGS)
        if not sep or not head.startswith("info: "):
            continue
        try:
            states = json.loads(body)
        except ValueError:
            continue
        if isinstance(states, dict):
            out[head.removeprefix("info: ")] = {str(k): str(v) for k, v in states.items()}
    return out


def _not_applied(state: str) -> bool:
    return state.startswith(("refused", "not permitted", "unavailable", "skipped", "dropped"))


def _process_cpu() -> float:
    """CPU seconds (user + system) of every thread of this process so far."""
    t = os.times()
    return t.user + t.system
