"""``fleet rig check`` on the stand-in board with a scripted hand: the real command, its prompts answered
on stdin while the hand moves the helicopter on the board; wrong signs and counts per revolution are
found and corrected in the rig configuration (written to a temporary name, then renamed), the motors
pulse only after the user says yes."""

from __future__ import annotations

import math
import subprocess
import sys
import threading

import numpy as np
import pytest
import yaml
from standin_board import RIG, StandinBoard

from vehicles import get_type, load_param_set

REST = RIG["encoder_offset"][0]
#: where the hand holds the helicopter for each prompt (elevation, pitch, travel), rad
HAND = {"rest on the table": [REST, 0.0, 0.0], "horizontal": [0.0, 0.0, 0.0],
        "vertical": [REST, math.pi / 2, 0.0], "full turn": [REST, 0.0, 2 * math.pi]}


@pytest.fixture
def board(tmp_path):
    vt = get_type("tandem3dof")
    # the rig as wired: pitch counts the other way, travel has twice the configured resolution
    b = StandinBoard(tmp_path, load_param_set(vt.default_param_set, vt), counts_per_rev=[4096, 4096, 8192],
                     encoder_sign=[1, -1, 1], initial_counts=(123, -40, 1500))
    yield b
    b.stop()


def check(board, tmp_path, answers: dict[str, str], pulse: float = 0.0) -> tuple[subprocess.CompletedProcess, list]:
    rig = tmp_path / "rig.yaml"
    rig.write_text(yaml.safe_dump({**RIG, "counts_per_rev": [4096, 4096, 4096], "encoder_sign": [1, 1, 1],
                                   "watchdog": 0.2, "safety": {"watchdog_time": 1.0}}))
    proc = subprocess.Popen([sys.executable, "-m", "fleet.cli", "rig", "check", "--vehicle", "tandem3dof",
                             "--rig-config", str(rig), "--pulse", str(pulse)], env=board.env, text=True,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    lines, volts = [], []

    def hand():  # reads the prompts (bounded: the process ends its output), moves the rig, answers
        buf = ""
        while True:
            ch = proc.stdout.read(1)
            if not ch:
                return
            buf += ch
            if ch == "\n":
                lines.append(buf)
                buf = ""
            elif buf.endswith("press Enter ") or buf.endswith("[y/N] "):
                lines.append(buf)
                for key, angles in HAND.items():
                    if key in buf:
                        board.hand("place", angles)
                if "did the" in buf:
                    volts.append(board.events("write")[-2]["volts"])  # the pulse (then 0 V)
                answer = next((a for k, a in answers.items() if k in buf), "")
                proc.stdin.write(answer + "\n")
                proc.stdin.flush()
                buf = ""

    reader = threading.Thread(target=hand, daemon=True)
    reader.start()
    try:
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    reader.join(10)
    err = proc.stderr.read()
    return subprocess.CompletedProcess(proc.args, proc.returncode, "".join(lines), err), volts


def test_rig_check_finds_and_corrects_signs_and_counts_per_revolution(board, tmp_path):
    done, _ = check(board, tmp_path, {})
    assert done.returncode == 0, done.stdout + done.stderr
    assert "pitch: -1024 counts for 90.0 deg: sign -1" in done.stdout
    assert "travel: +8192 counts for 360.0 deg: sign +1, 8192 counts/rev (configured 4096)" in done.stdout
    assert "motor pulses" not in done.stdout  # no --pulse: no motor runs
    rig = yaml.safe_load((tmp_path / "rig.yaml").read_text())
    assert rig["encoder_sign"] == [1, -1, 1] and rig["counts_per_rev"] == [4096, 4096, 8192]
    assert rig["safety"] == {"watchdog_time": 1.0} and list(rig) == sorted(rig)  # the rest kept, in its order
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".rig.yaml")] == []  # no temporary left


def test_rig_check_pulses_each_motor_only_after_a_yes(board, tmp_path):
    done, volts = check(board, tmp_path, {"pulse each motor": "y", "did the": "y"}, pulse=0.5)
    assert done.returncode == 0, done.stdout + done.stderr
    np.testing.assert_array_equal(volts, [[0.5, 0.0], [0.0, 0.5]])
    assert board.hand("probe")["volts"] == [0.0] * 8
    refused, _ = check(board, tmp_path, {"pulse each motor": "n"}, pulse=0.5)
    assert refused.returncode == 0 and "motor pulses skipped" in refused.stdout


def test_rig_check_names_an_encoder_that_does_not_count(board, tmp_path):
    HAND_BEFORE = dict(HAND)
    try:
        HAND["horizontal"] = [REST, 0.0, 0.0]  # the hand raises the arm but the encoder is not connected
        done, _ = check(board, tmp_path, {})
    finally:
        HAND.update(HAND_BEFORE)
    assert done.returncode == 2
    assert "elevation: the encoder on channel 0 did not count" in done.stderr and "Traceback" not in done.stderr
