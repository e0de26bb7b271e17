"""Tests' handle on a stand-in Quanser board (tests/quanser_standin): start its process, give other
processes the environment that opens it, move the rig by hand, read its event log. The board process
is ended by its PID (:meth:`StandinBoard.stop`)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from multiprocessing.connection import Client
from pathlib import Path
from typing import Any, Callable

from procs import as_hardware
from waits import wait_until

ROOT = Path(__file__).resolve().parents[1]
STANDIN = ROOT / "tests" / "quanser_standin"
if str(STANDIN) not in sys.path:  # the stand-in's quanser.hardware, for drivers opened in the test process
    sys.path.append(str(STANDIN))
#: the rig configuration a Quanser 3-DOF helicopter on this board has (elevation, pitch, travel; front, back)
RIG = {"board_type": "q8_usb", "encoder_channels": [0, 1, 2], "analog_channels": [0, 1],
       "counts_per_rev": [4096.0, 4096.0, 8192.0], "encoder_sign": [1, 1, 1],
       "encoder_offset": [math.radians(-27.5), 0.0, 0.0], "amplifier_gain": 3.0, "dac_limits": [-5.0, 5.0]}


class StandinBoard:
    """One board process; ``env`` opens it (``quanser.hardware`` on the path, its socket named)."""

    def __init__(self, tmp: Path, params: dict, card: str = "q8_usb", initial_counts=(0, 0, 0),
                 counts_per_rev=None, encoder_sign=None, amplifier_gain: float | None = None):
        self.dir = tmp
        self.socket = str(tmp / f"board-{os.getpid()}-{id(self) % 100000}.sock")
        self.log = tmp / "board.jsonl"
        cfg = {"card_type": card, "params": params, "socket": self.socket, "log": str(self.log),
               "counts_per_rev": list(counts_per_rev or RIG["counts_per_rev"]),
               "encoder_sign": list(encoder_sign or RIG["encoder_sign"]), "initial_counts": list(initial_counts),
               "amplifier_gain": amplifier_gain or RIG["amplifier_gain"], "rest_elevation": RIG["encoder_offset"][0]}
        (tmp / "board.json").write_text(json.dumps(cfg))
        self.env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(STANDIN), str(ROOT),
                                                                 os.environ.get("PYTHONPATH", "")]),
                    "HELILAB_STANDIN_BOARD": self.socket}
        self.proc = subprocess.Popen([sys.executable, "-m", "quanser.board", str(tmp / "board.json")], env=self.env,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, text=True)
        line = self.proc.stdout.readline()  # bounded: the process prints one line or exits
        if "board ready" not in line:
            self.stop()
            raise RuntimeError(f"stand-in board did not start: {line}{self.proc.stdout.read()}")
        self.scheduling = as_hardware(self.proc.pid)  # its clock keeps pace, as a card's does
        self._hand = None

    def hand(self, what: str, *args):
        """A request of the test's hand to the board: ``probe``, ``place`` (hold it at these angles), ``release``."""
        from quanser.board import AUTHKEY

        if self._hand is None:
            self._hand = Client(self.socket, family="AF_UNIX", authkey=AUTHKEY)
        self._hand.send(("hand_" + what, args))
        status, value = self._hand.recv()
        assert status == "ok", value
        return value

    def events(self, kind: str | None = None) -> list[dict]:
        text = self.log.read_text() if self.log.exists() else ""
        rows = [json.loads(line) for line in text.split("\n")[:-1]]  # (the last: empty, or a line being written)
        return [r for r in rows if kind is None or r["event"] == kind]

    def wait_for(self, predicate: Callable[[], Any], timeout: float, what: str,
                 detail: Callable[[], str] | None = None) -> Any:
        """``predicate()``'s first truthy value (polled every 10 ms), or AssertionError after ``timeout`` s
        (with ``detail()`` when given)."""
        return wait_until(predicate, timeout, f"stand-in board: {what}", 0.01, detail=detail)

    def stop(self) -> None:
        if self._hand is not None:
            self._hand.close()
            self._hand = None
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(timeout=10)
        self.proc.stdout.close()
