"""A controller host: the controllers of one, several or all vehicles of a fleet, on the bus.

It runs the simulator's own tick step (``control_tick`` of :func:`fleet.sim.dispatch.plant_kernels`) on
the measurements it receives, once per tick for every vehicle it serves, and publishes one
``cmd`` per served vehicle on that vehicle's own key (so the router's ACL stays per vehicle).
It subscribes to the ``state`` of exactly the vehicles its served vehicles' gains need: each
one's own and those whose states its K rows (or the errors it integrates) use, i.e. the
predecessor in a serial chain with block-diagonal gains and every vehicle with a centralized
gain; one wildcard subscriber when that is the whole fleet. (A rig publishes one ``state`` per
tick; its ``z`` goes out only while a monitor subscribes, so the predecessor's outputs come
with its state.) The host integrates the errors of every vehicle its gains depend on, so no
integral state has to travel; serving the whole fleet, it keeps exactly one integrator and one
law state per vehicle, advanced with one ``dt`` for all (no replicas that drift apart when
realtime ticks are skipped).

Per-vehicle layout: one host per vehicle (``fleet agent --id heli2``). Hosts layout: one host
for all (``fleet agent --all``).
"""

from __future__ import annotations

import gc
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

from ..controllers import own_controllers
from ..experiment import OWN, ExperimentError, resolve_experiment
from ..pipeline import prepare
from ..reference import sampled
from ..sim.build import Layout, build_controller, build_plant
from ..sim.dispatch import plant_kernels
from ..sim.kernels import control_workspace
from .keys import host_key, vehicle_key
from .node import BusNode
from .origin import BundleOrigins, Origins
from .plausibility import Plausibility
from .hosttuning import RealtimeHost, settings_line
from .protocol import STALL_TIMEOUT, BundleOutbox, Control, Outbox, ProtocolError, Role, Status, fetch_config
from ..wire import Kind


def needed_vehicles(layout: Layout, K: np.ndarray, Ce: np.ndarray, index: int, p: int,
                    estimated: frozenset[int] = frozenset()) -> set[int]:
    """The vehicles whose measured state agent ``index`` needs (its own always).

    Starts from the nonzero columns of K's rows for this vehicle's inputs and of Ce's rows for
    its errors; an integral state of another vehicle pulls in that vehicle's error columns too
    (the agent integrates that error itself). The state of a vehicle in ``estimated`` (one with a
    state estimator) is that vehicle's filter estimate, whose prediction needs the vehicle's own
    inputs: the agent computes them too, so that vehicle's K rows and errors are pulled in as well.
    """
    owner = np.searchsorted(layout.aoff, np.arange(layout.aoff[-1]), side="right") - 1
    n_of = np.diff(layout.xoff)
    is_integral = np.arange(layout.aoff[-1]) - layout.aoff[owner] >= n_of[owner]
    inputs_of, errors_of, columns = set(), set(), set()
    wanted = {index}
    while wanted:
        rows_u = [j for i in wanted for j in range(layout.uoff[i], layout.uoff[i + 1])]
        columns |= set(np.nonzero(K[rows_u].any(axis=0))[0])
        inputs_of |= wanted
        errors_of |= wanted
        while True:
            columns |= set(np.nonzero(Ce[[j * p + q for j in errors_of for q in range(p)]].any(axis=0))[0])
            integrals = {int(owner[c]) for c in columns if is_integral[c]}
            if integrals <= errors_of:
                break
            errors_of |= integrals
        states = {int(owner[c]) for c in columns if not is_integral[c]} | {index}
        wanted = (states & estimated) - inputs_of
    return states


class ControllerHost(BusNode):
    """The controllers of ``vehicles`` (empty: every vehicle of the experiment armed), in one process."""

    role = Role.AGENT

    def __init__(self, fleet: str, vehicles: list[str], connect: list[str], **node):
        super().__init__(fleet, vehicles, connect, **node)
        self.serve_all = not vehicles
        self.cmd_out: dict[int, Outbox] = {}
        self.cmd_bundles: list[BundleOutbox] = []

    def run_once(self, run: int) -> int:
        try:
            config = fetch_config(self.session, vehicle_key(self.fleet, "*" if self.serve_all else self.vehicles[0],
                                                            "gains"))
            self.setup(config)
        except (ProtocolError, ExperimentError, ValueError, KeyError) as exc:
            self.status(Status.REFUSED, 0, str(exc))
            return 3
        subs = self.subscribe() + [self.watch_supervisor()]
        try:
            gc.collect()  # before ARMED: the first states may come soon after START
            self.status(Status.ARMED)
            ctl = self.next_control({Control.START}, run, timeout=60.0)
            if ctl is None or ctl[0] != Control.START:
                self.status(Status.ABORTED, 0, "no START within 60 s of arming" if ctl is None else "aborted")
                return 4
            self.status(Status.RUNNING)
            gc.disable()  # no collector pauses while ticking
            return self.follow()
        finally:
            gc.enable()
            for sub in subs:
                sub.undeclare()
            self.close_run()

    def follow(self) -> int:
        """Wait while the callbacks control the ticks; the exit code of the run."""
        progress_at, before = time.monotonic(), self.k
        cpu0 = time.process_time()
        # a controller host of several vehicles takes CPU slot 2, a single agent 2 i + 2 (fleet.bus.hosttuning)
        slot = 2 if len(self.served) > 1 else 2 * self.served[0] + 2
        with RealtimeHost(self.host_tuning, enabled=self.mode == "realtime", slot=slot) as host:
            if host.enabled:
                self.info(settings_line(host.states))
            while self.k < self.ticks and not self.run_over.is_set() and not self.stopping.is_set():
                self.finished.wait(0.5)
                self.run_cpu = time.process_time() - cpu0
                if self.k != before:
                    progress_at, before = time.monotonic(), self.k
                elif time.monotonic() - progress_at > STALL_TIMEOUT:  # the bus or the rigs are gone
                    self.report_drops()
                    self.status(Status.ABORTED, self.k, f"no measurements for tick {self.k} within {STALL_TIMEOUT:g} s")
                    return 7
        self.run_cpu = time.process_time() - cpu0
        self.report_drops()
        if self.last < 0 and not self.abort.is_set():  # not one tick controlled: the run must not end as if it had flown under control
            self.status(Status.ERROR, 0, "no measurements arrived during the run: no tick was controlled")
            return 8
        if self.k >= self.ticks or (self.run_over.is_set() and not self.abort.is_set()):
            self.status(Status.DONE, self.k - 1)  # realtime: late ticks may have been skipped
            return 0
        self.status(Status.ABORTED, self.k, self.abort_reason)
        return 6

    def upstream_vehicles(self) -> list[str]:
        """Every vehicle whose state the served gains need (a direct peer reaches their rigs before arming)."""
        return [self.exp.vehicles[j].id for j in sorted(self.needed)]

    def subscribe(self) -> list:
        """Subscribe to the measured states the served vehicles' gains need: the bundle of every
        rig host that flies one of them (:mod:`fleet.bus.bundles`), and the others' own keys (one
        wildcard subscriber when that is every vehicle)."""
        # zenoh-python runs the callbacks on a Python thread of its own, fed by a queue (measured:
        # running them on zenoh's receiving thread, Callback(indirect=False), was slower)
        ids = [v.id for v in self.exp.vehicles]
        hosts = [h for h, vids in self.bundles.items() if any(ids.index(v) in self.needed for v in vids)]
        alone = sorted(self.needed - {ids.index(v) for h in hosts for v in self.bundles[h]})
        keys = [vehicle_key(self.fleet, "*", "state")] if len(alone) == self.exp.N else \
            [vehicle_key(self.fleet, ids[j], "state") for j in alone]
        return [self.session.declare_subscriber(key, zenoh.handlers.Callback(self._on_sample, indirect=True))
                for key in keys] + \
            [self.session.declare_subscriber(host_key(self.fleet, h, "state"),
                                             zenoh.handlers.Callback(self._on_bundle, indirect=True)) for h in hosts]

    def setup(self, config: dict) -> None:
        exp = resolve_experiment(config["experiment"], Path(f"<bus {self.fleet}>/experiment.yaml"))
        ids = [v.id for v in exp.vehicles]
        if self.serve_all:
            self.serve_vehicles(ids)
        foreign = [vid for vid in self.vehicles if vid not in ids]
        if foreign:
            raise ProtocolError(f"experiment {exp.name!r} has no vehicle {', '.join(foreign)} (its fleet: "
                                f"{', '.join(ids)})")
        self.exp, self.mode = exp, config["mode"]
        self.served = [ids.index(vid) for vid in self.vehicles]
        prep = prepare(exp)
        K = np.asarray(config["K"], dtype=float)
        plant = build_plant(exp, prep.models)[0]
        laws = own_controllers(exp, prep.models)[1] if config["strategy"] == OWN else None
        self.ctrl = build_controller(exp, K, prep.aug.Ce, prep.aug.De, plant, prep.models, laws)
        layout = exp.layout
        self.layout, self.p = layout, layout.p
        estimated = frozenset(np.nonzero(self.ctrl.est_on)[0].tolist())
        self.needed = set().union(*(needed_vehicles(layout, K, prep.aug.Ce, i, self.p, estimated)
                                    for i in self.served))
        self.origins = Origins(self.fleet, ids, "state")
        self.bundles = {h: list(vids) for h, vids in config.get("bundles", {}).items()}
        self.bundle_origins = BundleOrigins(self.fleet, ids, self.bundles, "state")
        self.plausible = Plausibility([v.vtype for v in exp.vehicles])
        self.host_tuning = config.get("host_tuning", True)  # fleet.bus.hosttuning.HostSettings, as JSON
        self.Ts = exp.control_period
        self.ticks = exp.run.ticks
        self.R = sampled(exp)
        n_total, m_total = int(layout.xoff[-1]), int(layout.uoff[-1])
        self.Y = np.zeros(n_total)
        self.xi = np.zeros(exp.N * self.p)
        self.u, self.z, self.c = np.empty(m_total), np.empty(exp.N * self.p), np.empty(exp.N * self.p)
        self.sat = np.zeros(exp.N, dtype=np.bool_)
        self.work = control_workspace(self.ctrl)
        self.kernels = plant_kernels()
        self.xi_before = np.empty_like(self.xi)
        self.k, self.last = 0, -1  # next tick to control, last tick controlled
        self.pending: dict[int, dict[int, np.ndarray]] = {}  # tick -> vehicle -> measured state
        self.lock = threading.Lock()
        self.finished = threading.Event()  # every tick controlled
        self._warm_up()
        # one command bundle per rig host that bundles (fleet.bus.bundles), one command publisher on
        # its own key per other served vehicle; realtime: drop, never stall
        block = self.mode == "lockstep"
        self.cmd_bundles = []
        for host, vids in self.bundles.items():
            mine = {ids.index(v): v for v in vids if ids.index(v) in self.served}
            if mine:
                self.cmd_bundles.append(BundleOutbox(self.session, host_key(self.fleet, host, "cmd"), Kind.CMD, mine,
                                                     block=block))
        bundled = {i for out in self.cmd_bundles for i in out.hash}
        self.cmd_out = {i: Outbox(self.session, vehicle_key(self.fleet, ids[i], "cmd"), Kind.CMD, i, ids[i],
                                  block=block) for i in self.served if i not in bundled}

    def close_run(self) -> None:
        """Undeclare the command publishers of the run."""
        for out in [*self.cmd_out.values(), *self.cmd_bundles]:
            out.close()
        self.cmd_out, self.cmd_bundles = {}, []

    def _warm_up(self) -> None:
        """Load the compiled controller before the first tick is due (on copies of the state)."""
        law_state = self.ctrl.law_state.copy()  # the laws' and filters' own states must not move
        estimate = self.ctrl.est_x.copy()
        self.kernels.control_tick(self.ctrl, self.Y.copy(), self.R[0], self.xi.copy(), self.Ts, self.u, self.z, self.c,
                                  self.sat.copy(), self.work, self.xi_before)
        self.ctrl.law_state[:] = law_state
        self.ctrl.est_x[:] = estimate

    def _on_sample(self, sample: zenoh.Sample) -> None:
        """One vehicle's state, on its own key."""
        msg = self.drops.decode(sample.payload.to_bytes())
        if msg is not None and self._accepted(msg, self.origins.check(str(sample.key_expr), msg)):
            self._take([msg])

    def _on_bundle(self, sample: zenoh.Sample) -> None:
        """A rig host's bundle of states: each one checked on its own, then taken at once."""
        key = str(sample.key_expr)
        taken = []
        for m in self.drops.decode_bundle(sample.payload.to_bytes(), self.exp.N):
            origin = self.bundle_origins.check(key, m)  # only the vehicles that host flies
            if origin is None and m.vehicle not in self.needed:
                continue  # a vehicle of that host another controller serves: not ours to count
            if self._accepted(m, origin):
                taken.append(m)
        if taken:
            self._take(taken)

    def _accepted(self, msg, origin: tuple[str, str] | None) -> bool:
        """Whether a decoded state may be used: ``origin`` is what the key (ACL-guarded) and the
        header say of its vehicle; else the reason is counted."""
        bad = ("kind", f"unexpected {msg.kind.name}") if msg.kind != Kind.STATE else origin
        if not bad and msg.vehicle not in self.needed:
            bad = ("kind", f"state of vehicle {msg.vehicle}, which this controller host does not need")
        bad = bad or self.plausible.check(msg.vehicle, msg.payload)  # never act on what no sensor can measure
        if bad:
            self.drops.drop(*bad)
        return not bad

    def _take(self, msgs: list) -> None:
        """File accepted states under their tick; control every tick whose states are all in."""
        with self.lock:
            newest = -1
            for msg in msgs:
                if msg.tick < self.k or msg.tick >= self.ticks:
                    self.drops.drop("stale", f"tick {msg.tick} while at {self.k}")
                    continue
                got = self.pending.setdefault(msg.tick, {})
                got[msg.vehicle] = msg.payload
                if len(got) == len(self.needed):
                    newest = max(newest, msg.tick)
            if newest < 0:
                return
            if self.mode == "realtime":  # the newest complete tick wins; ticks whose samples were late are skipped
                self.k = newest
            while len(self.pending.get(self.k, ())) == len(self.needed):
                self._control(self.pending.pop(self.k))
                self.k += 1
            for stale in [t for t in self.pending if t < self.k]:
                del self.pending[stale]
            if self.k >= self.ticks:
                self.finished.set()

    def _control(self, states: dict[int, np.ndarray]) -> None:
        """One ``control_step`` for the whole fleet controller, one command per served vehicle."""
        L = self.layout
        for j, values in states.items():
            self.Y[L.xoff[j] : L.xoff[j + 1]] = values
        # the integrators and adaptive laws advance by the time since the last tick controlled:
        # one period, or more after realtime ticks skipped because their samples came late (a state
        # estimator predicts one period per tick controlled: after skipped ticks its measurement
        # update pulls the estimate back); one dt for every vehicle served
        dt = self.Ts * (self.k - self.last if self.last >= 0 else 1)
        self.last = self.k
        # the simulator's own tick step (fleet.sim.tick): control_step with the integral states before the update
        self.kernels.control_tick(self.ctrl, self.Y, self.R[self.k], self.xi, dt, self.u, self.z, self.c, self.sat,
                                  self.work, self.xi_before)
        t_sim = self.k * self.Ts
        for out in self.cmd_bundles:
            out.send({i: self._command(i) for i in out.hash}, tick=self.k, t_sim=t_sim)
        for i, out in self.cmd_out.items():
            out.send(self._command(i), tick=self.k, t_sim=t_sim)

    def _command(self, i: int) -> np.ndarray:
        """Vehicle i's command payload of the tick just controlled: ``[u (m), c (p), xi before the update (p)]``."""
        L, p = self.layout, self.p
        return np.concatenate([self.u[L.uoff[i] : L.uoff[i + 1]], self.c[i * p : (i + 1) * p],
                               self.xi_before[i * p : (i + 1) * p]])
