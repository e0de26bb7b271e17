"""One visual language for every figure: a strategy always has the same colour and line style
(run, compare, sweep, tuning figures and the dashboard), vehicles the same palette, inputs one
line style per input index.

The strategy table is also written as JSON (:func:`style_json`, ``fleet/dashboard/static/style.json``)
so the dashboard can use the same colours; ``tests/test_style.py`` checks that the file matches.
Colours are matplotlib's ``tab10`` hex values (colour-blind-safer than the default cycle and
readable in print)."""

from __future__ import annotations

import json
import zlib
from dataclasses import dataclass

#: tab10, in its order (hex so the dashboard and matplotlib read the same values)
PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
           "#bcbd22", "#17becf")


@dataclass(frozen=True)
class Style:
    """How one strategy is drawn: a colour (hex) and a matplotlib line style."""

    color: str
    linestyle: str

    def kwargs(self) -> dict:
        """Keyword arguments for ``Axes.plot``."""
        return {"color": self.color, "ls": self.linestyle}


#: the built-in strategies (serial blue dotted, decentralized orange dashed, centralized green solid, own purple)
STRATEGIES = {
    "serial": Style("#1f77b4", ":"),
    "decentralized": Style("#ff7f0e", "--"),
    "centralized": Style("#2ca02c", "-"),
    "own": Style("#9467bd", "-."),
}
#: colours for strategies an experiment names itself (picked by a hash of the name: stable across figures)
_OTHER = ("#d62728", "#8c564b", "#e377c2", "#bcbd22", "#17becf", "#7f7f7f")
#: line style per input index of a vehicle (V_f solid, V_b dashed, ...)
INPUT_LINESTYLES = ("-", "--", "-.", ":")
#: reference line, command line, stop marker and limits
REFERENCE = {"color": "black", "ls": "--", "lw": 1.2}
COMMAND = {"color": "0.5", "lw": 0.8}
STOP = "#d62728"
LIMIT = {"color": "#d62728", "ls": ":", "lw": 1.0}


def strategy_style(name: str) -> Style:
    """The style of strategy ``name``; a name outside :data:`STRATEGIES` gets a colour fixed by its name."""
    if name in STRATEGIES:
        return STRATEGIES[name]
    return Style(_OTHER[zlib.crc32(name.encode()) % len(_OTHER)], "-")


def vehicle_color(i: int) -> str:
    """The colour of the i-th vehicle of a fleet (0-based) in run figures."""
    return PALETTE[i % len(PALETTE)]


def style_json() -> str:
    """The strategy styles as JSON for the dashboard: ``{"strategies": {name: {color, dash}}, "vehicles": [...]}``
    (``dash`` is the matplotlib line style: ``-`` solid, ``--`` dashed, ``:`` dotted, ``-.`` dash-dot)."""
    return json.dumps({"strategies": {k: {"color": s.color, "dash": s.linestyle} for k, s in STRATEGIES.items()},
                       "vehicles": list(PALETTE)}, indent=1) + "\n"
