"""The rig-driver interface: one vehicle's sensors and actuators, simulated or real (Ledin et al.: one
controller, swappable I/O), and what a driver declares about itself (:class:`Capabilities`).

A rig process calls, per control tick: ``read_sensors`` -> (publish, wait for the command) ->
``write_actuators`` -> ``step``. Drivers are found by name in :mod:`fleet.bus.drivers.registry`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from ...config.errors import UserError

if TYPE_CHECKING:  # pragma: no cover
    from ...experiment import Experiment
    from ..simgroup import SimGroup


class DriverError(UserError, RuntimeError):
    """A driver that cannot open or run; the text names the driver and the cause."""


@dataclass(frozen=True)
class Capabilities:
    """What a driver is, as the rig process needs to know it.

    * ``hardware``: it drives real actuators: lockstep is refused unless ``lockstep``, its descent runs
      on the wall clock, its counters are zeroed at rest when armed (:meth:`Driver.zero_at_rest`);
    * ``board_paced``: its reads block on the board's own sample clock, which then paces the rig's
      tick (:meth:`Driver.next_sample`);
    * ``lockstep``: it may fly lockstep runs (a simulation waits for each command; a board's watchdog
      would not);
    * ``truth_plant``: it integrates the experiment's truth plant in the rig host's
      :class:`fleet.bus.simgroup.SimGroup` (one compiled call for all such vehicles);
    * ``needs_rig_config``: it cannot open without a rig configuration file (``--rig-config``).
    """

    hardware: bool
    board_paced: bool = False
    lockstep: bool = True
    truth_plant: bool = False
    needs_rig_config: bool = False


@dataclass(frozen=True)
class DriverContext:
    """What a rig hands a driver class to build the driver of vehicle ``index`` of ``exp``: the
    vehicle's linearisation at its design trim (``model``: ``x0``, ``u0`` of the deviation variables),
    its rig configuration file and the host's simulated truth plant (for ``truth_plant`` drivers)."""

    exp: "Experiment"
    index: int
    model: object
    rig_config: str | None = None
    group: "SimGroup | None" = None

    @property
    def vtype(self):
        return self.exp.vehicles[self.index].vtype


class Driver(ABC):
    """Sensors and actuators of one vehicle, in the vehicle model's SI units (absolute values).

    Subclasses set :attr:`capabilities` and implement :meth:`build`, :meth:`open`, :meth:`read_sensors`
    and :meth:`write_actuators`; the rest has defaults.
    """

    name: str = "driver"  # set by the registry to the name it was registered under
    capabilities: ClassVar[Capabilities] = Capabilities(hardware=True, lockstep=False)
    #: whether the angles read are absolute (False: incremental encoders, zeroed at rest; an at-rest
    #: check can then only check that nothing moves)
    absolute_angles: bool = True
    #: trim (x0, u0) of the rig's deviation variables (the design trim; set by :meth:`build`)
    trim: tuple[np.ndarray, np.ndarray]

    @classmethod
    @abstractmethod
    def build(cls, ctx: DriverContext) -> "Driver":
        """The driver of ``ctx``'s vehicle (not yet opened)."""

    @classmethod
    def check_config(cls, rig_config: str | None, vtype) -> None:
        """Before the rig joins the bus: refuse (:class:`DriverError`) a configuration this driver cannot
        fly ``vtype`` with, or a missing SDK."""
        if cls.capabilities.needs_rig_config and rig_config is None:
            raise DriverError(f"--driver {cls.name} needs --rig-config FILE (its channels and gains)")

    @property
    def simulated(self) -> bool:
        """A simulated plant must be read every tick (its delay line and noise advance)."""
        return not self.capabilities.hardware

    def channel_counts(self) -> dict[str, int]:
        """The driver's channels by kind (from its configuration), e.g. ``{"encoders": 3, "analog": 2}``."""
        return {}

    @abstractmethod
    def open(self) -> None:
        """Acquire the hardware (or build the simulated plant)."""

    @abstractmethod
    def read_sensors(self) -> np.ndarray:
        """Measured state y of the vehicle (shape (n,), SI units, absolute)."""

    @abstractmethod
    def write_actuators(self, u: np.ndarray) -> None:
        """Apply input u (shape (m,), the vehicle's input units) until the next write."""

    def initial_input(self) -> np.ndarray:
        """The input held before the first command: motors off (a simulated plant: its trim input)."""
        return np.zeros(len(self.trim[1]))

    def next_sample(self) -> int:
        """(board-paced drivers) Block until the board's next sample, take every sample due and keep
        the newest for :meth:`read_sensors`; its index (0 = the first sample of the run)."""
        raise NotImplementedError(f"driver {self.name!r} is not board-paced")

    @property
    def sample_index(self) -> int:
        """Index of the board sample the last reading came from; -1 for a driver without a board clock."""
        return -1

    def zero_at_rest(self, x_rest: np.ndarray) -> None:
        """The vehicle rests at absolute state ``x_rest`` (SI): hardware drivers set their counters so
        that the next reading's angles equal ``x_rest``'s; simulated drivers do nothing."""

    def step(self) -> None:
        """Let one control period pass: simulated drivers integrate; hardware needs nothing."""

    def warm_up(self) -> None:
        """Do any one-off work (loading compiled kernels) before the first tick is due."""

    def truth(self) -> np.ndarray:
        """True state when known (simulation); otherwise the last measurement (no new read)."""
        return self.read_sensors()

    def resync(self) -> None:
        """The next read follows a gap of several periods (the host stalled the rig)."""

    def enable(self) -> None:
        """Energise the actuators."""

    def disable(self) -> None:
        """De-energise the actuators."""

    def safe_state(self) -> None:
        """Put the vehicle in its safe state (default: zero actuator output)."""
        self.disable()

    def close(self) -> None:
        """Release the hardware."""
