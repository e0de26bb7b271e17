"""Display units of vehicle signals (no dependencies, cheap to import).

Internally everything is SI with radians. A display table maps an SI unit string to
``(factor, display unit)`` with ``value_display = factor * value_si``; experiment files,
reports, figures and the rigs' safety limits use display units. A vehicle type may extend the
table with its own ``display_units`` (:class:`vehicles.base.VehicleType`).
"""

from __future__ import annotations

import math
from typing import Mapping

#: angles in degrees; every other unit is shown as it is
DEFAULT_DISPLAY: Mapping[str, tuple[float, str]] = {
    "rad": (180.0 / math.pi, "deg"),
    "rad/s": (180.0 / math.pi, "deg/s"),
}


def display_factor(unit: str, table: Mapping[str, tuple[float, str]] = DEFAULT_DISPLAY) -> tuple[float, str]:
    """(factor, display unit) of the SI unit string ``unit`` in ``table``."""
    return table.get(unit, (1.0, unit))
