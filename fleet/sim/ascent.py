"""The take-off from rest in the in-process simulator (``initial: rest``), before the experiment's tick 0.

Every vehicle that starts at rest flies :class:`fleet.ramp.Ascent` (the rig's own take-off: the local
LQ regulator ramps the first output from the resting value to trim, checked against the safety
envelope) on the truth plant, sensed as in the run (noise, quantisation, delay). The experiment's
controller does not run meanwhile, so its integrators stay at zero until the clock starts; a vehicle
that is airborne waits, its plant frozen, until the last one is (as a lockstep rig waits for START),
and tick 0 follows. The pieces are those of a simulated rig (:class:`fleet.bus.drivers.SimDriver`):
each vehicle's own sensor and noise stream, one ``plant_advance`` per period for the vehicles still
climbing, the others put back; so a lockstep bus run takes off exactly like the simulation.
"""

from __future__ import annotations

import numpy as np

from ..config.safety import SafetyConfig
from ..experiment import Experiment
from ..ramp import Ascent, Envelope, Regulator
from ..runlog import AscentLog
from .build import build_sensing, sub_fleet
from .dispatch import plant_kernels
from .kernels import Plant, plant_workspace
from .tick import FleetNoise, NoiseStream


class AscentFailed(RuntimeError):
    """A take-off that left the envelope or did not get airborne; ``log`` holds what it flew."""

    def __init__(self, message: str, log: AscentLog):
        super().__init__(message)
        self.log = log


class _Vehicle:
    """One vehicle of the fleet plant ``S`` with the driver interface the ramp regulator flies."""

    def __init__(self, exp: Experiment, i: int, S: np.ndarray, u: np.ndarray, plant: Plant):
        a, b = int(plant.xoff[i]), int(plant.xoff[i + 1])
        c, d = int(plant.uoff[i]), int(plant.uoff[i + 1])
        n_total = int(plant.xoff[-1])
        self.x, self.u = S[a:b], u[c:d]
        self.own = np.r_[a:b, n_total + c : n_total + d]  # its entries of S
        sensing = build_sensing(sub_fleet(exp, [i]))
        self.sensor = sensing.sensor(self.x, exp.control_period)
        self.noise = NoiseStream(exp.plant_seed, i, sensing.sigma)
        self.noise_row = self.noise.next_row()
        kernels = plant_kernels()
        self.sense, self.shift = kernels.sense, kernels.sensor_shift
        self.due = False

    def read_sensors(self) -> np.ndarray:
        return self.sense(self.sensor, self.x, self.noise_row).copy()

    def write_actuators(self, u: np.ndarray) -> None:
        self.u[:] = u

    def step(self) -> None:
        self.due = True  # the plant advances at the end of the period (fly_ascents)
        self.shift(self.sensor)
        self.noise_row = self.noise.next_row()

    def truth(self) -> np.ndarray:
        return self.x.copy()


def fly_ascents(exp: Experiment, models: list, plant: Plant, S: np.ndarray, sensor, noise: FleetNoise) -> AscentLog:
    """Fly the take-off of every vehicle ``at_rest`` (``S``: the fleet plant state, at rest, advanced in
    place); the fleet ``sensor`` and ``noise`` then continue from where each vehicle's take-off left
    its own. Raises :class:`AscentFailed`."""
    Ts = exp.control_period
    u = plant.u0.copy()
    fleet = [_Vehicle(exp, i, S, u, plant) for i in range(exp.N)]
    flights = {}
    for i, v in enumerate(exp.vehicles):
        if v.at_rest:
            cfg = SafetyConfig.resolve(v.vtype, exp.backend.safety, f"{exp.path}: backend.safety")
            reg = Regulator(cfg, v.vtype, models[i], Ts)
            flights[i] = Ascent(reg, fleet[i], Envelope(cfg, v.vtype).check, record=True)
    advance, work = plant_kernels().plant_advance, plant_workspace(S, u)
    climbing = list(flights)
    while climbing:
        for i in climbing:
            flights[i].step()
        due = [veh for veh in fleet if veh.due]
        if due:
            keep = np.concatenate([veh.own for veh in fleet if not veh.due] or [np.zeros(0, dtype=np.int64)])
            held = S[keep]
            advance(plant, S, u, exp.run.integration_step, exp.run.substeps, work)
            S[keep] = held
            for veh in due:
                veh.due = False
        climbing = [i for i in climbing if not (flights[i].airborne or flights[i].failure)]
    log = _ascent_log(exp, plant, flights, Ts)
    failed = [(exp.vehicles[i].id, f.failure) for i, f in flights.items() if f.failure]
    if failed:
        raise AscentFailed("; ".join(f"{vid}: {why}" for vid, why in failed), log)
    _hand_over(exp, fleet, sensor, noise, plant)
    return log


def _hand_over(exp: Experiment, fleet: list[_Vehicle], sensor, noise: FleetNoise, plant: Plant) -> None:
    """The fleet's sensor ring and noise streams continue each vehicle's: its ring rotated so that its
    head is the fleet's (row 0), the noise row it holds read again at tick 0."""
    depth = sensor.ybuf.shape[0]
    for i, veh in enumerate(fleet):
        a, b = int(plant.xoff[i]), int(plant.xoff[i + 1])
        head = int(veh.sensor.head[0])
        for d in range(depth):
            sensor.ybuf[d, a:b] = veh.sensor.ybuf[(head + d) % depth]
        sensor.last[a:b] = veh.sensor.last
        veh.noise.unread()
        noise.streams[i] = veh.noise
    sensor.head[0] = 0


def _ascent_log(exp: Experiment, plant: Plant, flights: dict, Ts: float) -> AscentLog:
    layout = exp.layout
    p = layout.p
    steps = max((len(f.rows) for f in flights.values()), default=0)
    nmax = max(v.vtype.n for v in exp.vehicles)
    mmax = max(v.vtype.m for v in exp.vehicles)
    x = np.full((steps, exp.N, nmax), np.nan)
    u = np.full((steps, exp.N, mmax), np.nan)
    z = np.full((steps, exp.N, p), np.nan)
    seconds = np.zeros(exp.N)
    for i, f in flights.items():
        vt = exp.vehicles[i].vtype
        rows = len(f.rows)
        if rows:
            x[steps - rows :, i, : vt.n] = np.array([row[0] for row in f.rows])
            u[steps - rows :, i, : vt.m] = np.array([row[1] for row in f.rows])
            x0 = plant.x0[int(layout.xoff[i]) : int(layout.xoff[i + 1])]
            z[steps - rows :, i] = x[steps - rows :, i, list(vt.output_states)] - x0[list(vt.output_states)]
        seconds[i] = rows * Ts
    return AscentLog(t=(np.arange(steps) - steps) * Ts, z=z, x=x, u=u, seconds=seconds)
