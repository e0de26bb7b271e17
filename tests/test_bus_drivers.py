"""Rig drivers: the simulated driver reproduces the simulator; the Quanser driver's I/O mapping."""

from __future__ import annotations

import math
import sys
import types

import numpy as np
import pytest
import yaml

from fleet.bus.drivers import DriverError, QuanserConfig, QuanserDriver

RIG = {"board_type": "q8_usb", "board_id": "0", "encoder_channels": [0, 1, 2],
       "counts_per_rev": [4096, 4096, 8192], "encoder_sign": [1, -1, 1],
       "encoder_offset": [-0.4712, 0.0, 0.0], "analog_channels": [0, 1], "amplifier_gain": 3.0,
       "dac_limits": [-5.0, 5.0], "rate_filter": 0.0}


class FakeHIL:
    """Stands in for Quanser's SDK object (quanser.hardware.HIL): records calls, serves counts."""

    def __init__(self, board_type, board_id):
        self.opened = (board_type, board_id)
        self.counts = np.zeros(3, dtype=np.int32)
        self.writes = []
        self.reads = 0
        self.closed = False

    def read_encoder(self, channels, n, buffer):
        self.reads += 1
        buffer[:n] = self.counts[:n]

    def task_create_encoder_reader(self, samples_in_buffer, channels, n):
        self.task_channels = list(channels)[:n]
        return "task"

    def task_start(self, task, clock, frequency, samples):
        self.task_started = (clock, frequency, samples)

    def task_read_encoder(self, task, samples, buffer):
        self.read_encoder(self.task_channels, len(self.task_channels), buffer)

    def task_stop(self, task):
        self.task_started = None

    def task_delete(self, task):
        self.task_deleted = True

    def watchdog_set_analog_expiration_state(self, channels, n, volts):
        self.expiration = list(volts[:n])

    def watchdog_start(self, timeout):
        self.watchdog = timeout

    def watchdog_reload(self):
        self.reloads = getattr(self, "reloads", 0) + 1
        return True

    def watchdog_stop(self):
        self.watchdog = None

    def write_analog(self, channels, n, buffer):
        self.writes.append((list(channels), np.array(buffer[:n], dtype=float)))

    def close(self):
        self.closed = True


@pytest.fixture
def rig_file(tmp_path):
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(RIG))
    return path


def test_quanser_driver_without_the_sdk_gives_a_clear_error(rig_file, monkeypatch):
    monkeypatch.setitem(sys.modules, "quanser", None)
    driver = QuanserDriver(QuanserConfig.load(rig_file, 0.001))
    with pytest.raises(DriverError, match=r"needs Quanser's Python HIL API .*--driver sim"):
        driver.open()


def test_quanser_driver_maps_counts_and_volts(rig_file, monkeypatch):
    hardware = types.ModuleType("quanser.hardware")
    hardware.HIL = FakeHIL
    package = types.ModuleType("quanser")
    package.hardware = hardware
    monkeypatch.setitem(sys.modules, "quanser", package)
    monkeypatch.setitem(sys.modules, "quanser.hardware", hardware)
    driver = QuanserDriver(QuanserConfig.load(rig_file, 0.001))
    driver.open()
    hil = driver.hil
    assert hil.opened == ("q8_usb", "0")
    np.testing.assert_array_equal(hil.writes[-1][1], [0.0, 0.0])  # opened in the safe state
    hil.counts[:] = [0, 0, 0]
    driver.read_sensors()
    hil.counts[:] = [1024, 512, 2048]  # quarter turn, eighth turn (sign -1), quarter turn
    y = driver.read_sensors()
    np.testing.assert_allclose(y[:3], [math.pi / 2 - 0.4712, -math.pi / 4, math.pi / 2])
    np.testing.assert_allclose(y[3:], [(math.pi / 2) / 0.001, (-math.pi / 4) / 0.001, (math.pi / 2) / 0.001])
    reads = hil.reads
    np.testing.assert_array_equal(driver.truth(), y)  # the last measurement: no second read per tick
    assert hil.reads == reads
    driver.resync()  # after a stall: no rate from a difference over the gap, the rates hold
    hil.counts[:] = [4096, 4096, 4096]
    np.testing.assert_allclose(driver.read_sensors()[3:], y[3:])
    assert hil.reads == reads + 1
    driver.write_actuators(np.array([6.0, 30.0]))  # motor volts -> DAC volts, clipped at 5 V
    np.testing.assert_allclose(hil.writes[-1][1], [2.0, 5.0])
    driver.close()
    assert hil.closed and np.all(hil.writes[-1][1] == 0.0)


@pytest.mark.parametrize("change, message", [
    ({"encoder_channels": [0, 1]}, r"rig\.yaml \(driver quanser\): encoder_channels: needs at least 3 items, got 2$"),
    ({"amplifier_gain": 0}, r"amplifier_gain: must be > 0, got 0$"),
    ({"counts_per_rev": None}, r"\(top level\): required key 'counts_per_rev' is missing$"),
    ({"dac_limits": [5, -5]}, r"dac_limits: the lower limit must be below the upper one, got \[5, -5\]$"),
    ({"board_typo": "q8"}, r"rig\.yaml: \(top level\): unknown key 'board_typo'$"),
])
def test_quanser_config_is_validated(tmp_path, change, message):
    path = tmp_path / "rig.yaml"
    doc = {**RIG, **change}
    path.write_text(yaml.safe_dump({k: v for k, v in doc.items() if v is not None}))
    with pytest.raises(DriverError, match=message):
        QuanserConfig.load(path, 0.001)
