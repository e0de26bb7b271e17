"""The simulated rig driver: vehicle ``index`` of an experiment's truth plant, integrated with the
very kernels the in-process simulator uses (:mod:`fleet.sim.kernels`), so a lockstep bus run
reproduces the simulation exactly."""

from __future__ import annotations

import numpy as np

from ...experiment import Experiment
from ...sim.build import build_sensing
from ...sim.dispatch import plant_kernels
from ...sim.tick import NoiseStream
from ..simgroup import SimGroup, sub_fleet
from .base import Capabilities, Driver, DriverContext


class SimDriver(Driver):
    """Vehicle ``index`` of an experiment's truth plant, integrated alone or in its rig host's
    :class:`fleet.bus.simgroup.SimGroup` (``group``: all of a host's simulated vehicles in one
    compiled call per advance).

    Composed of the tick's pieces that the in-process simulator runs (:mod:`fleet.sim.tick`):
    ``read_sensors`` is the sense step (the vehicle's own noise stream ``default_rng([seed, index])``,
    quantisation, differenced rates, the delay ring), ``step`` actuates and integrates
    (``plant_advance``, through the group) and shifts the sensor, so a lockstep bus run reproduces
    the simulation exactly. Inside the group's ``together`` block, ``truth`` is the state before
    the period: the advance comes at the end of the block.
    """

    capabilities = Capabilities(hardware=False, truth_plant=True)

    def __init__(self, exp: Experiment, index: int, linear_model, group: SimGroup | None = None):
        self.exp, self.index = exp, index
        self.x0_design = linear_model.x0.copy()  # the simulator's divergence check is relative to it
        self.group = SimGroup(exp, [index], [linear_model]) if group is None else group
        self.sensing = build_sensing(sub_fleet(exp, [index]))
        self.n = exp.vehicles[index].vtype.n
        kernels = plant_kernels()
        self.sense, self.shift = kernels.sense, kernels.sensor_shift
        self.x, self.ua, self.u = self.group.views(index)  # true state, actuator states, input: views
        self.x_trim, self.u0 = self.group.trims(index)
        self.trim = (self.x0_design, self.u0)

    @classmethod
    def build(cls, ctx: DriverContext) -> "SimDriver":
        return cls(ctx.exp, ctx.index, ctx.model, ctx.group)

    def initial_input(self) -> np.ndarray:
        return self.u0.copy()

    def open(self) -> None:
        self.x[:] = self.x_trim + self.exp.vehicles[self.index].initial
        self.ua[:] = self.u0
        self.u[:] = self.u0
        self.sensor = self.sensing.sensor(self.x, self.exp.control_period)
        self.noise = NoiseStream(self.exp.plant_seed, self.index, self.sensing.sigma)
        self.noise_row = self.noise.next_row()  # this tick's noise (the stream runs on past the run: a descent)

    def read_sensors(self) -> np.ndarray:
        with self.group.lock:
            return self.sense(self.sensor, self.x, self.noise_row).copy()

    def write_actuators(self, u: np.ndarray) -> None:
        with self.group.lock:
            self.u[:] = u

    def step(self) -> None:
        self.group.step(self.index)
        self.shift(self.sensor)
        self.noise_row = self.noise.next_row()

    def truth(self) -> np.ndarray:
        with self.group.lock:
            return self.x.copy()

    @property
    def ybuf(self) -> np.ndarray:
        """The sensor's delay ring, (delay + 1, n) measurements (a test may set it to start elsewhere)."""
        return self.sensor.ybuf

    def warm_up(self) -> None:
        self.group.warm_up()
        self.sense(self.sensing.sensor(self.x.copy(), self.exp.control_period), self.x.copy(), self.noise_row)
