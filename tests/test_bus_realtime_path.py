"""The rig's per-tick bookkeeping, run configurations in parts, publishers that wait for a
subscriber, and the host tuning of realtime runs."""

from __future__ import annotations

import ctypes
import struct
import threading

import numpy as np
import pytest
import zenoh

from fleet.bus import hosttuning
from fleet.bus.protocol import CONFIG_PART, Outbox, ProtocolError, config_parts, fetch_config
from fleet.bus.rigrun import RigRun, TruthBatcher
from fleet.bus.session import free_tcp_port, open_session, tcp_endpoint
from fleet.wire import Kind, decode
from vehicles import get_type
from waits import wait_queryable, wait_subscribed, wait_until


pytestmark = pytest.mark.bus

class CountingDriver:
    """A driver whose state is the number of periods stepped, and which remembers its inputs."""

    sample_index = -1  # no board clock (fleet.bus.drivers.Driver.sample_index)

    def __init__(self, n: int):
        self.x = np.zeros(n)
        self.inputs: list[np.ndarray] = []

    def read_sensors(self) -> np.ndarray:
        return self.x.copy()

    def truth(self) -> np.ndarray:
        return self.x.copy()

    def write_actuators(self, u: np.ndarray) -> None:
        self.inputs.append(np.array(u))

    def step(self) -> None:
        self.x += 1.0


class Safety:
    """The checks RigRun calls: no state limits, input limit |u| <= 10, a watchdog of ``limit`` misses."""

    def __init__(self, limit: int = 1000):
        self.misses, self.limit = 0, limit

    def check_state(self, y):
        return None

    def check_input(self, u):
        return "envelope: commanded V_f outside [-10, 10]" if np.any(np.abs(u) > 10) else None

    def command(self, fresh: bool):
        self.misses = 0 if fresh else self.misses + 1
        return "watchdog" if self.misses >= self.limit else None


def make_run(realtime: bool = True, safety: Safety | None = None) -> tuple[RigRun, CountingDriver]:
    vt = get_type("tandem3dof")
    driver = CountingDriver(vt.n)
    run = RigRun(0, vt, driver, safety or Safety(), realtime, u0=np.array([1.0, 1.0]), x0=np.zeros(vt.n),
                 divergence_limit=1e6)
    return run, driver


def command(u: list[float], c: float = 0.5, xi: float = 0.25) -> np.ndarray:
    return np.array([*u, c, c, xi, xi])  # tandem3dof: m = 2, p = 2


def opened(run: RigRun, k: int, t_pub_ns: int = 1_000_000_000) -> None:
    run.open_tick(k, jitter=2e-5)
    run.pub_ns[k] = t_pub_ns


def test_a_command_on_time_is_applied_at_once_and_recorded():
    run, driver = make_run()
    opened(run, 0)
    assert run.command(0, command([2.0, 3.0]), t_recv_ns=1_000_400_000) is None
    assert run.applied and driver.x[0] == 1.0  # the plant advanced when the command came
    np.testing.assert_array_equal(driver.inputs[-1], [2.0, 3.0])
    run.close_tick()  # already applied: nothing more happens
    assert driver.x[0] == 1.0
    [(tick, row)] = run.final_rows()
    n = run.n
    assert tick == 0 and row[0] == 0.0  # the state the command was computed from
    np.testing.assert_array_equal(row[n : n + 2], [2.0, 3.0])
    np.testing.assert_array_equal(row[n + 2 : n + 6], [0.5, 0.5, 0.25, 0.25])
    np.testing.assert_allclose(row[-3:], [400e-6, 2e-5, 0.0])


def test_a_missing_command_holds_the_input_and_a_late_one_still_counts_its_latency():
    run, driver = make_run()
    opened(run, 0)
    run.command(0, command([2.0, 3.0]), 1_000_100_000)
    run.close_tick()
    opened(run, 1, t_pub_ns=1_001_000_000)
    run.close_tick()  # no command for tick 1: the held input flies one more period
    np.testing.assert_array_equal(driver.inputs[-1], [2.0, 3.0])
    assert driver.x[0] == 2.0
    opened(run, 2, t_pub_ns=1_002_000_000)
    assert run.command(1, command([5.0, 5.0]), 1_002_300_000) == "late"  # after its deadline
    assert run.command(2, command([4.0, 4.0]), 1_002_200_000) is None
    assert run.command(2, command([9.0, 9.0]), 1_002_250_000) == "duplicate"
    assert run.command(7, command([9.0, 9.0]), 1_002_260_000) == "future"
    rows = dict(run.final_rows(before=2))
    assert sorted(rows) == [0, 1]
    np.testing.assert_allclose(rows[1][-3:], [1.3e-3, 2e-5, 1.0])  # late: arrival time kept, still a miss
    np.testing.assert_array_equal(rows[1][run.n : run.n + 2], [2.0, 3.0])  # it flew the held input
    assert run.command(0, command([1.0, 1.0]), 1_002_400_000) == "stale"  # its row is gone
    np.testing.assert_array_equal(driver.inputs[-1], [4.0, 4.0])


def test_a_command_after_its_deadline_is_late_even_before_the_tick_closes():
    """The rig's main thread may take the lock late; the deadline, not the lock order, decides."""
    run, driver = make_run()
    run.open_tick(0, jitter=0.0, deadline=1.001)  # tick 1 due at t = 1.001 s
    run.pub_ns[0] = 1_000_000_000
    assert run.command(0, command([2.0, 3.0]), t_recv_ns=1_001_200_000) == "late"
    assert not run.applied and not driver.inputs
    run.close_tick()  # the held input flies
    np.testing.assert_array_equal(driver.inputs[-1], [1.0, 1.0])
    [(_, row)] = run.final_rows()
    np.testing.assert_allclose(row[-3:], [1.2e-3, 0.0, 1.0])


def test_a_command_outside_the_envelope_is_not_applied_and_faults_the_run():
    run, driver = make_run()
    opened(run, 0)
    assert run.command(0, command([50.0, 0.0]), 1_000_100_000) is None
    assert run.fault.startswith("envelope") and run.fault_code == 9 and not driver.inputs
    assert run.command(0, command([1.0, 1.0]), 1_000_200_000) == "after-fault"
    assert run.final_rows() == []  # an open tick without a command is not a flown tick


def test_the_realtime_watchdog_counts_consecutive_misses():
    run, _ = make_run(safety=Safety(limit=3))
    for k in range(3):
        opened(run, k)
        run.close_tick()
    assert run.fault == "watchdog" and run.fault_code == 7


def test_a_runaway_in_the_tick_the_watchdog_fires_is_told_as_the_runaway():
    """The closed tick's checks, the graver first: the plant's state (code 8), then the watchdog (7)."""
    vt = get_type("tandem3dof")
    driver = CountingDriver(vt.n)  # its state counts the periods flown: 1 after the first
    run = RigRun(0, vt, driver, Safety(limit=1), True, u0=np.array([1.0, 1.0]), x0=np.zeros(vt.n),
                 divergence_limit=0.5)
    opened(run, 0)
    run.close_tick()  # no command (the watchdog's first miss) and a state 1.0 from the trim
    assert run.fault_code == 8 and run.fault.startswith("runaway state at tick 0")


def test_truth_batches_hold_consecutive_ticks_only():
    sent: list[tuple[int, int]] = []

    class Out:
        def send(self, payload, tick, t_sim):
            sent.append((tick, payload.size))

    batcher = TruthBatcher(Out(), batch=3, Ts=1e-3)
    row = np.zeros(4)
    batcher.emit([(0, row), (1, row), (2, row), (3, row)])
    batcher.emit([(5, row)])  # tick 4 never came: a new batch starts
    batcher.flush()
    assert sent == [(0, 12), (3, 4), (5, 4)]


@pytest.fixture
def lowlatency_bus():
    endpoint = tcp_endpoint(free_tcp_port())
    with open_session(listen=[endpoint], mode="router", lowlatency=True) as router, \
            open_session(connect=[endpoint], mode="client", lowlatency=True) as a, \
            open_session(connect=[endpoint], mode="client", lowlatency=True) as b:
        yield router, a, b


def test_a_large_configuration_travels_in_parts_over_the_lowlatency_transport(lowlatency_bus):
    """The lowlatency transport does not fragment: one reply of 600 kB would never arrive."""
    _, supervisor, rig = lowlatency_bus
    big = {"K": np.arange(75_000, dtype=float).tolist(), "experiment": {"name": "lab"}}
    parts = config_parts(big)
    assert len(parts) > 10 and all(len(p) <= CONFIG_PART + 16 for p in parts)

    def answer(query: zenoh.Query) -> None:
        for part in reversed(parts):  # in any order
            query.reply("helilab/lab/heli1/config", part)

    queryable = supervisor.declare_queryable("helilab/lab/*/config", answer)
    wait_queryable(rig, "helilab/lab/heli1/config")
    try:
        assert fetch_config(rig, "helilab/lab/heli1/config", timeout=5.0)["K"] == big["K"]
    finally:
        queryable.undeclare()


def test_parts_of_two_configurations_are_not_mixed(lowlatency_bus):
    _, supervisor, rig = lowlatency_bus
    first, second = config_parts({"K": [1.0] * 9000}), config_parts({"K": [2.0] * 9000})
    assert len(first) == len(second) == 2

    def answer(query: zenoh.Query) -> None:
        for part in (first[0], second[1], second[0]):  # the first configuration never completes
            query.reply("helilab/lab/heli1/config", part)

    queryable = supervisor.declare_queryable("helilab/lab/*/config", answer)
    wait_queryable(rig, "helilab/lab/heli1/config")
    try:
        assert fetch_config(rig, "helilab/lab/heli1/config", timeout=3.0)["K"] == [2.0] * 9000
    finally:
        queryable.undeclare()

    def headerless(query: zenoh.Query) -> None:
        query.reply("helilab/lab/heli1/config", b'{"schema": 1}')

    queryable = supervisor.declare_queryable("helilab/lab/*/config", headerless)
    wait_queryable(rig, "helilab/lab/heli1/config")
    try:
        with pytest.raises(ProtocolError, match="part header"):
            fetch_config(rig, "helilab/lab/heli1/config", timeout=3.0)
    finally:
        queryable.undeclare()


def test_an_only_if_matched_publisher_sends_while_someone_subscribes(lowlatency_bus):
    _, rig, monitor = lowlatency_bus
    out = Outbox(rig, "helilab/lab/heli1/z", Kind.Z, 0, "heli1", only_if_matched=True)
    try:
        assert out.send([0.1, 0.2], tick=1) == 0  # nobody listens: not even encoded
        got: list[bytes] = []
        arrived = threading.Event()
        sub = monitor.declare_subscriber("helilab/lab/heli1/z",
                                         lambda s: (got.append(s.payload.to_bytes()), arrived.set()))
        wait_until(lambda: out.send([0.1, 0.2], tick=2) != 0, 5, "a send that reaches the subscriber", 0.02)
        assert arrived.wait(5)
        msg = decode(got[0])
        assert msg.kind == Kind.Z and msg.tick == 2 and list(msg.payload) == [0.1, 0.2]
        sub.undeclare()
    finally:
        out.close()


def test_the_cpu_wake_latency_request_is_held_while_open(tmp_path):
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    with hosttuning.CpuWakeLatency(device=str(device)) as wake:
        assert wake.state == "held"
        assert struct.unpack("i", device.read_bytes()) == (0,)  # 0 us requested
    assert wake._fd is None
    with hosttuning.CpuWakeLatency(enabled=False, device=str(device)) as wake:
        assert wake.state == "off"
    with hosttuning.CpuWakeLatency(device=str(tmp_path / "missing")) as wake:
        assert wake.state.startswith("unavailable") and "missing" in wake.state
    with hosttuning.CpuWakeLatency(device=str(tmp_path)) as wake:  # any other OSError: said, not raised
        assert wake.state.startswith("unavailable") and str(tmp_path) in wake.state


def test_timer_slack_is_reduced_for_realtime_processes():
    prctl = ctypes.CDLL(None).prctl
    PR_GET_TIMERSLACK = 30
    before = prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0)
    done = []

    def in_thread():  # a thread of its own: the test process keeps its slack
        done.append((hosttuning.reduce_timer_slack(1), prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0)))

    worker = threading.Thread(target=in_thread)
    worker.start()
    worker.join(5)
    assert done == [(True, 1)]
    assert prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0) == before


def test_a_link_uses_the_lowlatency_transport_only_when_both_ends_ask():
    """A lowlatency client of a default router still gets a 100 kB sample (the link fell back);
    between lowlatency ends the same sample cannot travel (no fragmentation)."""
    for router_ll, expected in ((False, [100, 100_000]), (True, [100])):
        endpoint = tcp_endpoint(free_tcp_port())
        with open_session(listen=[endpoint], mode="router", lowlatency=router_ll), \
                open_session(connect=[endpoint], mode="client", lowlatency=True) as a, \
                open_session(connect=[endpoint], mode="client", lowlatency=True) as b:
            got: list[int] = []
            sub = b.declare_subscriber("helilab/x", lambda s: got.append(len(s.payload.to_bytes())))
            wait_subscribed(a, "helilab/x")
            a.put("helilab/x", b"1" * 100)
            a.put("helilab/x", b"2" * 100_000)
            # a small marker after both on the same link (resent: the lowlatency link drops the batch with the
            # oversized sample): once one is here, anything sent before it that travels has arrived
            # (a deadline, not a pause: the marker comes within 0.1 s on an idle host; a loaded one, or a link
            # the oversized batch made zenoh rebuild, can take seconds)
            try:
                wait_until(lambda: a.put("helilab/x", b"3" * 101) or 101 in got, 30.0, "a marker sent after both", 0.05)
            except AssertionError as exc:
                raise AssertionError(f"{exc} (router lowlatency {router_ll}; sizes received {got[:10]})") from None
            assert [n for n in got if n != 101] == expected
            sub.undeclare()
