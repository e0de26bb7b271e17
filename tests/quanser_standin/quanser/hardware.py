"""Stand-in for ``quanser.hardware.HIL`` (tests only): a HIL board wired to a simulated
Quanser 3-DOF helicopter, so that a rig process with ``--driver quanser`` flies something.

Configured by the environment variable ``HELILAB_STANDIN`` (JSON): ``params`` (tandem3dof
parameters), ``counts_per_rev``, ``encoder_sign``, ``encoder_offset``, ``amplifier_gain``,
``period`` (s), ``log`` (a file). Every ``read_encoder`` call lets one period pass: the plant
(``vehicles`` tandem3dof, RK4 in steps of at most 1 ms) flies the motor volts last written
(DAC volts times the amplifier gain), then the encoders count its angles. Every
``write_analog`` appends ``wall time s, elevation rad, DAC volts...`` to the log.
"""

from __future__ import annotations

import json
import math
import os
import time

import numpy as np

import vehicles


class HIL:
    def __init__(self, board_type: str, board_id: str):
        cfg = json.loads(os.environ["HELILAB_STANDIN"])
        self.cfg = cfg
        self.vt = vehicles.get_type("tandem3dof")
        self.params = self.vt.make_params([cfg["params"]])
        x0, _ = self.vt.trim(self.params)
        self.x = x0[0].astype(float)
        self.volts = np.zeros(2)
        self.log = open(cfg["log"], "a")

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

    def write_analog(self, channels, n, buffer) -> None:
        self.volts[:] = np.asarray(buffer[:n], dtype=float)
        self.log.write(json.dumps([time.time(), float(self.x[0]), *map(float, self.volts)]) + "\n")
        self.log.flush()

    def close(self) -> None:
        self.log.close()
