"""Where a strategy flies: the one interface every backend offers :func:`fleet.pipeline.run_strategy`,
and the registry of backends ``fleet run`` and ``fleet compare`` choose from by name.

* ``sim`` (:class:`SimBackend`, here): the in-process fixed-step simulation (:mod:`fleet.sim`);
* ``bus`` (:class:`fleet.bus.backend.BusBackend`): rigs and controllers as processes on a Zenoh bus.

Another package adds a backend with an entry point of the group ``helilab.backends``
(``name = "module"``, the module calls :func:`register` with a :class:`BackendKind`) or through
``HELILAB_PLUGINS`` (:mod:`vehicles.plugins`). The core of ``fleet`` knows only this interface and the
backends' names; the bus sits on top of it and is imported only when a run flies on it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Protocol

from vehicles.plugins import Registry

from .config.errors import ConfigError

if TYPE_CHECKING:
    import numpy as np

    from .experiment import Experiment
    from .pipeline import Prepared
    from .runlog import RunLog
    from .sim.build import ControlLaws


class Backend(Protocol):
    """Flies one strategy of an experiment and returns what it recorded (also when it aborted)."""

    name: str

    def fly(self, exp: "Experiment", strategy: str, K: np.ndarray, laws: "ControlLaws | None",
            prep: "Prepared", progress: bool) -> "RunLog":
        """Run with gain K (u = u0 - K x_aug, deviations from the design trim) and the vehicles' own laws."""


@dataclass(frozen=True)
class BackendKind:
    """A registered backend: how a command opens it and which of its exceptions end a run without a bug.

    ``open(exp, options, out)`` returns the :class:`Backend` that flies into the folder ``out``;
    ``options`` is the command line's namespace (``fleet run``'s overrides such as ``mode``; a command
    without them lacks the attribute, read it with ``getattr(options, name, None)``). It is called
    before the design, so it is the place to refuse a bad ``backend`` section; it creates nothing
    (``out`` may not exist yet: the backend makes it when it flies). ``failures``: exceptions
    of :meth:`Backend.fly` that mean the run could not start or finish (one line, exit 1);
    ``interruptions``: SIGINT or SIGTERM before the run started (exit 130).
    """

    name: str
    open: Callable[["Experiment", Any, Path], Backend]
    failures: tuple[type[BaseException], ...] = ()
    interruptions: tuple[type[BaseException], ...] = ()


#: built-in backends: name -> module that registers it
BUILTIN = {"sim": "fleet.backend", "bus": "fleet.bus.backend"}
#: entry-point group through which other packages add backends
ENTRY_POINT_GROUP = "helilab.backends"

BACKENDS: Registry[BackendKind] = Registry("backend", ENTRY_POINT_GROUP, BUILTIN, error=ConfigError)


def register(kind: BackendKind) -> BackendKind:
    """Add (or replace) a backend; returns it."""
    return BACKENDS.register(kind.name, kind, getattr(kind.open, "__module__", None))


def get_backend(name: str) -> BackendKind:
    """The backend called ``name``; an unknown name raises :class:`ConfigError` naming the known ones."""
    return BACKENDS.get(name)


def backend_names() -> tuple[str, ...]:
    """Names of every known backend (imports none of their modules)."""
    return BACKENDS.names()


class SimBackend:
    """The in-process simulation: truth plant and controller kernels in compiled chunks."""

    name = "sim"

    def fly(self, exp, strategy, K, laws, prep, progress) -> "RunLog":
        from .sim.runner import SimulationDiverged, simulate

        try:
            return simulate(exp, K, prep.aug.Ce, prep.aug.De, prep.models, progress=progress, laws=laws,
                            label=f"{exp.name} {strategy}")
        except SimulationDiverged as exc:
            return exc.log


register(BackendKind("sim", lambda exp, options, out: SimBackend()))
