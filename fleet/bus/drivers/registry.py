"""The rig-driver registry: every driver a rig can fly with (``fleet rig --driver NAME``), by name.

Lazy like the registries of :mod:`vehicles.plugins` (vehicle types, laws, backends), whose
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

import importlib
from typing import TYPE_CHECKING

from vehicles.plugins import load_environment_plugins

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

_targets: dict[str, str] = {}  # name -> "module:Class", in registry order
_classes: dict[str, type["Driver"]] = {}
_loaded = False


def register(name: str, cls: type["Driver"]) -> type["Driver"]:
    """Add driver class ``cls`` under ``name`` (an identifier); returns it. A second, different class
    under a taken name is refused."""
    _check(name, cls)
    known = _classes.get(name)
    if known is not None and known is not cls:
        raise DriverError(f"driver {name!r} is already registered by {known.__module__}.{known.__qualname__}")
    _targets.setdefault(name, f"{cls.__module__}:{cls.__qualname__}")
    cls.name = name
    _classes[name] = cls
    return cls


def driver_names() -> tuple[str, ...]:
    """Names of every known driver, in registry order (imports no driver module)."""
    _load()
    return tuple(_targets)


def get_driver(name: str) -> type["Driver"]:
    """The driver class called ``name``; an unknown name is a :class:`DriverError` listing the known ones."""
    _load()
    if name in _classes:
        return _classes[name]
    target = _targets.get(name)
    if target is None:
        raise DriverError(f"unknown driver {name!r}; known: {', '.join(_targets)}")
    module, _, attr = target.partition(":")
    try:
        cls = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as exc:
        raise DriverError(f"driver {name!r}: cannot load {target} ({exc})") from None
    return register(name, cls)


def _check(name: str, cls) -> None:
    from .base import Driver

    if not (isinstance(cls, type) and issubclass(cls, Driver)):
        raise DriverError(f"driver {name!r} must be a Driver subclass, got {cls!r}")
    if not isinstance(name, str) or not name.isidentifier():
        raise DriverError(f"driver name must be an identifier, got {name!r}")


def _load() -> None:
    """Built-ins, entry points and the ``HELILAB_PLUGINS`` modules, once per process."""
    global _loaded
    if _loaded:
        return
    _loaded = True  # also while plugin modules import: their register() calls land here
    for name, target in BUILTIN.items():
        _targets.setdefault(name, target)
    from importlib.metadata import entry_points

    for ep in sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
        _targets.setdefault(ep.name, ep.value.replace(" ", ""))
    load_environment_plugins()
