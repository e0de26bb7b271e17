"""``fleet rig check``: the bring-up a lab runs before a first flight, on a Quanser board.

Steps (the user at the rig, answering on the console):

1. open the board (its watchdog cleared, outputs at 0 V) and show live angles for a moment;
2. the helicopter rests on the table: the counters are set to the resting state (``safety.rest``);
3. per encoder, the user moves that axis by hand to a known angle (elevation: the arm horizontal; pitch:
   the body tilted front up to vertical; travel: one full turn counter-clockwise seen from above) and
   holds it: the counts moved give the encoder's sign and its counts per revolution, compared with the
   configuration (a deviation above :data:`CPR_TOLERANCE` is corrected to the measured value);
4. back to rest: the resting angle must read again within :data:`REST_TOLERANCE` (a slipping encoder,
   a loose coupling or a wrong count otherwise);
5. with ``pulse`` volts and the user's confirmation, each motor gets a short low-voltage pulse (the board's
   watchdog armed at 0 V meanwhile) and the user says whether the right motor spun;
6. the configuration is written back with the corrections (to a temporary name, then renamed).

Every number is in the configuration's units: counts, rad (shown in deg), DAC volts.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import yaml

from .base import DriverError
from .quanser import QuanserConfig, QuanserDriver

#: relative deviation of a measured counts per revolution from the configured one that is corrected
CPR_TOLERANCE = 0.05
#: rad: how far the resting angle may read from the configured one after the hand test
REST_TOLERANCE = math.radians(1.0)
#: (what to do, the angle moved from rest in rad as a function of the resting angles) per angle state
MOVES: dict[str, tuple[str, Callable[[np.ndarray], float]]] = {
    "elevation": ("raise the arm until it is horizontal", lambda rest: -rest[0]),
    "pitch": ("tilt the body, front motor up, until it stands vertical", lambda rest: math.pi / 2 - rest[1]),
    "travel": ("turn the helicopter one full turn counter-clockwise (seen from above)", lambda rest: 2 * math.pi),
}
PULSE_S = 0.5


class RigCheckError(DriverError):
    """A bring-up that cannot go on (the reason says what to fix)."""


def rig_check(rig_config: str | Path, vtype, ask: Callable[[str], str], say: Callable[[str], None],
              pulse: float = 0.0) -> dict:
    """Run the bring-up of the rig in ``rig_config`` for vehicle type ``vtype``; ``ask`` prompts the user
    and returns the answer, ``say`` prints a line. Returns the corrections written (key -> value)."""
    cfg = QuanserConfig.load(rig_config, 0.01)
    driver = QuanserDriver(QuanserConfig.load(rig_config, 0.01), vtype)
    names = [vtype.states[i].name for i in driver.angle_idx]
    driver.open()
    try:
        for note in driver.notes:
            say(note)
        say("live angles (deg): " + _angles_line(driver, names, seconds=1.0))
        ask("let the helicopter rest on the table, motors off; press Enter")
        rest = resting_state(vtype, rig_config)
        driver.zero_at_rest(rest)
        base = _counts(driver)
        signs, cprs = list(cfg.encoder_sign), list(cfg.counts_per_rev)
        for i, name in enumerate(names):
            what, moved = MOVES.get(name, (f"move {name} by +90 deg", lambda r: math.pi / 2))
            ask(f"{name}: {what}, and hold it there; press Enter")
            delta = int(_counts(driver)[i] - base[i])
            angle = moved(np.asarray(rest)[driver.angle_idx])
            if delta == 0:
                raise RigCheckError(f"{name}: the encoder on channel {cfg.encoder_channels[i]} did not count: check "
                                    "its cable and encoder_channels")
            sign = int(math.copysign(1, delta))  # counts = sign x angle x counts_per_rev / 2 pi
            measured = abs(delta) * 2 * math.pi / angle
            say(f"{name}: {delta:+d} counts for {math.degrees(angle):.1f} deg: sign {sign:+d}, "
                f"{measured:.0f} counts/rev (configured {cfg.counts_per_rev[i]:g})")
            signs[i] = sign
            if abs(measured - cfg.counts_per_rev[i]) > CPR_TOLERANCE * cfg.counts_per_rev[i]:
                cprs[i] = float(round(measured))
            ask(f"{name}: back to rest on the table; press Enter")
        driver.cfg.encoder_sign = [float(s) for s in signs]
        driver.cfg.counts_per_rev = cprs
        back = driver.angles(_counts(driver))
        off = back - rest[driver.angle_idx]
        if np.any(np.abs(off) > REST_TOLERANCE):
            worst = int(np.argmax(np.abs(off)))
            raise RigCheckError(f"{names[worst]}: back at rest it reads {math.degrees(back[worst]):.2f} deg, "
                                f"{math.degrees(off[worst]):+.2f} deg from the resting angle: the encoder slips or "
                                "the helicopter did not come back to rest")
        say(f"resting angles repeat within {math.degrees(np.max(np.abs(off))):.2f} deg")
        if pulse > 0:
            _pulse(driver, vtype, pulse, ask, say)
    finally:
        driver.close()
    changes = {}
    if signs != [int(s) for s in cfg.encoder_sign]:
        changes["encoder_sign"] = signs
    if cprs != list(cfg.counts_per_rev):
        changes["counts_per_rev"] = cprs
    if changes:
        write_config(rig_config, changes)
        say(f"{rig_config}: corrected " + ", ".join(f"{k} = {v}" for k, v in changes.items()))
    else:
        say(f"{rig_config}: signs and counts per revolution confirmed")
    return changes


def resting_state(vtype, rig_config) -> np.ndarray:
    """The state (SI) resting on the table: the first output at the rig's ``safety.rest``, the rest 0."""
    from ...units import display_factor
    from ..safety import SafetyConfig

    cfg = SafetyConfig.for_vehicle(vtype.name, rig_config)
    if cfg.rest is None:
        raise RigCheckError(f"a {vtype.name} has no resting value (safety.rest): give it in {rig_config}")
    x = np.zeros(vtype.n)
    x[vtype.output_states[0]] = cfg.rest / display_factor(vtype.outputs[0].unit)[0]
    return x


def _counts(driver: QuanserDriver) -> np.ndarray:
    driver._read_idle()
    return driver._buf.astype(np.int64)


def _angles_line(driver: QuanserDriver, names: list[str], seconds: float) -> str:
    t_end, q = time.monotonic() + seconds, None
    while time.monotonic() < t_end:
        q = driver.angles(_counts(driver))
    return ", ".join(f"{n} {math.degrees(v):.2f}" for n, v in zip(names, q))


def _pulse(driver: QuanserDriver, vtype, volts: float, ask, say) -> None:
    """Each analog output alone at ``volts`` DAC volts for :data:`PULSE_S` s, the watchdog armed."""
    if ask(f"pulse each motor at {volts:g} V for {PULSE_S:g} s (keep clear of the propellers)? [y/N]").strip().lower() \
            not in ("y", "yes"):
        say("motor pulses skipped")
        return
    inputs = [s.name for s in vtype.inputs]
    hil = driver.hil
    driver._hil("watchdog_start", hil.watchdog_start, driver.cfg.watchdog)
    driver.running = True
    try:
        for i, name in enumerate(inputs):
            v = np.zeros(len(inputs))
            v[i] = volts
            t_end = time.monotonic() + PULSE_S
            while time.monotonic() < t_end:
                driver._write(v)
                driver._check_watchdog()
                time.sleep(min(0.02, driver.cfg.watchdog / 4))
            driver._write(np.zeros(len(inputs)))
            if ask(f"did the {name} motor (analog channel {driver.cfg.analog_channels[i]}) spin? [y/N]").strip().lower() \
                    not in ("y", "yes"):
                raise RigCheckError(f"{name}: no spin on analog channel {driver.cfg.analog_channels[i]}: check the "
                                    "amplifier, its cable and analog_channels")
    finally:
        driver._write(np.zeros(len(inputs)))


def write_config(path: str | Path, changes: dict) -> None:
    """The rig configuration with ``changes``, written to a temporary name and renamed (keys kept, in order)."""
    path = Path(path)
    doc = yaml.safe_load(path.read_text()) or {}
    doc.update(changes)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(yaml.safe_dump(doc, sort_keys=False))
    os.replace(tmp, path)
