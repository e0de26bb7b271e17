"""Republishing a recorded run on the bus (``fleet replay DIR``), at its recorded times.

For every vehicle of ``DIR/log.npz``, tick k goes out at ``start + t[k] / speed`` (wall clock) as
the rigs and agents sent it: ``state`` (the logged true state x, n values), ``z`` (performance
outputs, deviation from trim, p), ``cmd`` (u (m), c (p), xi (p)), and ``truth`` (one row per tick,
batched as the rigs do: x, u, c, xi and the timing, for bus runs the recorded latency, jitter and
miss flag of ``bus/truth.chunks``, for simulations 0, 0, 0: a simulation has no transport); ``status`` RUNNING at the start and DONE (or ABORTED, as the run ended)
at the end. Each vehicle also holds a liveliness token and answers ``meta`` (driver ``replay``,
``replay: true``), and ``config`` is answered with the recorded experiment. Wire messages carry the
recorded tick and simulated time.

A replay can never reach a rig: every key it publishes, answers or announces lies in the replay key
space ``helilab/@replay/<fleet>/...`` (:data:`fleet.bus.keys.REPLAY`), whose verbatim ``@replay``
chunk no wildcard matches, while every rig, agent and supervisor builds its keys under ``helilab/``
(a monitor shows replays by subscribing there by name). A replay never publishes ``control``, and
refuses a fleet name in use (live rigs or a supervisor on it) all the same: replay under another name
with ``--fleet``.
"""

from __future__ import annotations

import random
import signal
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import zenoh
from tqdm import tqdm

from ..runfolder import RunFolder, read_run
from ..wire import Kind
from .keys import REPLAY, check_name, fleet_key, parse_vehicle_key, vehicle_key
from .presence import announce_rig, list_rigs
from .protocol import Outbox, Role, Status, config_parts
from .rigrun import truth_batch
from .session import open_client


class ReplayError(RuntimeError):
    """The replay cannot start; the message says why (e.g. live rigs on the fleet)."""


#: longest step between two logged ticks, in control periods (a recorded run steps by one period)
MAX_STEP_PERIODS = 10


def log_seconds(run: RunFolder, rate: float) -> float:
    """Seconds of log time a pass covers; :class:`ReplayError` for a time axis no run records (a step
    between ticks longer than :data:`MAX_STEP_PERIODS` control periods), which would stall the replay."""
    steps = np.diff(run.arrays["t"])
    if steps.size and steps.max() > MAX_STEP_PERIODS / rate:
        k = int(steps.argmax())
        raise ReplayError(f"{run.path / 'log.npz'}: t jumps by {steps[k]:g} s from tick {k} to {k + 1}, more than "
                          f"{MAX_STEP_PERIODS} control periods of {1 / rate:g} s: not the time axis of a recorded run")
    return float(run.arrays["t"][-1] - run.arrays["t"][0]) if steps.size else 0.0


class Replay:
    """The publishers of one replay (use :func:`replay`)."""

    def __init__(self, session: zenoh.Session, run: RunFolder, fleet: str):
        self.session, self.run, self.fleet = session, run, fleet
        self.doc = run.experiment_doc
        self.rate = run.control_rate
        self.number = random.randrange(1, 2**31)
        self.out: list[dict[str, Outbox]] = []
        self.rigs = []
        for i, vid in enumerate(run.vehicles):
            self.out.append({topic: Outbox(session, vehicle_key(fleet, vid, topic, REPLAY), kind, i, vid) for topic, kind in
                             (("state", Kind.STATE), ("z", Kind.Z), ("cmd", Kind.CMD), ("status", Kind.STATUS),
                              ("truth", Kind.STATE))})
            params = ((self.doc.get("fleet") or [{}] * len(run.vehicles))[i] or {}).get("params") or {}
            self.rigs.append(announce_rig(session, fleet, vid, vehicle_type=run.meta["types"][i],
                                          parameters=params if isinstance(params, dict) else {},
                                          rate_hz=self.rate, driver="replay", replay=True))
        self.config = session.declare_queryable(vehicle_key(fleet, "*", "config", REPLAY), self._on_config)

    def _on_config(self, query: zenoh.Query) -> None:
        try:
            _, vehicle, _ = parse_vehicle_key(str(query.key_expr), REPLAY)
            index = self.run.vehicles.index(vehicle)
        except ValueError:
            query.reply_err(f"no vehicle {query.key_expr} in the replay of {self.fleet}")
            return
        config = {"run": self.number, "mode": "replay", "strategy": self.run.meta.get("strategy"),
                  "experiment": self.doc, "vehicle": index}
        for part in config_parts(config):
            query.reply(vehicle_key(self.fleet, vehicle, "config", REPLAY), part)

    def status(self, code: Status, tick: int) -> None:
        for out in self.out:
            out["status"].send([float(code), float(tick), float(Role.RIG)], tick=tick)

    def play(self, speed: float, stop: threading.Event, progress: bool) -> int:
        """Publish every tick at its time; returns the number of ticks sent (fewer if stopped)."""
        run, a = self.run, self.run.arrays
        T, N = run.ticks, len(run.vehicles)
        widths = [(len(run.states(i)), len(run.inputs(i))) for i in range(N)]
        truth = _truth_rows(run, widths)
        batch, pending = truth_batch(self.rate), [[] for _ in range(N)]
        self.status(Status.RUNNING, 0)
        start = time.time() + 0.2
        t = a["t"]
        k = 0
        with tqdm(total=T, unit="tick", desc=f"replay {self.fleet}", disable=not progress, leave=False) as bar:
            while k < T and not stop.is_set():
                due = start + (t[k] - t[0]) / speed
                left = due - time.time()
                if left > 0:
                    stop.wait(min(left, 1.0))  # a stop (SIGINT, SIGTERM) is seen within 1 s, whatever the speed
                    continue
                t_sim = float(t[k])
                for i in range(N):
                    n, m = widths[i]
                    out = self.out[i]
                    out["state"].send(a["x"][k, i, :n], tick=k, t_sim=t_sim)
                    out["z"].send(a["z"][k, i], tick=k, t_sim=t_sim)
                    out["cmd"].send(np.concatenate([a["u"][k, i, :m], a["c"][k, i], a["xi"][k, i]]), tick=k, t_sim=t_sim)
                    pending[i].append(truth[i][k])
                    if len(pending[i]) == batch or k == T - 1:
                        first = k + 1 - len(pending[i])
                        out["truth"].send(np.concatenate(pending[i]), tick=first, t_sim=float(t[first]))
                        pending[i] = []
                k += 1
                if k % 100 == 0 or k == T:
                    bar.update(k - bar.n)
        ended = Status.DONE if k == T and str(run.meta.get("status", "")) == "completed" else Status.ABORTED
        self.status(ended, max(k - 1, 0))
        return k

    def close(self) -> None:
        self.config.undeclare()
        for rig in self.rigs:
            rig.close()
        for out in self.out:
            for o in out.values():
                o.close()


def _truth_rows(run: RunFolder, widths: list[tuple[int, int]]) -> list[np.ndarray]:
    """Per vehicle, the ``truth`` rows (T, n+m+2p+4) of the run (see fleet.bus.rig.RigRun): the recorded
    timing of a bus run, zeros (no transport) for a simulation."""
    a, tm = run.arrays, run.timing
    rows = []
    for i, (n, m) in enumerate(widths):
        if tm:
            latency = np.where(np.isfinite(tm["latency"][:, i]), tm["latency"][:, i], -1.0)  # -1: lost, as rigs send it
            timing = np.stack([latency, np.nan_to_num(tm["jitter"][:, i]), tm["miss"][:, i]], axis=1)
        else:
            timing = np.zeros((run.ticks, 3))
        timing = np.concatenate([np.full((run.ticks, 1), -1.0), timing], axis=1)  # board sample: none
        rows.append(np.concatenate([a["x"][:, i, :n], a["u"][:, i, :m], a["c"][:, i], a["xi"][:, i], timing], axis=1))
    return rows


def replay(directory: str | Path, connect: Sequence[str], speed: float = 1.0, fleet: str | None = None,
           security=None, lowlatency: bool = True, loop: bool = False, progress: bool = True) -> int:
    """Replay run folder ``directory`` on the bus at ``connect`` until its end (or SIGINT/SIGTERM);
    with ``loop``, again and again. Returns the number of ticks sent in the last pass."""
    run = read_run(directory)
    fleet = check_name(fleet or run.meta.get("experiment", ""), "fleet name")
    seconds = log_seconds(run, run.control_rate) / speed
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    session = open_client(list(connect), timeout=30.0, security=security, lowlatency=lowlatency)
    try:
        live = sorted({r.vehicle for r in list_rigs(session, fleet, timeout=1.0)})
        if live:
            raise ReplayError(f"fleet {fleet!r} has live rigs ({', '.join(live)}): a replay must not "
                              "send them commands; replay under another name with --fleet")
        if any(r.ok is not None for r in session.liveliness().get(fleet_key(fleet, "control"), timeout=1.0)):
            raise ReplayError(f"fleet {fleet!r} has a run in progress (its supervisor is on the bus); replay under "
                              "another name with --fleet")
        player = Replay(session, run, fleet)
        try:
            print(f"fleet replay: {run.path} on fleet {fleet} ({run.ticks} ticks at {player.rate:g} Hz, "
                  f"speed {speed:g}: {seconds:,.1f} s a pass)", flush=True)
            while True:
                sent = player.play(speed, stop, progress)
                if not loop or stop.is_set():
                    return sent
        finally:
            player.close()
    finally:
        session.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
