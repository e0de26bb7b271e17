"""Rig drivers: the simulated driver reproduces the simulator; the Quanser driver's I/O mapping."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest
import yaml
from waits import wait_until

from fleet.bus.drivers import DriverError, QuanserConfig, QuanserDriver

RIG = {"board_type": "q8_usb", "board_id": "0", "encoder_channels": [0, 1, 2],
       "counts_per_rev": [4096, 4096, 8192], "encoder_sign": [1, -1, 1],
       "encoder_offset": [math.radians(-27.5), 0.0, 0.0], "analog_channels": [0, 1], "amplifier_gain": 3.0, "watchdog": 0.1,
       "dac_limits": [-5.0, 5.0], "rate_filter": 0.0}


@pytest.fixture
def rig_file(tmp_path):
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(RIG))
    return path


def test_quanser_driver_without_the_sdk_gives_a_clear_error(rig_file, monkeypatch):
    monkeypatch.setitem(sys.modules, "quanser", None)
    driver = QuanserDriver(QuanserConfig.load(rig_file, 0.001))
    with pytest.raises(DriverError, match=r"needs Quanser's Python HIL API .*simulate the rig"):
        driver.open()


@pytest.fixture
def board(tmp_path, monkeypatch):
    from standin_board import StandinBoard
    from vehicles import get_type, load_param_set

    vt = get_type("tandem3dof")
    b = StandinBoard(tmp_path, load_param_set(vt.default_param_set, vt), counts_per_rev=RIG["counts_per_rev"],
                     encoder_sign=RIG["encoder_sign"], initial_counts=(0, 0, 1500))
    monkeypatch.setenv("HELILAB_STANDIN_BOARD", b.socket)
    yield b
    b.stop()


def test_quanser_driver_zeroes_at_rest_and_maps_counts_and_volts(rig_file, board):
    """On the stand-in board: counters set at rest despite a travel counter at +1500, angles from counts
    (signs, counts per revolution), rates from consecutive board samples, volts clipped at the DAC."""
    from vehicles import get_type

    driver = QuanserDriver(QuanserConfig.load(rig_file, 0.005), get_type("tandem3dof"))
    driver.open()
    try:
        assert board.hand("probe")["volts"] == [0.0] * 8  # opened in the safe state
        driver.zero_at_rest(np.array([math.radians(-27.5), 0, 0, 0, 0, 0]))  # it rests on the table
        np.testing.assert_allclose(driver.read_sensors()[:3], [math.radians(-27.5), 0.0, 0.0], atol=2 * math.pi / 4096)
        board.hand("place", [0.2, 0.3, -0.5])  # the hand holds it there
        driver.enable()
        y = driver.read_sensors()
        np.testing.assert_allclose(y[:3], [0.2, 0.3, -0.5], atol=2 * math.pi / 4096)
        driver.write_actuators(np.array([6.0, 30.0]))  # motor volts -> DAC volts, clipped at 5 V
        assert board.hand("probe")["volts"][:2] == [2.0, 5.0]
        assert driver.sample_index >= 0 and driver.channel_counts() == {"encoders": 3, "analog": 2}
    finally:
        driver.close()
    assert board.hand("probe")["volts"][:2] == [0.0, 0.0] and not board.hand("probe")["owner"]


def test_the_standin_board_is_as_strict_as_the_cffi_binding(board):
    """Buffers through the buffer protocol, reinterpreted byte for byte; t_uint32 range; HIL.INFINITE."""
    from quanser.hardware import HIL, HILError

    hil = HIL("q8_usb", "0")
    try:
        channels = np.array([0, 1, 2], dtype=np.uint32)
        with pytest.raises(TypeError, match="buffer protocol"):
            hil.read_encoder([0, 1, 2], 3, np.zeros(3, dtype=np.int32))
        wrong = np.zeros(3, dtype=np.float64)  # counts need int32: the bytes land in the doubles' halves
        hil.read_encoder(channels, 3, wrong)
        assert wrong[1] != 1500.0
        counts = np.zeros(3, dtype=np.int32)
        hil.read_encoder(channels, 3, counts)
        assert counts[2] == 1500  # kept since power-on
        with pytest.raises(OverflowError):
            hil.task_create_encoder_reader(-1, channels, 3)
        assert HIL.INFINITE == 0x7FFFFFFF
        with pytest.raises(HILError) as err:
            HIL("q8_usb", "0")  # one process at a time
        assert err.value.error_code == -109 and "in use" in err.value.get_error_message()
    finally:
        hil.close()


def test_a_board_that_cannot_open_is_a_driver_error_with_the_sdk_code(rig_file, board):
    from quanser.hardware import HIL

    other = HIL("q8_usb", "0")
    try:
        driver = QuanserDriver(QuanserConfig.load(rig_file, 0.005))
        with pytest.raises(DriverError, match=r"cannot open the board: HIL error -109: The board is in use"):
            driver.open()
    finally:
        other.close()


def test_fresh_readings_after_a_stall_and_a_watchdog_that_outlives_the_session(rig_file, board):
    """After 40 ms without reads the next reading is the newest sample; an expired watchdog (q8: 0 V
    with the digital tristate state) is cleared, and said, by the next open."""
    import time

    driver = QuanserDriver(QuanserConfig.load(rig_file, 0.005))
    driver.open()
    driver.enable()
    for _ in range(10):
        driver.next_sample()
    time.sleep(0.04)
    before = driver.sample_index
    after = driver.next_sample()
    assert after - before >= 8 and board.events("read")[-1]["unread"] <= 1
    driver.write_actuators(np.array([3.0, 3.0]))
    # no reload for longer than the watchdog (0.1 s): the board's own clock expires it
    probe = wait_until(lambda: (hand := board.hand("probe"))["expired"] and hand, 10, "the board's watchdog expiring",
                       0.02)
    assert probe["volts"] == [0.0] * 8
    driver.close()
    again = QuanserDriver(QuanserConfig.load(rig_file, 0.005))
    again.open()
    try:
        assert again.notes == ["the board's watchdog expired in an earlier session: cleared"]
        again.write_actuators(np.array([3.0, 3.0]))
        assert board.hand("probe")["volts"][:2] == [1.0, 1.0]
    finally:
        again.close()


@pytest.mark.parametrize("change, message", [
    ({"encoder_channels": [0, 1]}, r"rig\.yaml \(driver quanser\): \(top level\): counts_per_rev: one value per encoder "
                                   r"channel \(2\), got 3$"),
    ({"amplifier_gain": 0}, r"amplifier_gain: must be > 0, got 0$"),
    ({"counts_per_rev": None}, r"\(top level\): required key 'counts_per_rev' is missing$"),
    ({"dac_limits": [5, -5]}, r"dac_limits: the lower limit must be below the upper one, got \[5, -5\]$"),
    ({"board_typo": "q8"}, r"rig\.yaml: \(top level\): unknown key 'board_typo' \(did you mean 'board_type'\?\)$"),
])
def test_quanser_config_is_validated(tmp_path, change, message):
    path = tmp_path / "rig.yaml"
    doc = {**RIG, **change}
    path.write_text(yaml.safe_dump({k: v for k, v in doc.items() if v is not None}))
    with pytest.raises(DriverError, match=message):
        QuanserConfig.load(path, 0.001)


def test_disable_writes_zero_and_never_reloads_the_watchdog(rig_file, board, monkeypatch):
    from quanser.hardware import HILError

    driver = QuanserDriver(QuanserConfig.load(rig_file, 0.005))
    driver.open()
    try:
        driver.enable()
        driver.next_sample()
        driver.write_actuators(np.array([3.0, 3.0]))
        monkeypatch.setattr(driver.hil, "watchdog_reload", lambda: pytest.fail("disable() reloaded the watchdog"))
        driver.disable()
        assert board.hand("probe")["volts"][:2] == [0.0, 0.0]

        def broken(*args):
            raise HILError(-4)

        monkeypatch.setattr(driver.hil, "write_analog", broken)
        with pytest.raises(DriverError, match=r"writing 0 V: HIL error -4: One of the arguments is invalid"):
            driver.disable()  # not expired: a failed write is an error, not a reason to keep the outputs alive
    finally:
        monkeypatch.undo()
        driver.close()


def test_the_q8_watchdog_needs_the_digital_tristate_state_too(board):
    """What the driver works around: on a Q8 the analog 0 V expiration state alone is refused."""
    from quanser.hardware import HIL, HILError

    hil = HIL("q8_usb", "0")
    try:
        hil.watchdog_set_analog_expiration_state(np.arange(8, dtype=np.uint32), 8, np.zeros(8))
        with pytest.raises(HILError) as err:
            hil.watchdog_start(0.1)
        assert err.value.error_code == -614
    finally:
        hil.close()


def test_a_realtime_host_flies_without_the_linux_only_settings(monkeypatch):
    from fleet.bus import hosttuning

    monkeypatch.setattr(hosttuning.sys, "platform", "win32")
    with hosttuning.RealtimeHost({"fifo": 20, "affinity": "auto", "mlockall": True}, enabled=True, slot=1) as host:
        pass
    assert host.states["fifo"] == host.states["affinity"] == "unavailable: Linux-only (this is win32)"
    assert host.states["mlockall"] == host.states["wake_latency"] == "unavailable: Linux-only (this is win32)"


def test_a_stall_past_the_task_buffer_restarts_the_task_and_reads_fresh(tmp_path, board):
    """Buffer overflow (QERR_BUFFER_OVERFLOW) is told from other errors: the task restarts, the samples
    lost are counted, the next reading is fresh; an SDK without HIL.INFINITE gets 0x7fffffff."""
    import time

    import quanser.hardware as hardware

    path = tmp_path / "slow.yaml"
    path.write_text(yaml.safe_dump({**RIG, "watchdog": 1.0, "task_buffer": 0.02}))
    infinite = hardware.HIL.INFINITE
    del hardware.HIL.INFINITE  # an older SDK
    try:
        driver = QuanserDriver(QuanserConfig.load(path, 0.005))
        driver.open()
        driver.enable()
        for _ in range(5):
            driver.next_sample()
        time.sleep(0.1)  # 20 periods behind, the buffer holds 4
        before, overflows = driver.sample_index, driver.overflows
        after = driver.next_sample()
        assert driver.overflows == overflows + 1 and after - before >= 19
        assert board.events("read")[-1]["unread"] == 0
        driver.close()
    finally:
        hardware.HIL.INFINITE = infinite
