"""A real rig is paced by its board and guarded by the board's watchdog (issue 12 part 4), on the
stand-in board (tests/quanser_standin): a hardware-timed encoder task whose reads block on the
board's clock, and a watchdog in a process of its own that drops the outputs to 0 V when the rig
process dies (kill -9) or stalls."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
STANDIN = ROOT / "tests" / "quanser_standin"
PERIOD = 0.005
WATCHDOG = 0.1
#: a process that flies the Quanser driver on the stand-in: reads, writes 1 V, prints every 50th tick
FLY = """
import sys, time
import numpy as np
from fleet.bus.drivers import QuanserConfig, QuanserDriver
driver = QuanserDriver(QuanserConfig.load(sys.argv[1], {period}))
driver.open()
driver.warm_up()
t0 = time.monotonic()
for k in range(int(sys.argv[2])):
    driver.read_sensors()
    driver.write_actuators(np.array([3.0, 3.0]))
    if k % 50 == 49:
        print(k + 1, time.monotonic() - t0, flush=True)
if sys.argv[3] == "stall":
    time.sleep(10 * {watchdog})
    try:
        driver.read_sensors()
    except Exception as exc:
        print("refused:", exc, flush=True)
driver.close()
print("closed", flush=True)
""".format(period=PERIOD, watchdog=WATCHDOG)


def board(tmp_path: Path) -> tuple[Path, dict, Path]:
    from vehicles import get_type, load_param_set

    vt = get_type("tandem3dof")
    cfg = {"board_type": "q8_usb", "encoder_channels": [0, 1, 2], "analog_channels": [0, 1],
           "counts_per_rev": [4096.0] * 3, "amplifier_gain": 3.0, "watchdog": WATCHDOG}
    rig = tmp_path / "quanser.yaml"
    rig.write_text(yaml.safe_dump(cfg))
    log = tmp_path / "dac.jsonl"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(STANDIN), str(ROOT)]),
           "HELILAB_STANDIN": json.dumps({"params": load_param_set(vt.default_param_set, vt),
                                          "counts_per_rev": [4096.0] * 3, "encoder_sign": [1, 1, 1],
                                          "encoder_offset": [0.0, 0.0, 0.0], "amplifier_gain": 3.0,
                                          "period": PERIOD, "log": str(log)})}
    return rig, env, log


def fly(tmp_path, ticks: int, mode: str) -> subprocess.Popen:
    rig, env, _ = board(tmp_path)
    return subprocess.Popen([sys.executable, "-c", FLY, str(rig), str(ticks), mode], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


def expiries(log: Path) -> list:
    path = Path(str(log) + ".watchdog")
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


def test_the_board_clock_paces_the_reads_and_a_clean_close_stops_the_watchdog(tmp_path):
    proc = fly(tmp_path, 200, "run")
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, out
    lines = [line.split() for line in out.splitlines() if line[0].isdigit()]
    ticks, seconds = int(lines[-1][0]), float(lines[-1][1])
    assert ticks == 200 and seconds >= (ticks - 1) * PERIOD * 0.99  # no faster than the board's clock
    time.sleep(3 * WATCHDOG)
    assert expiries(tmp_path / "dac.jsonl") == []  # watchdog_stop on close: it never expired


def test_a_rig_killed_with_sigkill_has_its_outputs_dropped_by_the_board_watchdog(tmp_path):
    proc = fly(tmp_path, 100_000, "run")
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # bounded: wait until it flies
            line = proc.stdout.readline()
            if line and int(line.split()[0]) >= 100:
                break
        t_kill = time.time()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
    deadline = time.monotonic() + 5.0
    while not expiries(tmp_path / "dac.jsonl") and time.monotonic() < deadline:
        time.sleep(0.02)
    (t_expired, what, since_reload, *volts), = expiries(tmp_path / "dac.jsonl")
    rows = np.array([json.loads(line) for line in (tmp_path / "dac.jsonl").read_text().splitlines()])
    assert what == "expired" and volts == [0.0, 0.0]
    assert np.all(rows[-5:, 2:] == 1.0)  # it was flying (3 V motor = 1 V at the DAC) when it died
    print(f"MEASURED board watchdog: outputs at 0 V {t_expired - t_kill:.3f} s after SIGKILL "
          f"({since_reload:.3f} s after the last reload; watchdog {WATCHDOG} s)")
    assert WATCHDOG <= since_reload < WATCHDOG + 0.05
    assert t_expired - t_kill < WATCHDOG + 0.05


def test_a_stalled_rig_finds_its_outputs_at_zero_and_is_told_why(tmp_path):
    proc = fly(tmp_path, 60, "stall")
    out, _ = proc.communicate(timeout=60)
    assert "refused: quanser: the board's watchdog expired" in out, out
    assert [e[1] for e in expiries(tmp_path / "dac.jsonl")] == ["expired"]
