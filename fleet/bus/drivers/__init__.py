"""Rig drivers: one interface for simulated and real vehicles (:mod:`.base`), found by name in the
driver registry (:mod:`.registry`, entry-point group ``helilab.drivers``).

* :class:`SimDriver` (:mod:`.sim`) integrates the experiment's truth plant with the simulator's kernels;
* :class:`QuanserDriver` (:mod:`.quanser`) talks to a Quanser HIL board through Quanser's Python HIL API.

The names below are imported on first use (the registry lists drivers without importing them).
"""

from importlib import import_module

from .base import Capabilities, Driver, DriverContext, DriverError

_LAZY = {"SimDriver": ".sim", "QuanserConfig": ".quanser", "QuanserDriver": ".quanser"}
__all__ = ["Capabilities", "Driver", "DriverContext", "DriverError", *_LAZY]


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
