"""Display units: experiment files, reports and figures use degrees for angles.

Internally everything is SI with radians. ``display_factor(unit)`` converts an SI value
into its display unit: ``value_display = factor * value_si``. The table lives with the
vehicle models (:mod:`vehicles.units`); a vehicle type may extend it (``display_units``).
"""

from __future__ import annotations

from vehicles.units import DEFAULT_DISPLAY
from vehicles.units import display_factor as _lookup


def display_factor(unit: str, vtype=None) -> tuple[float, str]:
    """(factor, display unit) for an SI unit string, in ``vtype``'s display units when given."""
    return _lookup(unit, vtype.display_units if vtype is not None else DEFAULT_DISPLAY)
