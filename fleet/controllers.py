"""Vehicles that fly their own controller instead of the coordinated tracker.

``fleet[i].controller`` in an experiment selects it:

* ``tracker`` (default): the augmented LQ tracker of the chosen strategy (``designs``);
* ``state_feedback``: a regulator on the vehicle's linearisation, ``u = u0 - K dx + F c`` with c
  the vehicle's command (Pallett & Ahmad: pole placement with throttle on rotor speed only at the
  paper's throttle gain, or LQ with Q = 500 I, R = 0.25 I, continuous unless ``discrete``), see
  :mod:`designs.regulators` and the paper's data in :mod:`vehicles.vstand_rotor_regulators`;
* ``dzul``: Dzul, Lozano & Castillo's altitude law (adaptive or not) with yaw pole placement
  after cancelling the coupling (:func:`fleet.sim.kernels._dzul_law`).

Every vehicle still gets its command from the topology, so stands can follow each other.
"""

from __future__ import annotations

import numpy as np

from .experiment import Experiment
from .sim.build import ControlLaws, Layout
from .sim.kernels import (DZ_A1, DZ_A2, DZ_ADAPTIVE, DZ_C1, DZ_C2, DZ_DELTA, DZ_GAMMA, DZ_K3, DZ_K4, DZ_K5, DZ_K6,
                          DZ_K7, DZ_K8, DZ_THETA0, LAW_DZUL)


def own_controllers(exp: Experiment, models: list) -> tuple[np.ndarray, ControlLaws]:
    """K (m_total x n_aug, on the augmented layout; integral columns zero) and the control laws."""
    layout = Layout.of(exp)
    p = layout.p
    m_total, n_aug = int(layout.uoff[-1]), int(layout.aoff[-1])
    K = np.zeros((m_total, n_aug))
    laws = ControlLaws.matrix_only(exp, m_total)
    for i, (v, model) in enumerate(zip(exp.vehicles, models)):
        spec = v.controller
        rows = slice(int(layout.uoff[i]), int(layout.uoff[i + 1]))
        cols = slice(int(layout.aoff[i]), int(layout.aoff[i]) + v.vtype.n)
        where = f"{exp.path}: fleet[{i}].controller"
        if spec["type"] == "state_feedback":
            from designs import regulators

            try:
                if spec["design"] == "pole_placement":
                    Ki = regulators.pole_placement_gain(model, spec["poles"], spec.get("throttle_states"),
                                                        throttle_gains=spec.get("throttle_gains"))
                else:  # continuous design run digitally (the paper's), or dlqr at the control period
                    Ki = regulators.lq_regulator_gain(model, spec["Q"], spec["R"],
                                                      exp.control_period if spec.get("discrete") else None)
            except ValueError as exc:
                raise ValueError(f"{where}: {exc}") from None
            K[rows, cols] = Ki
            laws.F[rows, i * p : (i + 1) * p] = regulators.setpoint_feedforward(model, Ki, None)
        elif spec["type"] == "dzul":
            k = v.design_params  # the controller knows the nominal model
            laws.law[i] = LAW_DZUL
            row = laws.params[i]
            row[DZ_ADAPTIVE] = 1.0 if spec["adaptive"] else 0.0
            for index, key in ((DZ_THETA0, "theta0"), (DZ_DELTA, "delta"), (DZ_GAMMA, "gamma"), (DZ_C1, "c1"),
                               (DZ_C2, "c2"), (DZ_A1, "alpha1"), (DZ_A2, "alpha2"), (DZ_K7, "k7"), (DZ_K8, "k8")):
                row[index] = spec[key]
            row[DZ_K3], row[DZ_K4], row[DZ_K5], row[DZ_K6] = k["k3"], k["k4"], k["k5"], k["k6"]
            laws.state[i] = spec["theta0"]
        else:
            raise ValueError(f"{where}: a fleet flying its own controllers cannot mix in {spec['type']!r}")
    if not np.all(np.isfinite(K)) or not np.all(np.isfinite(laws.F)):
        raise ValueError(f"{exp.path}: a regulator gain is not finite")
    return K, laws
