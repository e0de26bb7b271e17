"""The vehicle-type registry: every vehicle type helilab knows, by name, in one place.

A vehicle type registers itself once, in its own module, with :func:`register` (see
``vehicles/tandem3dof.py`` and the README's "Adding a vehicle type"). The registry knows a
type's name before importing its module, so listing names (``fleet --help``) imports neither
numpy nor numba; a type's module is imported the first time :func:`get_type` asks for it.

Where the types come from, in this order (the order is also that of the simulator's dynamics
codes, :func:`fleet.sim.dispatch.kernel_codes`): the built-in types (:data:`BUILTIN`), entry
points of the group ``helilab.vehicles`` (``name = "module"``), the ``HELILAB_PLUGINS`` modules,
then any later :func:`register` call; see :mod:`vehicles.plugins`, the lazy registry every
extensible kind of helilab shares.

This module imports nothing of the project except :mod:`vehicles.errors` and :mod:`vehicles.plugins`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .errors import ModelError
from .plugins import Registry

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

TYPES: Registry["VehicleType"] = Registry("vehicle type", ENTRY_POINT_GROUP, BUILTIN)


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
    known = TYPES.registered(name)
    if known is not None and type(known) is not cls \
            and (type(known).__module__, type(known).__qualname__) != (cls.__module__, cls.__qualname__):
        raise ModelError(f"vehicle type {name!r} is already registered by {type(known).__module__}."
                         f"{type(known).__qualname__}")
    return TYPES.register(name, vtype, cls.__module__)


def type_names() -> tuple[str, ...]:
    """Names of all known vehicle types, in registry order (imports no vehicle module)."""
    return TYPES.names()


def get_type(name: str) -> "VehicleType":
    """The vehicle type called ``name``; unknown names are refused with the list of known ones."""
    return TYPES.get(name)


def registered_types() -> tuple["VehicleType", ...]:
    """Every known vehicle type, in registry order (imports their modules)."""
    return tuple(TYPES.items().values())
