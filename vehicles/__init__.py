"""Vehicle models: 3-DOF tandem-rotor helicopters and helicopters on vertical stands.

``get_type(name)`` returns the model object of a vehicle type (see :mod:`vehicles.base` for the
interface and conventions, :mod:`vehicles.registry` for how types register). Importing this
package is cheap: the model classes, numpy and numba load on first use (PEP 562 attributes), so
that listing the type names (:func:`type_names`) imports neither.
"""

from __future__ import annotations

from importlib import import_module

from . import blas  # noqa: F401  (before numpy loads: one BLAS thread per process)
from .errors import ModelError
from .registry import get_type, register, registered_types, type_names

#: public names loaded on first access, name -> submodule
_LAZY = {
    "LinearModel": "base", "ParamArray": "base", "ParamSpec": "base", "Signal": "base", "VehicleType": "base",
    "default_params": "params", "instance_params": "params", "load_param_set": "params",
    "shipped_param_sets": "params", "spread_params": "params",
}


def __getattr__(name: str):
    if name == "TYPES":  # every known type by name (imports all vehicle modules)
        return {t.name: t for t in registered_types()}
    if name in _LAZY:
        value = getattr(import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "LinearModel", "ModelError", "ParamArray", "ParamSpec", "Signal", "VehicleType", "TYPES", "get_type",
    "register", "registered_types", "type_names", "default_params", "instance_params", "load_param_set",
    "shipped_param_sets", "spread_params",
]
