"""The simulated plants of one rig process, integrated together: one compiled call per advance.

A rig host flies several simulated vehicles. Their truth plants are one plant of the
sub-fleet (:func:`fleet.sim.build.build_plant_arrays` of those vehicles, state
``S = [x_1 .. x_n, actuator states]``), advanced by the simulator's own ``plant_advance`` over
the whole of ``S``. Each vehicle's :class:`fleet.bus.drivers.SimDriver` marks itself *due* with
``step``; the group advances every due vehicle at once, at that moment or, inside
:meth:`SimGroup.together`, at the end of the block (the rig host wraps the application of one
command bundle, and the held inputs of a tick's close, in it). The vehicles' dynamics do not
couple, so RK4 over the concatenated state gives every vehicle bit for bit what it would get
alone: a vehicle that is not due keeps its state (it is put back after the call).

Thread-safe: :attr:`SimGroup.lock` (re-entrant) guards the state; ``together`` holds it for its
whole block, and each driver takes it to read or write its part (a vehicle that descends on the
rig's main thread while a command bundle is applied on the callback thread).
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
import numpy as np

from ..experiment import Experiment
from ..sim.build import build_plant_arrays, sub_fleet
from ..sim.dispatch import plant_kernels
from ..sim.kernels import plant_workspace


class SimGroup:
    """Vehicles ``indices`` of experiment ``exp`` (their linear models ``models``: trims and the
    linear plant option), integrated as one plant."""

    def __init__(self, exp: Experiment, indices: list[int], models: list):
        sub = sub_fleet(exp, indices)
        self.plant = build_plant_arrays(sub, models)
        layout = sub.layout
        self.xoff, self.uoff = layout.xoff, layout.uoff
        self.n_total = n = int(layout.xoff[-1])
        self.S = np.concatenate([self.plant.x0, self.plant.u0])  # [x; actuator states], set by each driver's open
        self.u = self.plant.u0.copy()  # the inputs commanded, flat
        self.work = plant_workspace(self.S, self.plant.u0)
        self.slot = {index: j for j, index in enumerate(indices)}
        self.due = np.zeros(len(indices), dtype=np.bool_)
        self.own = [np.r_[self.xoff[j] : self.xoff[j + 1], n + self.uoff[j] : n + self.uoff[j + 1]]
                    for j in range(len(indices))]  # each vehicle's entries of S
        self.h, self.substeps = exp.run.integration_step, exp.run.substeps
        self.advance = plant_kernels().plant_advance
        self.calls = 0  # plant_advance calls so far (benchmarks, tests)
        self.lock = threading.RLock()
        self._held = 0

    def views(self, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vehicle ``index``'s true state x (n,), actuator states (m,) and commanded input (m,): views into the group."""
        j = self.slot[index]
        x = self.S[self.xoff[j] : self.xoff[j + 1]]
        ua = self.S[self.n_total + self.uoff[j] : self.n_total + self.uoff[j + 1]]
        return x, ua, self.u[self.uoff[j] : self.uoff[j + 1]]

    def trims(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """The truth plant's trim state and input of vehicle ``index``."""
        j = self.slot[index]
        return (self.plant.x0[self.xoff[j] : self.xoff[j + 1]].copy(),
                self.plant.u0[self.uoff[j] : self.uoff[j + 1]].copy())

    def step(self, index: int) -> None:
        """Vehicle ``index`` is due one control period: advanced now, or at the end of :meth:`together`
        (where it may come due once: its driver has already moved its sensor on by one period)."""
        with self.lock:
            j = self.slot[index]
            if self.due[j]:
                raise RuntimeError(f"vehicle {index} stepped twice before its plant advanced")
            self.due[j] = True
            if not self._held:
                self.flush()

    @contextmanager
    def together(self) -> Iterator[None]:
        """Every vehicle that comes due inside the block advances in one call when it ends."""
        with self.lock:
            self._held += 1
            try:
                yield
            finally:
                self._held -= 1
                if not self._held:
                    self.flush()

    def flush(self) -> None:
        """(lock held) Advance every due vehicle one control period (one ``plant_advance`` call)."""
        due = self.due
        if not due.any():
            return
        if due.all():
            self.advance(self.plant, self.S, self.u, self.h, self.substeps, self.work)
        else:
            keep = np.concatenate([self.own[j] for j in np.flatnonzero(~due)])
            held = self.S[keep]
            self.advance(self.plant, self.S, self.u, self.h, self.substeps, self.work)
            self.S[keep] = held
        due[:] = False
        self.calls += 1

    def warm_up(self) -> None:
        """Load the compiled plant before the first tick is due (on a copy of the state)."""
        self.advance(self.plant, self.S.copy(), self.u.copy(), self.h, 1, self.work)
