"""python-control views of the design models: a fleet's augmented tracking system and its closed loop
under a gain, as ``control.StateSpace`` objects, for analysis with python-control's own tools
(``step_response``, ``step_info``, ``bode``, ``lqr`` ...).

Conventions (see :mod:`designs.augment`): deviation variables, SI units, the augmented state
``x_a = [x_1, xi_1, x_2, xi_2, ...]`` (plant deviations from trim, then the error integrals);
``dt = 0`` for continuous time, ``dt = Ts`` (s) for a discrete system. The constant ``e_offset``
(zero for every shipped trim) is left out: it moves no gain and no pole.

* :func:`augmented_statespace`: inputs ``[u; r]`` (input deviations, then the p reference channels
  ``r[0] ..``), outputs ``[z; e]`` (performance outputs ``z = Cz x_a``, tracking errors
  ``e = Ce x_a + De r``); signals are named after helilab's labels with ``_`` for ``.``
  (``heli1_V_f``, ``heli1_elevation``, ``heli1_e_elevation``; python-control keeps ``.`` for subsystems);
* :func:`closed_loop_statespace`: the same with ``u = -K x_a`` (Liu & Nowotny eq 13 on the deviation
  system): ``x_a' = (A - B K) x_a + E r``, inputs ``r``, outputs ``[z; e]``.

A vehicle's own linearisation is :meth:`vehicles.LinearModel.to_statespace`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import control

    from .augment import AugmentedSystem


def _name(label: str) -> str:
    """helilab's ``vehicle.signal`` label as a python-control signal name, ``vehicle_signal`` (python-control
    keeps '.' for the signals of subsystems)."""
    return label.replace(".", "_")


def _signals(system: "AugmentedSystem") -> tuple[list[str], list[str], list[str], list[str]]:
    """Names of the states, the inputs u, the reference channels and the outputs ``[z; e]``."""
    refs = [f"r[{k}]" for k in range(system.p)]
    z = [f"{name}_{s.name}" for name, mo in zip(system.names, system.models) for s in mo.outputs]
    e = [f"{name}_e_{s.name}" for name, mo in zip(system.names, system.models) for s in mo.outputs]
    return [_name(s) for s in system.state_labels], [_name(s) for s in system.input_labels], refs, z + e


def augmented_statespace(system: "AugmentedSystem") -> "control.StateSpace":
    """The open-loop augmented system: inputs ``[u; r]``, outputs ``[z; e]`` (see the module docstring)."""
    import control

    states, inputs, refs, outputs = _signals(system)
    C = np.vstack([system.Cz, system.Ce])
    D = np.block([[np.zeros((system.Cz.shape[0], system.m)), np.zeros((system.Cz.shape[0], system.p))],
                  [np.zeros((system.Ce.shape[0], system.m)), system.De]])
    return control.ss(system.A, np.hstack([system.B, system.E]), C, D, system.sample_period or 0,
                      states=states, inputs=inputs + refs, outputs=outputs, name="augmented")


def closed_loop_statespace(system: "AugmentedSystem", K: np.ndarray) -> "control.StateSpace":
    """The closed loop ``u = -K x_a``: inputs ``r``, outputs ``[z; e]`` (see the module docstring)."""
    import control

    K = np.asarray(K, dtype=float)
    if K.shape != (system.m, system.n):
        from .errors import DesignError

        raise DesignError(f"K must have shape (m, n) = ({system.m}, {system.n}), got {K.shape}")
    states, _, refs, outputs = _signals(system)
    C = np.vstack([system.Cz, system.Ce])
    D = np.vstack([np.zeros((system.Cz.shape[0], system.p)), system.De])
    return control.ss(system.A - system.B @ K, system.E, C, D, system.sample_period or 0,
                      states=states, inputs=refs, outputs=outputs, name="closed_loop")
