"""The rig-driver registry: every driver a rig can fly with (``fleet rig --driver NAME``), by name.

One :class:`vehicles.plugins.Registry`, like the vehicle types, laws and backends, whose
``HELILAB_PLUGINS`` modules it shares: names are known before any driver module is imported (``fleet
rig --help`` imports no SDK), and a driver's class is imported the first time :func:`get_driver` asks
for it, so import order never matters. A target is ``"module:Class"``. Where drivers come from, in order:

1. the built-in drivers (:data:`BUILTIN`);
2. other packages' drivers: entry points of the group ``helilab.drivers``, ``name = "module:Class"``
   (a lab's own board: ``[project.entry-points."helilab.drivers"] arduino = "mylab.rig:ArduinoDriver"``);
3. the modules listed in ``HELILAB_PLUGINS=mod1,mod2``, imported on the first use of any registry
   (they call :func:`register`; rig processes started with the same environment know the same drivers);
4. any later :func:`register` call.

This is the one module that names drivers.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from vehicles.plugins import Registry

from .base import DriverError

if TYPE_CHECKING:  # pragma: no cover
    from .base import Driver

#: built-in drivers: name -> "module:Class"
BUILTIN: dict[str, str] = {
    "sim": "fleet.bus.drivers.sim:SimDriver",
    "quanser": "fleet.bus.drivers.quanser:QuanserDriver",
}
#: the driver of a rig given none, and of the rigs ``fleet run`` starts itself: the experiment's truth plant
SIMULATION = "sim"
ENTRY_POINT_GROUP = "helilab.drivers"

DRIVERS: Registry[type["Driver"]] = Registry("driver", ENTRY_POINT_GROUP, BUILTIN, error=DriverError)


def register(name: str, cls: type["Driver"]) -> type["Driver"]:
    """Add driver class ``cls`` under ``name`` (an identifier); returns it. A second, different class
    under a taken name is refused."""
    _check(name, cls)
    known = DRIVERS.registered(name)
    if known is not None and known is not cls:
        raise DriverError(f"driver {name!r} is already registered by {known.__module__}.{known.__qualname__}")
    cls.name = name
    return DRIVERS.register(name, cls, cls.__module__)


def driver_names() -> tuple[str, ...]:
    """Names of every known driver, in registry order (imports no driver module)."""
    return DRIVERS.names()


def get_driver(name: str) -> type["Driver"]:
    """The driver class called ``name``; an unknown name is a :class:`DriverError` listing the known ones."""
    known = DRIVERS.registered(name)
    if known is not None:
        return known
    try:
        cls = DRIVERS.get(name)
    except ImportError as exc:
        raise DriverError(f"driver {name!r}: cannot load {BUILTIN.get(name, 'its module')} ({exc})") from None
    return register(name, cls)


def _check(name: str, cls) -> None:
    from .base import Driver

    if not (isinstance(cls, type) and issubclass(cls, Driver)):
        raise DriverError(f"driver {name!r} must be a Driver subclass, got {cls!r}")
    if not isinstance(name, str) or not name.isidentifier():
        raise DriverError(f"driver name must be an identifier, got {name!r}")
