"""The vehicle-type registry: every vehicle type helilab knows, by name, in one place.

A vehicle type registers itself once, in its own module, with :func:`register` (see
``vehicles/tandem3dof.py`` and the README's "Adding a vehicle type"). The registry knows a
type's name before importing its module, so listing names (``fleet --help``) imports neither
numpy nor numba; a type's module is imported the first time :func:`get_type` asks for it.

Where the types come from, in this order (the order is also that of the simulator's dynamics
codes, :func:`fleet.sim.dispatch.kernel_codes`):

1. the built-in types (:data:`BUILTIN`);
2. other packages' types: entry points of the group ``helilab.vehicles``, sorted by name,
   ``name = "module"`` (the module registers the type called ``name`` when imported);
3. the modules listed in the environment variable ``HELILAB_PLUGINS=mod1,mod2``, imported on
   the first use of the registry (so that subprocesses started with the same environment, such
   as bus rigs and agents, know the same types);
4. any later :func:`register` call.

This module imports nothing of the project except :mod:`vehicles.errors`.
"""

from __future__ import annotations

import importlib
import os
from typing import TYPE_CHECKING

from .errors import ModelError

if TYPE_CHECKING:  # pragma: no cover
    from .base import VehicleType

#: built-in vehicle types: name -> module that registers it
BUILTIN: dict[str, str] = {
    "tandem3dof": "vehicles.tandem3dof",
    "vstand_yaw": "vehicles.vstand_yaw",
    "vstand_rotor": "vehicles.vstand_rotor",
}
#: entry-point group through which other packages add vehicle types
ENTRY_POINT_GROUP = "helilab.vehicles"
#: environment variable listing plugin modules (comma-separated) imported on first use
PLUGIN_ENV = "HELILAB_PLUGINS"

_modules: dict[str, str] = {}  # name -> module that registers the type (registry order)
_types: dict[str, "VehicleType"] = {}
_plugins_loaded = False


def register(vtype: "VehicleType") -> "VehicleType":
    """Add a vehicle type (an instance of a :class:`vehicles.base.VehicleType` subclass); returns it.

    The class must live in an importable module (not ``__main__``, not inside a function): its
    compiled kernels are cached on disk and other processes import it by name. Registering a
    second, different type under a taken name is refused.
    """
    from .base import VehicleType

    if not isinstance(vtype, VehicleType):
        raise ModelError(f"register() needs a VehicleType instance, got {type(vtype).__name__}")
    cls = type(vtype)
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name.isidentifier():
        raise ModelError(f"vehicle type {cls.__qualname__}: name must be an identifier, got {name!r}")
    if cls.__module__ == "__main__" or "<locals>" in cls.__qualname__:
        raise ModelError(f"vehicle type {name!r}: define {cls.__qualname__} at the top level of an importable "
                         "module (its kernels are cached on disk and rigs and agents import it by name)")
    for kernel in ("rhs", "jac"):
        if not hasattr(getattr(cls, kernel, None), "py_func"):
            raise ModelError(f"vehicle type {name!r}: {kernel} must be a numba.njit function (see vehicles.base)")
    _load_plugins()
    known = _types.get(name)
    if known is not None and type(known) is not cls \
            and (type(known).__module__, type(known).__qualname__) != (cls.__module__, cls.__qualname__):
        raise ModelError(f"vehicle type {name!r} is already registered by {type(known).__module__}."
                         f"{type(known).__qualname__}")
    _modules.setdefault(name, cls.__module__)
    _types[name] = vtype
    return vtype


def type_names() -> tuple[str, ...]:
    """Names of all known vehicle types, in registry order (imports no vehicle module)."""
    _load_plugins()
    return tuple(_modules)


def get_type(name: str) -> "VehicleType":
    """The vehicle type called ``name``; unknown names are refused with the list of known ones."""
    _load_plugins()
    if name in _types:
        return _types[name]
    module = _modules.get(name)
    if module is None:
        raise ModelError(f"unknown vehicle type {name!r}; known: {', '.join(sorted(_modules))}")
    importlib.import_module(module)
    if name not in _types:
        raise ModelError(f"module {module} did not register the vehicle type {name!r} (call "
                         f"vehicles.register({name!r} type instance) at its top level)")
    return _types[name]


def registered_types() -> tuple["VehicleType", ...]:
    """Every known vehicle type, in registry order (imports their modules)."""
    return tuple(get_type(name) for name in type_names())


def _load_plugins() -> None:
    """Built-ins, entry points and ``HELILAB_PLUGINS`` modules, once per process (retried after a failure)."""
    global _plugins_loaded
    if _plugins_loaded:
        return
    _plugins_loaded = True  # also while the plugin modules import: their register() calls land here
    for name, module in BUILTIN.items():
        _modules.setdefault(name, module)
    from importlib.metadata import entry_points

    for ep in sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
        _modules.setdefault(ep.name, ep.module)
    for module in filter(None, (m.strip() for m in os.environ.get(PLUGIN_ENV, "").split(","))):
        try:
            importlib.import_module(module)
        except ImportError as exc:
            _plugins_loaded = False
            raise ModelError(f"{PLUGIN_ENV}: cannot import vehicle plugin module {module!r}: {exc}") from None
