"""Stand-in for ``quanser.hardware.HIL`` (tests only): a HIL board wired to a simulated
Quanser 3-DOF helicopter, so that a rig process with ``--driver quanser`` flies something.

Configured by the environment variable ``HELILAB_STANDIN`` (JSON): ``params`` (tandem3dof
parameters), ``counts_per_rev``, ``encoder_sign``, ``encoder_offset``, ``amplifier_gain``,
``period`` (s), ``log`` (a file). Every ``read_encoder`` call lets one period pass: the plant
(``vehicles`` tandem3dof, RK4 in steps of at most 1 ms) flies the motor volts last written
(DAC volts times the amplifier gain), then the encoders count its angles. Every
``write_analog`` appends ``wall time s, elevation rad, DAC volts...`` to the log.

Hardware-timed tasks (``task_create_encoder_reader``, ``task_start``, ``task_read_encoder``): the
board samples on its own clock, ``task_start`` time + k periods; the k-th read blocks until that
instant (wall clock), lets the plant fly to it and returns the counts of that sample; a reader more
than ``samples_in_buffer`` samples behind gets a buffer-overflow ``HILError``, as on the real board.
The watchdog (``watchdog_*``) runs in a process of its own (:mod:`quanser.board`); on expiry the
outputs go to their expiration state, ``write_analog`` is refused until ``watchdog_clear``, and the
expiry is appended to ``log + ".watchdog"``.
"""

from __future__ import annotations

import json
import math
import os
import time

import numpy as np

import vehicles


class HILError(Exception):
    """An error of the stand-in board (the SDK's quanser.hardware.HILError)."""


class Clock:
    HARDWARE_CLOCK_0 = 0
    SYSTEM_CLOCK_1 = -1


class HIL:
    INFINITE = -1

    def __init__(self, board_type: str, board_id: str):
        cfg = json.loads(os.environ["HELILAB_STANDIN"])
        self.cfg = cfg
        self.vt = vehicles.get_type("tandem3dof")
        self.params = self.vt.make_params([cfg["params"]])
        x0, _ = self.vt.trim(self.params)
        self.x = x0[0].astype(float)
        self.volts = np.zeros(2)
        self.log = open(cfg["log"], "a")
        self.task = None
        self.expiration = [0.0, 0.0]
        self.watchdog = None

    def _advance(self) -> None:
        period = self.cfg["period"]
        steps = max(1, math.ceil(period / 1e-3 - 1e-9))
        h = period / steps
        u = self.volts[None, :] * self.cfg["amplifier_gain"]
        f = lambda x: self.vt.f(x[None, :], u, self.params)[0]  # noqa: E731
        for _ in range(steps):
            k1 = f(self.x)
            k2 = f(self.x + h / 2 * k1)
            k3 = f(self.x + h / 2 * k2)
            k4 = f(self.x + h * k3)
            self.x = self.x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    def read_encoder(self, channels, n, buffer) -> None:
        self._advance()
        q = (self.x[:3] - np.asarray(self.cfg["encoder_offset"])) * np.asarray(self.cfg["encoder_sign"])
        buffer[:n] = np.round(q / (2 * math.pi) * np.asarray(self.cfg["counts_per_rev"]))[:n]

    # ------------------------------------------------------------ hardware-timed task
    def task_create_encoder_reader(self, samples_in_buffer, channels, num_channels):
        self.task = {"buffer": int(samples_in_buffer), "channels": list(channels)[:num_channels], "t0": None, "k": 0}
        return self.task

    def task_start(self, task, clock, frequency, num_samples):
        if abs(1.0 / frequency - self.cfg["period"]) > 1e-12:
            raise HILError(f"stand-in board simulates a period of {self.cfg['period']} s, task asks for {1 / frequency}")
        task["t0"], task["k"] = time.monotonic(), 0

    def task_read_encoder(self, task, num_samples, buffer):
        if task["t0"] is None:
            raise HILError("task not started")
        due = task["t0"] + task["k"] * self.cfg["period"]
        behind = (time.monotonic() - due) / self.cfg["period"]
        if behind > task["buffer"]:
            raise HILError(f"-{int(behind)} samples: task buffer overflow (HIL_BUFFER_OVERFLOW)")
        while (left := due - time.monotonic()) > 0:  # the board's clock paces the reader
            time.sleep(left)
        task["k"] += 1
        self.read_encoder(task["channels"], len(task["channels"]), buffer)

    def task_stop(self, task):
        task["t0"] = None

    def task_delete(self, task):
        self.task = None

    # ------------------------------------------------------------ watchdog (its own process)
    def watchdog_set_analog_expiration_state(self, channels, num_channels, voltages):
        self.expiration = [float(v) for v in voltages[:num_channels]]

    def watchdog_start(self, timeout):
        import subprocess
        import sys

        self.watchdog = subprocess.Popen([sys.executable, "-m", "quanser.board", self.cfg["log"] + ".watchdog",
                                          json.dumps(self.expiration)], stdin=subprocess.PIPE, text=True)
        self._tell(f"start {float(timeout)!r}")
        self._expired = False
        self._timeout, self._reloaded = float(timeout), time.monotonic()

    def _tell(self, line: str) -> None:
        self.watchdog.stdin.write(line + "\n")
        self.watchdog.stdin.flush()

    def watchdog_reload(self):
        if self.watchdog is None:
            return True
        if self._expired or time.monotonic() - self._reloaded >= self._timeout:
            self._expired = True
            self.volts[:] = self.expiration
            return False
        self._tell("reload")
        self._reloaded = time.monotonic()
        return True

    def watchdog_stop(self):
        if self.watchdog is not None:
            self._tell("stop")
            self.watchdog.stdin.close()
            self.watchdog.wait(timeout=5)
            self.watchdog = None

    def watchdog_clear(self):
        self._expired = False

    def write_analog(self, channels, n, buffer) -> None:
        if self.watchdog is not None and self._expired:
            raise HILError("the watchdog expired: outputs are in their expiration state until watchdog_clear")
        self.volts[:] = np.asarray(buffer[:n], dtype=float)
        self.log.write(json.dumps([time.time(), float(self.x[0]), *map(float, self.volts)]) + "\n")
        self.log.flush()

    def close(self) -> None:
        if self.watchdog is not None:
            self.watchdog_stop()
        self.log.close()
