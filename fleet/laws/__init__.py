"""Control laws a vehicle can fly, one module each, registered here by name.

A law module defines its configuration model (a :class:`fleet.config.base.Spec` with a literal
``type`` field: its parameters, defaults and so its part of the experiment schema) and a ``build``
function that writes the law's gains into the fleet's controller arrays (:class:`LawTarget`).
The coordinated tracker (``tracker``) is the default and is designed by :mod:`designs`; the
others are a vehicle's own controllers (``fleet[i].controller``).

A law that computes the inputs itself each tick (beyond u = u0 - K x_aug + F c) names its compiled
kernel, ``kernel(ctrl, i, Y, c, Ts, u)`` (see :mod:`fleet.laws.dzul_kernel`), as ``"module:function"``;
the controller kernel's dispatch over the laws is generated from this registry
(:mod:`fleet.sim.dispatch`), each such law with a code of :func:`law_codes`.

Adding a law: a module with its configuration model, ``build`` and a :func:`register` call at its
end (and its kernel module, if it has one). A law shipped with helilab lives here and is named in
:data:`BUILTIN`; another package names its module in an entry point of the group ``helilab.laws``
(``name = "module"``) or in ``HELILAB_PLUGINS`` (:mod:`vehicles.plugins`). The registry is read when
an experiment is validated, so a law registered after any helilab module was imported is known.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from vehicles.plugins import Registry

from ..config.errors import ConfigError

#: the laws shipped with helilab: name -> module
BUILTIN = {"tracker": "fleet.laws.tracker", "state_feedback": "fleet.laws.state_feedback", "dzul": "fleet.laws.dzul"}


@dataclass(frozen=True)
class Law:
    """A registered control law: its name, configuration model(s) by tag and its builder."""

    name: str
    specs: dict[str, type]  # tag -> configuration model (several when the law has variants)
    build: Callable[["LawTarget"], None] | None  # None: designed by a coordinated strategy
    variant_key: str | None = None  # key that selects a variant (state_feedback: "design")
    vehicle_types: tuple[str, ...] | None = None  # the vehicle types it is written for (None: any)
    title: str = ""  # how messages name it (default: its name)
    kernel: str | None = None  # "module:function" of its compiled per-tick kernel (None: the matrix law only)
    kernel_params: int = 0  # columns of Controller.law_par its kernel reads


#: entry-point group through which other packages add control laws
ENTRY_POINT_GROUP = "helilab.laws"

LAWS: Registry[Law] = Registry("controller type", ENTRY_POINT_GROUP, BUILTIN, error=ConfigError)


def register(law: Law) -> Law:
    """Add (or replace) a control law; returns it."""
    return LAWS.register(law.name, law, next(iter(law.specs.values())).__module__)


def laws() -> dict[str, Law]:
    """Every law by name, its module imported on first use."""
    return LAWS.items()


def law_codes() -> dict[str, int]:
    """Kernel code (``Controller.law``) of every law with a kernel: 1, 2, ... in name order (0: none)."""
    return {name: code for code, name in enumerate(sorted(n for n, law in laws().items() if law.kernel), start=1)}


def law_params_width() -> int:
    """Columns of ``Controller.law_par``: the most any law's kernel reads (at least 1)."""
    return max([1] + [law.kernel_params for law in laws().values()])


def get_law(name: str) -> Law:
    """The law called ``name``; an unknown name raises :class:`ConfigError` naming the known ones."""
    return LAWS.get(name)


def tag_of(value: Any) -> str | None:
    """The union tag of a controller entry: its type, and its variant where the law has several."""
    if not isinstance(value, dict):
        return None
    name = value.get("type")
    law = LAWS.registered(name) if isinstance(name, str) else None
    if law is not None and law.variant_key:
        return f"{law.name}/{value.get(law.variant_key)}"
    return value.get("type")


def check_entry(value: Any) -> Any:
    """Refuse an unknown law or variant with helilab's wording before the union is validated."""
    if not isinstance(value, dict):
        return value
    if "type" not in value:
        raise ValueError(f"needs a type: {', '.join(sorted(laws()))}")
    law = get_law(str(value["type"]))
    if law.variant_key:
        variants = sorted(tag.split("/", 1)[1] for tag in law.specs)
        if value.get(law.variant_key) not in variants:
            raise ValueError(f"{law.name} needs {law.variant_key}: {' or '.join(variants)}"
                             + (f", got {value.get(law.variant_key)!r}" if law.variant_key in value else ""))
    return value


@dataclass
class LawTarget:
    """What a law's ``build`` writes for vehicle ``index`` (see :func:`fleet.controllers.own_controllers`).

    ``K`` rows ``rows`` and columns ``cols`` (its own states on the augmented layout; u = u0 - K x_aug),
    and in ``laws`` (:class:`fleet.sim.build.ControlLaws`) the command feedforward ``F`` (u += F c, columns
    ``fcols``) and the law's kernel (``law``: its code of :func:`law_codes`, ``params``, ``state``).
    """

    index: int
    spec: Any           # the law's configuration model instance
    vehicle: Any        # fleet.experiment.VehicleSpec
    model: Any          # vehicles.LinearModel of the design parameters
    control_period: float
    K: np.ndarray
    laws: Any           # fleet.sim.build.ControlLaws
    rows: slice
    cols: slice
    fcols: slice
