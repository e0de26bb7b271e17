"""The supervisor: runs one experiment strategy over the bus (inside ``fleet run --backend bus``).

It opens the bus (a zenoh router on loopback, or a client of the lab's ``fleet router``),
serves each rig's and agent's run configuration from a queryable, starts local simulated
rigs and agents as separate processes (unless the experiment says they join from elsewhere),
waits for every rig, arms, starts, follows progress, stops, and hands the recorder's log back.
"""

from __future__ import annotations

import json
import random
import signal
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
import zenoh

from ..experiment import Experiment
from ..output import resolved_document
from ..runlog import RunLog
from ..progress import bar, compile_note
from .drivers.registry import SIMULATION
from .hosttuning import RealtimeHost, settings_from_log
from .logbook import LogBook
from .keys import REPLAY, fleet_key, parse_rig_key, parse_vehicle_key, rig_key, vehicle_key
from .bundles import host_bundles
from .presence import list_rigs, wait_for_rigs
from .protocol import INFO, STALL_TIMEOUT, START_LEAD, Control, Outbox, Role, Status, config_parts
from .recorder import SYNC_PERIOD, Recorder
from .safety import SafetyConfig
from .security import load_security
from .session import GOSSIP, free_tcp_port, open_client, open_session, tcp_endpoint
from ..wire import DropCounter, Kind

PROCESS_EXIT_TIMEOUT = 10.0  # s for a process started here to exit by itself, on top of a rig's descent bound
STARTUP_TIMEOUT = 60.0  # s for the processes started here to join the bus
LEAVE_GRACE = 1.0  # s after a rig's token vanished before that counts as the rig being lost
AGENTS_FINAL_TIMEOUT = 2.0  # s after STOP/ABORT for the agents' last statuses (with their CPU) to arrive
RIG_FINAL = (Status.DONE, Status.ABORTED, Status.ERROR, Status.REFUSED)  # how a rig's run ends
FINAL_SAMPLES_TIMEOUT = 5.0  # s after STOP/ABORT for every rig's final status and the truth rows it marks


@dataclass
class BusPlan:
    """Where things run: endpoints, which rigs/agents this supervisor starts itself."""

    mode: str = "lockstep"
    connect: list[str] = field(default_factory=list)  # an external router; empty = host one on loopback
    remote_rigs: list[str] = field(default_factory=list)
    remote_agents: list[str] = field(default_factory=list)
    rig_timeout: float = 30.0
    security_file: Path | None = None  # lab security file; needs an external router (connect)
    safety: dict | None = None  # safety section for the simulated rigs started here (see fleet.bus.safety)
    #: realtime: what every process asks of its host (fleet.bus.hosttuning.HostSettings: true, false or its JSON)
    host_tuning: bool | dict = True
    lowlatency: bool = True  # zenoh's lowlatency transport on the links whose both ends ask for it
    recorder_sync: float = SYNC_PERIOD  # s between the recorder's fsyncs (its unsynced window)
    layout: str = "hosts"  # hosts: one rig host + one controller host for what runs here; per-vehicle: one of each
    direct: bool = True  # hosts layout, own router, no security file: the hosts link as peers (fleet.bus.session.open_peer)


class BusRunError(RuntimeError):
    """The bus run could not start or finish; the message names the vehicle and the reason."""


class RunInterrupted(BusRunError):
    """SIGINT or SIGTERM before the run started (the processes started here are ended)."""

    def __init__(self, signame: str):
        super().__init__(f"interrupted by {signame} before the run started")
        self.signame = signame


class Supervisor:
    def __init__(self, exp: Experiment, strategy: str, K: np.ndarray, models: list, plan: BusPlan, workdir: Path):
        self.exp, self.strategy, self.K, self.models, self.plan = exp, strategy, K, models, plan
        self.workdir = workdir
        self.fleet = exp.name
        self.run_number = random.randrange(1, 2**31)
        self.document = resolved_document(exp)
        self.status: dict[tuple[str, int], tuple[Status, int]] = {}
        self.cpu: dict[tuple[str, int], float] = {}  # (vehicle, role) -> its share of its process's tick-loop CPU s
        self.left: list[tuple[str, float]] = []  # (rig, monotonic time) whose liveliness token disappeared
        self.drops = DropCounter("supervisor")
        self.logbook = LogBook(self.drops)
        self.reasons = self.logbook.lines  # the log lines kept, in arrival order
        self.lock = threading.Lock()
        self.children: list[subprocess.Popen] = []
        self.labels: dict[int, str] = {}  # PID -> what the process is: "agent heli2", "rig host heli1+heli2"
        self.pids: dict[str, int] = {}  # "heli2-agent": PID, also in workdir/pids.json
        self.interrupted: str | None = None  # name of the signal that ends the run
        self.following = False  # a signal while following ends the run (ABORT), before it ends the start-up
        self.bundles: dict[str, list[str]] = {}  # host -> its vehicles, for the hosts that bundle (fleet.bus.bundles)

    # --------------------------------------------------------------- callbacks
    def _on_config(self, query: zenoh.Query) -> None:
        ids = [v.id for v in self.exp.vehicles]
        key = str(query.key_expr)
        try:
            if key == vehicle_key(self.fleet, "*", "gains"):  # a controller host serving every vehicle
                vehicle, topic, index = ids[0], "gains", None
            else:
                _, vehicle, topic = parse_vehicle_key(key)
                index = ids.index(vehicle)
        except (ValueError, KeyError):
            query.reply_err(f"no vehicle {query.key_expr} in experiment {self.fleet}")
            return
        config = {"run": self.run_number, "mode": self.plan.mode, "strategy": self.strategy,
                  "experiment": self.document, "vehicle": index, "host_tuning": self.plan.host_tuning,
                  "bundles": self.bundles}
        if topic == "gains":  # an agent's: its own key, so that the router's ACL keeps the gains from rigs
            config["K"] = self.K.tolist()
        for part in config_parts(config):
            query.reply(vehicle_key(self.fleet, vehicle, topic), part)

    def _on_status(self, sample: zenoh.Sample) -> None:
        msg = self.drops.decode(sample.payload.to_bytes())
        if msg is None:
            return
        if msg.kind != Kind.STATUS or msg.payload.size < 3:
            self.drops.drop("kind", f"{msg.kind.name} of {msg.payload.size} values on a status key")
            return
        code, tick, role = msg.payload[:3]  # status samples may carry NaN or inf (wire.NONFINITE_OK)
        if not (np.isfinite(msg.payload[:3]).all() and 0 <= tick < 2**63):
            self.drops.drop("range", f"status [{code}, {tick}, {role}]")
            return
        try:
            _, vehicle, _ = parse_vehicle_key(str(sample.key_expr))
            code, role = Status(int(code)), Role(int(role))
        except ValueError as exc:
            self.drops.drop("range", str(exc))
            return
        with self.lock:
            self.status[(vehicle, role)] = (code, int(tick))
            if msg.payload.size >= 4 and np.isfinite(msg.payload[3]) and 0 <= msg.payload[3] < 1e6:
                self.cpu[(vehicle, role)] = float(msg.payload[3])

    def _on_rig_token(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:
            try:
                _, vehicle = parse_rig_key(str(sample.key_expr))
            except ValueError:
                return
            with self.lock:
                self.left.append((vehicle, time.monotonic()))

    def _on_log(self, sample: zenoh.Sample) -> None:
        try:
            _, vehicle, _ = parse_vehicle_key(str(sample.key_expr))
        except ValueError as exc:
            self.drops.drop("key", str(exc))
            return
        with self.lock:
            self.logbook.add(vehicle, sample.payload.to_bytes())

    # ---------------------------------------------------------------- running
    @contextmanager
    def signals(self):
        """SIGINT/SIGTERM end the run: while it is followed, :meth:`follow` returns
        ``interrupted`` (ABORT is published, the log kept); before, :class:`RunInterrupted`."""
        if threading.current_thread() is not threading.main_thread():
            yield
            return

        def handler(signum, _frame):
            self.interrupted = signal.Signals(signum).name
            if not self.following:
                raise RunInterrupted(self.interrupted)

        previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield
        finally:
            for sig, old in previous.items():
                signal.signal(sig, old)

    def run(self, progress: bool = True) -> RunLog:
        with self.signals():
            return self._run(progress)

    def _run(self, progress: bool) -> RunLog:
        security = load_security(self.plan.security_file) if self.plan.security_file else None
        if security is not None and not self.plan.connect:
            raise BusRunError("a secured bus run joins the lab's router: start 'fleet router --security FILE' and "
                              "give its endpoint (--connect or backend.connect)")
        listen = [] if self.plan.connect else [tcp_endpoint(free_tcp_port())]
        lowlatency = self.plan.lowlatency
        # hosting the router: its gossip lets the hosts started here link to each other directly (spawn)
        session = open_client(self.plan.connect, self.plan.rig_timeout, security=security, lowlatency=lowlatency) \
            if self.plan.connect else open_session(listen=listen, mode="router", lowlatency=lowlatency, extra=GOSSIP)
        endpoint = self.plan.connect[0] if self.plan.connect else listen[0]
        subs = [session.declare_queryable(vehicle_key(self.fleet, "*", "config"), self._on_config),
                session.declare_queryable(vehicle_key(self.fleet, "*", "gains"), self._on_config),
                session.declare_subscriber(vehicle_key(self.fleet, "*", "status"), self._on_status),
                session.declare_subscriber(vehicle_key(self.fleet, "*", "log"), self._on_log)]
        recorder = Recorder(session, self.fleet, self.exp, [m.x0 for m in self.models], self.workdir,
                            {"fleet": self.fleet, "strategy": self.strategy, "mode": self.plan.mode,
                             "run": self.run_number, "started": time.time()}, sync_period=self.plan.recorder_sync)
        control = Outbox(session, fleet_key(self.fleet, "control"), Kind.CONTROL)
        ids = [v.id for v in self.exp.vehicles]
        ended = False  # STOP or ABORT published
        try:
            self.refuse_replays(session, {})  # before anything starts, and again once the rigs are there
            if progress and len(self.plan.remote_rigs) < len(ids):  # the simulated rigs started here compile it
                from ..sim.dispatch import kernels_cold

                compile_note(kernels_cold())
            self.spawn(endpoint)
            local = [i for i in ids if i not in self.plan.remote_rigs]
            try:
                if local:  # processes started here get time to start up
                    wait_for_rigs(session, self.fleet, local, timeout=max(STARTUP_TIMEOUT, self.plan.rig_timeout))
                rigs = wait_for_rigs(session, self.fleet, ids, timeout=self.plan.rig_timeout)
            except TimeoutError as exc:
                raise BusRunError(f"{exc} (started here: {', '.join(i for i in ids if i not in self.plan.remote_rigs)}"
                                  f"; expected to join: {', '.join(self.plan.remote_rigs) or 'none'})") from None
            self.refuse_replays(session, rigs)
            self.bundles = host_bundles(rigs, ids, security)
            self.arm(control, ids)
            watch = session.liveliness().declare_subscriber(rig_key(self.fleet, "*"), self._on_rig_token)
            subs.append(watch)
            # while this token lives, rigs and agents know the supervisor (and its recorder) is there
            subs.append(session.liveliness().declare_token(fleet_key(self.fleet, "control")))
            ascent = self.take_off(control, ids)  # initial: rest: START once every rig is airborne
            with RealtimeHost(self.plan.host_tuning, enabled=self.plan.mode == "realtime", slot=0) as host:
                self.following = True
                if self.interrupted:  # a signal between arming and here
                    raise RunInterrupted(self.interrupted)
                # a rig obeys a START whose time lies near now (protocol.start_window)
                t_start = time.time() + (START_LEAD if self.plan.mode == "realtime" else 0.0)
                control.send([Control.START, self.run_number, t_start])
                cpu0 = time.process_time()
                status, message = self.follow(recorder, ids, progress)
                supervisor_cpu = time.process_time() - cpu0
            control.send([Control.STOP if status == "completed" else Control.ABORT, self.run_number])
            ended = True
            self.wait_final_samples(recorder, ids, FINAL_SAMPLES_TIMEOUT)
            self.wait_agents_final(ids, AGENTS_FINAL_TIMEOUT)  # their last status carries their CPU
            log = recorder.log(status, message, self.plan.mode)
            with self.lock:
                processes = settings_from_log(self.reasons)
            log.meta["timing"]["host_tuning"] = {"supervisor": dict(host.states), **processes}
            log.meta["timing"]["cpu_us_per_tick"] = self.cpu_per_tick(supervisor_cpu, recorder.progress())
            log.meta["timing"]["bundles"] = dict(self.bundles)
            recorder.log_take_off(log, ascent)
            with self.lock:
                log.meta["bus_messages"] = list(self.reasons)
            ours = self.drops.counts  # bad status and log samples
            log.meta["bus_drops"] = {k: log.meta["bus_drops"].get(k, 0) + ours.get(k, 0)
                                     for k in {**log.meta["bus_drops"], **ours}}
            return log
        finally:
            self.following = True  # from here on a signal must not cut the clean-up short
            if not ended:  # an exception, or a signal during start-up: whoever is armed or flying lands
                control.send([Control.ABORT, self.run_number])
            recorder.close()
            for sub in subs:
                sub.undeclare()
            control.close()
            self.reap()
            session.close()

    def spawn(self, endpoint: str) -> None:
        """Start the local simulated rigs and the agents as separate processes: one rig host and one
        controller host (``layout: hosts``), or one rig and one agent per vehicle (``per-vehicle``)."""
        if self.plan.layout not in ("hosts", "per-vehicle"):
            raise BusRunError(f"backend.layout {self.plan.layout!r}: expected hosts or per-vehicle")
        self.workdir.mkdir(parents=True, exist_ok=True)
        base = [sys.executable, "-m", "fleet.cli"]
        bus_options = ["--security", str(self.plan.security_file)] if self.plan.security_file else []
        bus_options += [] if self.plan.lowlatency else ["--no-lowlatency"]
        common = ["--fleet", self.fleet, "--connect", endpoint, "--once", *bus_options]
        rig_config = None
        if self.plan.safety:
            rig_config = self.workdir / "rig-config.yaml"
            rig_config.write_text(yaml.safe_dump({"safety": self.plan.safety}))
        rigs = [v for v in self.exp.vehicles if v.id not in self.plan.remote_rigs]
        agents = [v.id for v in self.exp.vehicles if v.id not in self.plan.remote_agents]
        for v in rigs:
            (self.workdir / f"{v.id}-params.yaml").write_text(
                yaml.safe_dump({"vehicle": v.vtype.name, "params": dict(v.params)}))
        rig_start = ["rig", "--connect-timeout", "60", *common]
        if self.plan.layout == "per-vehicle":
            for v in rigs:
                self._start(base + rig_start + ["--id", v.id, "--vehicle", v.vtype.name, "--params",
                                                str(self.workdir / f"{v.id}-params.yaml"), "--driver", SIMULATION,
                                                *(["--rig-config", str(rig_config)] if rig_config else [])],
                            f"{v.id}-rig", f"rig {v.id}")
            for vid in agents:
                self._start(base + ["agent", "--id", vid, *common], f"{vid}-agent", f"agent {vid}")
            return
        if self.plan.direct and not self.plan.connect and not self.plan.security_file:  # our own router, no ACL
            common.append("--direct")  # the two hosts link directly: states and commands skip the router hop
            rig_start.append("--direct")
        if rigs:
            host = [{"id": v.id, "vehicle": v.vtype.name, "params": f"{v.id}-params.yaml", "driver": SIMULATION,
                     **({"rig_config": rig_config.name} if rig_config else {})} for v in rigs]
            (self.workdir / "rig-host.yaml").write_text(yaml.safe_dump({"vehicles": host}, sort_keys=False))
            self._start(base + rig_start + ["--host", str(self.workdir / "rig-host.yaml")], "host-rig",
                        f"rig host {'+'.join(v.id for v in rigs)}")
        if agents:
            who = ["--all"] if len(agents) == self.exp.N else [a for vid in agents for a in ("--id", vid)]
            self._start(base + ["agent", *who, *common], "host-agent", f"controller host {'+'.join(agents)}")

    def _start(self, argv: list[str], name: str, label: str) -> None:
        """Start ``argv`` with its output in ``workdir/NAME.log``; its PID goes to ``workdir/pids.json``."""
        with open(self.workdir / f"{name}.log", "w") as log:
            self.children.append(subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL))
        self.pids[name] = self.children[-1].pid
        self.labels[self.children[-1].pid] = label
        (self.workdir / "pids.json").write_text(json.dumps(self.pids, indent=2))

    def refuse_replays(self, session: zenoh.Session, rigs: dict) -> None:
        """A run never flies with a replay: not when a rig announces itself as one (its metadata:
        ``replay`` or driver ``replay``), nor while a replay of this fleet is on the bus."""
        fake = sorted(vid for vid, rig in rigs.items()
                      if (rig.meta or {}).get("replay") or (rig.meta or {}).get("driver") == "replay")
        replays = sorted({r.vehicle for r in list_rigs(session, self.fleet, timeout=1.0, space=REPLAY)})
        if fake or replays:
            who = f"rigs {', '.join(fake)} announce themselves as a replay" if fake else \
                f"a replay of fleet {self.fleet!r} is on the bus (vehicles {', '.join(replays)})"
            raise BusRunError(f"{who}: a run never flies with a replay; stop the replay ('fleet replay') or "
                              "replay under another name with --fleet")

    def arm(self, control: Outbox, ids: list[str]) -> None:
        wanted = [(i, Role.RIG) for i in ids] + [(i, Role.AGENT) for i in ids]
        patience = max(STARTUP_TIMEOUT, self.plan.rig_timeout)  # agents started here may still be starting
        deadline = time.monotonic() + patience
        while time.monotonic() < deadline:
            control.send([Control.ARM, self.run_number])
            time.sleep(0.3)
            with self.lock:
                refused = [w for w in wanted if self.status.get(w, (None,))[0] == Status.REFUSED]
                armed = [w for w in wanted if self.status.get(w, (None,))[0] == Status.ARMED]
                reasons = list(self.reasons)
            if refused:
                raise BusRunError("refused to arm: " + "; ".join(reasons or [f"{v} {r.name.lower()}" for v, r in refused]))
            if len(armed) == len(wanted):
                return
            self._check_children()
        missing = [f"{v} ({r.name.lower()})" for v, r in wanted if self.status.get((v, r), (None,))[0] != Status.ARMED]
        raise BusRunError(f"not armed after {patience:g} s: {', '.join(missing)}")

    def take_off(self, control: Outbox, ids: list[str]) -> dict:
        """An experiment with vehicles at rest (``initial: rest``): TAKEOFF, then wait until every rig is
        AIRBORNE (:mod:`fleet.bus.takeoff`); returns each vehicle's take-off (``ascent_s``, from the
        periods its AIRBORNE status counts), or {} when nothing rests. A rig that fails, refuses or
        errs (or the take-off bound passing) ends the run: the caller's ABORT lands every rig."""
        if not any(v.at_rest for v in self.exp.vehicles):
            return {}
        bound = self.descent_bound() * 2 + STARTUP_TIMEOUT / 4  # the longest ramp up, settled, and a margin
        deadline = time.monotonic() + bound
        control.send([Control.TAKEOFF, self.run_number])
        while time.monotonic() < deadline:
            time.sleep(0.02)
            with self.lock:
                rigs = {i: self.status.get((i, Role.RIG), (None, 0)) for i in ids}
                reasons = [r for r in self.reasons if not r.startswith(INFO)]
            bad = [i for i, (code, _) in rigs.items() if code in (Status.ABORTED, Status.ERROR, Status.REFUSED)]
            if bad:
                raise BusRunError("take-off failed: " + ("; ".join(reasons) or ", ".join(bad)) + "; every rig lands")
            if all(code == Status.AIRBORNE for code, _ in rigs.values()):
                Ts = self.exp.control_period
                return {i: {"ascent_s": round(tick * Ts, 9), "airborne": True} for i, (_, tick) in rigs.items()}
            self._check_children()
        waiting = [i for i in ids if self.status.get((i, Role.RIG), (None,))[0] != Status.AIRBORNE]
        raise BusRunError(f"take-off: not airborne within {bound:g} s: {', '.join(waiting)}; every rig lands")

    def follow(self, recorder: Recorder, ids: list[str], progress: bool) -> tuple[str, str]:
        """Wait for every rig to finish; returns (status, message) like the simulator's."""
        ticks = recorder.ticks
        last, last_change = -1, time.monotonic()
        with bar(total=ticks, unit="tick", desc=f"{self.fleet} [bus {self.plan.mode}]", disable=not progress,
                 delay=2.0, leave=False) as shown:
            while True:
                time.sleep(0.05)
                done = recorder.progress()
                shown.update(done - shown.n)
                with self.lock:
                    rigs = {i: self.status.get((i, Role.RIG), (None, 0)) for i in ids}
                    agents = {i: self.status.get((i, Role.AGENT), (None, 0)) for i in ids}
                    reasons = list(self.reasons)
                    left = list(self.left)
                bad = [(i, s) for i, s in {**rigs, **{f"{i} agent": a for i, a in agents.items()}}.items()
                       if s[0] in (Status.ABORTED, Status.ERROR, Status.REFUSED)]
                # a rig that left after recording its last tick finished (its DONE may still be in flight)
                # its DONE and last samples may still be in flight when the token goes: wait LEAVE_GRACE
                gone = sorted({i for i, when in left if time.monotonic() - when > LEAVE_GRACE
                               and rigs.get(i, (None,))[0] != Status.DONE and not recorder.finished(ids.index(i))})
                if gone:
                    reasons += [f"rig {i} left the bus (its liveliness token disappeared)" for i in gone]
                bad += [(i, (Status.ABORTED, done)) for i in gone]
                dead = [d for d in self._dead_children() if not any(d in r for r in reasons)]
                if dead:
                    with self.lock:
                        self.reasons.extend(dead)
                    reasons += dead
                    bad.append(("process", (Status.ABORTED, done)))
                faults = [r for r in reasons if not r.startswith(INFO)]
                if recorder.chunks.error:  # e.g. the disk is full: nothing more would be recorded
                    return f"aborted: recorder: {recorder.chunks.error}", \
                        f"bus run aborted at tick {done}: the recorder cannot write; every rig lands"
                if self.interrupted:
                    t = done * self.exp.control_period
                    return f"interrupted at t = {t:.3f} s", \
                        f"{self.interrupted} at tick {done}: ABORT sent, every rig lands; the log up to there is kept"
                if bad:
                    return "aborted: " + "; ".join(faults or [f"{i} {s[0].name}" for i, s in bad]), \
                        f"bus run aborted at tick {min(s[1] for _, s in bad)}; the log up to there is kept"
                if all(s[0] == Status.DONE for s in rigs.values()) and done >= ticks:
                    blind = [ids[i] for i in recorder.uncommanded()]  # flown on the held input throughout
                    if blind:
                        return f"aborted: no command reached {', '.join(blind)} within two periods at any tick", \
                            "every tick of those vehicles flew on its held input: they were never under control"
                    return "completed", ""
                if done != last:
                    last, last_change = done, time.monotonic()
                elif time.monotonic() - last_change > STALL_TIMEOUT + 5:
                    return "aborted: no progress", f"no rig advanced for {STALL_TIMEOUT + 5:g} s (stuck at tick {done})"

    def wait_final_samples(self, recorder: Recorder, ids: list[str], timeout: float) -> bool:
        """After STOP or ABORT: wait (at most ``timeout`` s) for every rig's end-of-run marker and the
        rows it marks. A rig's final status is the marker: DONE (tick = the last tick) follows every row;
        ABORTED, ERROR or REFUSED at tick k follows the rows of ticks before k (a rig flushes them first).
        A rig that left the bus has sent all it will. Returns whether everything marked arrived."""
        deadline = time.monotonic() + timeout
        while True:
            with self.lock:
                final = {i: self.status.get((i, Role.RIG), (None, 0)) for i in ids}
                left = {i for i, _ in self.left}
            waiting = [i for i in ids if i not in left and not (
                final[i][0] in RIG_FINAL and recorder.finished(ids.index(i), through=self._marked(final[i])))]
            if not waiting:
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.01)

    def _marked(self, final: tuple) -> int:
        """Number of leading ticks a rig's final status says it has sent."""
        code, tick = final
        return self.exp.run.ticks if code == Status.DONE else min(int(tick), self.exp.run.ticks)

    def wait_agents_final(self, ids: list[str], timeout: float) -> None:
        """After STOP or ABORT: wait (at most ``timeout`` s) until every agent has said how it ended
        (a realtime agent that skipped ticks ends only on STOP)."""
        final = (Status.DONE, Status.ABORTED, Status.ERROR, Status.REFUSED)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                if all(self.status.get((i, Role.AGENT), (None,))[0] in final for i in ids):
                    return
            time.sleep(0.05)

    def cpu_per_tick(self, supervisor_cpu: float, ticks: int) -> dict:
        """CPU (user + system, every thread) per control tick, in us, over the tick loops: the
        rigs' and the agents' processes (from their statuses; a host splits its CPU over its
        vehicles), this process (supervisor, recorder and, without ``connect``, the router) and the sum."""
        with self.lock:
            cpu = dict(self.cpu)
        per = lambda seconds: round(seconds / max(1, ticks) * 1e6, 1)  # noqa: E731
        rigs = sum(v for (_, role), v in cpu.items() if role == Role.RIG)
        agents = sum(v for (_, role), v in cpu.items() if role == Role.AGENT)
        return {"layout": self.plan.layout, "rigs": per(rigs), "agents": per(agents),
                "supervisor": per(supervisor_cpu), "total": per(rigs + agents + supervisor_cpu),
                "reported_by": len(cpu)}

    def _dead_children(self) -> list[str]:
        """What the processes started here that died say: 'process agent heli2 exited with code -9'."""
        return [f"process {self.labels[child.pid]} exited with code {child.returncode}"
                for child in self.children if child.poll() not in (None, 0)]

    def _check_children(self) -> None:
        dead = self._dead_children()
        if dead:
            raise BusRunError(f"{'; '.join(dead)}; see {self.workdir}")

    def descent_bound(self) -> float:
        """The longest descent (s) of the rigs started here (their safety settings)."""
        config = self.workdir / "rig-config.yaml" if self.plan.safety else None
        return max(SafetyConfig.for_vehicle(v.vtype.name, config).descent_bound(v.vtype) for v in self.exp.vehicles)

    def reap(self) -> None:
        """Every process this supervisor started is ended by its PID: it gets the rigs' descent
        bound plus :data:`PROCESS_EXIT_TIMEOUT` to exit by itself, then SIGTERM (a rig still
        descending goes on) and the descent bound again, then SIGKILL."""
        try:
            descent = self.descent_bound()
        except ValueError:  # unusable safety settings: the rigs refused to arm and fly nothing
            descent = 0.0
        deadline = time.monotonic() + descent + PROCESS_EXIT_TIMEOUT
        for child in self.children:
            try:
                child.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                child.terminate()
                try:
                    child.wait(timeout=descent + 2.0)
                except subprocess.TimeoutExpired:
                    child.kill()
                    child.wait()
