"""Real-time host settings (fleet.bus.hosttuning.RealtimeHost): applied to every thread inside the
``with`` block, restored after it, and refused (a state that says why, no exception) without permission."""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import textwrap
import threading
import time
from dataclasses import replace

import pytest

from fleet.bus.hosttuning import DEFAULT, OFF, SPIN_WINDOW, HostSettings, HostTuningError, RealtimeHost
from fleet.config.experiment import BackendSpec

ALL = {"wake_latency": True, "fifo": 20, "mlockall": True, "affinity": "auto"}
may_fifo = os.geteuid() == 0 or resource.getrlimit(resource.RLIMIT_RTPRIO)[0] >= 20
LIFE = 600.0  # s: the most the test's helper threads wait for it to end them
may_lock = os.geteuid() == 0 or resource.getrlimit(resource.RLIMIT_MEMLOCK)[0] == resource.RLIM_INFINITY


def policy(tid: int = 0) -> int:
    return os.sched_getscheduler(tid) & ~os.SCHED_RESET_ON_FORK


def vm_locked_kb() -> int:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmLck:"))


@pytest.mark.skipif(not (may_fifo and may_lock), reason="needs CAP_SYS_NICE and CAP_IPC_LOCK (root) or rlimits")
@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="affinity: auto needs two CPUs")
def test_settings_apply_to_every_thread_and_are_restored():
    cpus_before, policy_before = os.sched_getaffinity(0), policy()
    locked_before = vm_locked_kb()  # earlier tests in this process (zenoh sessions) may hold locked pages
    stop = threading.Event()
    # the threads live until the test ends them (stop), bounded by LIFE s: on a loaded host, locking this
    # process's memory alone can take longer than a short timer would leave them
    early = threading.Thread(target=stop.wait, args=(LIFE,), daemon=True)  # exists before, as zenoh's threads do
    early.start()
    try:
        check_inside_and_after(early, stop, cpus_before, policy_before, locked_before)
    finally:
        stop.set()
        early.join(5)


def check_inside_and_after(early: threading.Thread, stop: threading.Event, cpus_before: set, policy_before: int,
                           locked_before: int) -> None:
    with RealtimeHost(ALL, slot=1) as host:
        assert policy() == os.SCHED_FIFO and os.sched_getparam(0).sched_priority == 20
        assert policy(early.native_id) == os.SCHED_FIFO
        pinned = os.sched_getaffinity(0)
        assert len(pinned) == 1 and os.sched_getaffinity(early.native_id) == pinned
        assert pinned == {sorted(cpus_before)[1]}  # slot 1 of the allowed CPUs
        locked_inside = vm_locked_kb()
        assert locked_inside > locked_before + 1024
        late = threading.Thread(target=stop.wait, args=(LIFE,), daemon=True)  # inherits, is restored too
        late.start()
        assert policy(late.native_id) == os.SCHED_FIFO
        assert host.states["fifo"].startswith("SCHED_FIFO 20 on") and host.states["mlockall"].startswith("locked")
        assert host.states["affinity"].startswith("CPU ")
    try:
        assert policy() == policy_before == os.SCHED_OTHER
        assert policy(early.native_id) == policy(late.native_id) == os.SCHED_OTHER
        assert os.sched_getaffinity(0) == os.sched_getaffinity(late.native_id) == cpus_before
        assert abs(vm_locked_kb() - locked_before) <= 256  # kB: what others lock meanwhile moves a little
    finally:
        stop.set()
        late.join(5)


def test_without_permission_each_setting_is_refused_with_a_reason_and_nothing_raises():
    """An unprivileged process (nobody, RLIMIT_RTPRIO 0, RLIMIT_MEMLOCK 64 kB) asks for everything."""
    script = textwrap.dedent("""
        import json, os, resource, sys
        from fleet.bus.hosttuning import RealtimeHost  # imported before dropping privilege
        resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
        resource.setrlimit(resource.RLIMIT_MEMLOCK, (65536, 65536))
        if os.geteuid() == 0:
            os.setgid(65534)
            os.setuid(65534)
        with RealtimeHost({"wake_latency": True, "fifo": 20, "mlockall": True, "affinity": [0]}) as host:
            inside = os.sched_getscheduler(0)
        print(json.dumps({"states": host.states, "state": host.state, "policy": inside}))
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=30,
                          env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    out = json.loads(proc.stdout)
    states = out["states"]
    assert states["fifo"].startswith("refused: SCHED_FIFO 20") and "RLIMIT_RTPRIO" in states["fifo"]
    assert states["mlockall"].startswith("refused: mlockall") and "RLIMIT_MEMLOCK" in states["mlockall"]
    assert states["wake_latency"].startswith(("not permitted", "unavailable"))
    assert states["affinity"] == "CPU 0 on 1 threads"  # a process may always pin itself
    assert out["policy"] == os.SCHED_OTHER
    assert "fifo refused" in out["state"] and "mlockall refused" in out["state"]


def test_affinity_auto_without_a_slot_is_skipped():
    """Pinning each process to wherever it runs now could stack them all on one CPU."""
    before = os.sched_getaffinity(0)
    with RealtimeHost({"wake_latency": False, "affinity": "auto"}) as host:
        assert os.sched_getaffinity(0) == before
    assert host.states["affinity"].startswith("skipped: affinity auto needs")


def test_disabled_applies_nothing():
    before = os.sched_getaffinity(0)
    with RealtimeHost(ALL, enabled=False) as host:
        assert policy() == os.SCHED_OTHER and os.sched_getaffinity(0) == before
    assert host.state == "off" and set(host.states.values()) == {"off"}


def test_a_priority_outside_the_schedulers_range_is_refused(monkeypatch):
    monkeypatch.setattr(os, "sched_get_priority_max", lambda policy: 10)  # a kernel with a narrow range
    with RealtimeHost({"fifo": 20}) as host:
        assert policy() == os.SCHED_OTHER
    assert host.states["fifo"] == "refused: SCHED_FIFO priority 20 outside 1..10"


@pytest.mark.parametrize("value, expected", [
    (True, DEFAULT),
    (False, OFF),
    (["fifo", "affinity"], HostSettings(wake_latency=False, fifo=20, affinity="auto")),
    ({"fifo": 30, "mlockall": True}, replace(DEFAULT, fifo=30, mlockall=True)),
    ({"affinity": [1, 0, 1]}, replace(DEFAULT, affinity=(0, 1))),
    ({"fifo": False, "affinity": "off"}, replace(DEFAULT, fifo=0, affinity=None)),
])
def test_selections_parse_from_the_experiment_and_travel_as_json(value, expected):
    spec = BackendSpec(host_tuning=value).host_tuning
    settings = HostSettings.parse(spec)
    assert settings == expected
    assert HostSettings.parse(json.loads(json.dumps(settings.to_config()))) == settings


@pytest.mark.parametrize("value, named", [
    ({"fifo": 100}, "backend.host_tuning.fifo"),
    ({"speed": True}, "unknown setting 'speed'"),
    (["mlockall", "turbo"], "unknown setting 'turbo'"),
    ({"affinity": "some"}, "backend.host_tuning.affinity"),
    ("yes", "expected true, false"),
])
def test_bad_selections_name_the_key(value, named):
    with pytest.raises(HostTuningError, match=named.replace(".", r"\.")):
        HostSettings.parse(value)


@pytest.mark.skipif(not may_lock, reason="needs CAP_IPC_LOCK (root) or an unlimited RLIMIT_MEMLOCK")
def test_pages_locked_before_stay_locked_after_the_block():
    """zenoh locks a shared-memory page of its own; munlockall at the end must not unlock it."""
    import ctypes
    import mmap

    base = vm_locked_kb()  # earlier tests' zenoh sessions in this process may hold locked pages too
    page = mmap.mmap(-1, mmap.PAGESIZE)
    libc = ctypes.CDLL(None, use_errno=True)
    address = ctypes.addressof(ctypes.c_char.from_buffer(page))
    assert libc.mlock(ctypes.c_void_p(address), ctypes.c_size_t(mmap.PAGESIZE)) == 0
    try:
        with RealtimeHost({"wake_latency": False, "mlockall": True}) as host:
            assert vm_locked_kb() > base + 1024
        assert host.states["mlockall"].startswith("locked")
        page_kb = mmap.PAGESIZE // 1024
        assert base + page_kb - 256 <= vm_locked_kb() <= base + page_kb + 256  # kB; others' locks move a little
        if base == 0:
            assert vm_locked_kb() == page_kb
    finally:
        libc.munlock(ctypes.c_void_p(address), ctypes.c_size_t(mmap.PAGESIZE))
        del address
        page.close()


@pytest.mark.skipif(not may_fifo, reason="needs CAP_SYS_NICE (root) or RLIMIT_RTPRIO >= 20")
def test_a_process_that_spins_on_fifo_is_taken_off_it():
    """A busy loop on SCHED_FIFO would starve the host: the guard drops FIFO within a few windows."""
    with RealtimeHost({"wake_latency": False, "fifo": 10}) as host:
        end = time.monotonic() + 4 * SPIN_WINDOW
        while time.monotonic() < end and not host.states["fifo"].startswith("dropped"):
            pass  # spinning, bounded
        assert policy() == os.SCHED_OTHER
    assert host.states["fifo"].startswith("dropped: SCHED_FIFO 10 taken off") and "fifo dropped" in host.state


@pytest.mark.skipif(not may_fifo, reason="needs CAP_SYS_NICE (root) or RLIMIT_RTPRIO >= 20")
def test_a_process_that_mostly_sleeps_keeps_fifo():
    with RealtimeHost({"wake_latency": False, "fifo": 10}) as host:
        for _ in range(int(2.5 * SPIN_WINDOW / 1e-3)):
            time.sleep(1e-3)  # a 1 kHz loop
        assert policy() == os.SCHED_FIFO
    assert host.states["fifo"].startswith("SCHED_FIFO 10 on")
