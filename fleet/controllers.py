"""Vehicles that fly their own controller instead of the coordinated tracker.

``fleet[i].controller`` in an experiment selects it:

* ``tracker`` (default): the augmented LQ tracker of the chosen strategy (``designs``);
* ``state_feedback``: a regulator on the vehicle's linearisation, ``u = u0 - K dx + F c`` with c
  the vehicle's command (Pallett & Ahmad: pole placement with throttle on rotor speed only at the
  paper's throttle gain, or LQ with Q = 500 I, R = 0.25 I, continuous unless ``discrete``), see
  :mod:`designs.regulators` and the paper's data in :mod:`vehicles.vstand_rotor_regulators`;
* ``dzul``: Dzul, Lozano & Castillo's altitude law (adaptive or not) with yaw pole placement
  after cancelling the coupling (:func:`fleet.laws.dzul_kernel.dzul_law`).

Each law lives in its own module of :mod:`fleet.laws` (configuration model, defaults, builder).

Every vehicle still gets its command from the topology, so stands can follow each other.
"""

from __future__ import annotations

import numpy as np

from .config.errors import ConfigError, UserError
from .experiment import Experiment
from .laws import LawTarget, get_law
from .sim.build import ControlLaws


def own_controllers(exp: Experiment, models: list) -> tuple[np.ndarray, ControlLaws]:
    """K (m_total x n_aug, on the augmented layout; integral columns zero) and the control laws,
    each vehicle's written by its law's ``build`` (:mod:`fleet.laws`)."""
    layout = exp.layout
    p = layout.p
    m_total, n_aug = int(layout.uoff[-1]), int(layout.aoff[-1])
    K = np.zeros((m_total, n_aug))
    laws = ControlLaws.matrix_only(exp, m_total)
    for i, (v, model) in enumerate(zip(exp.vehicles, models)):
        law = get_law(v.controller.type)
        if law.build is None:
            raise ConfigError(f"{exp.path}: fleet[{i}].controller: a fleet flying its own controllers cannot mix in "
                             f"{v.controller.type!r}")
        target = LawTarget(i, v.controller, v, model, exp.control_period, K, laws,
                           rows=slice(int(layout.uoff[i]), int(layout.uoff[i + 1])),
                           cols=slice(int(layout.aoff[i]), int(layout.aoff[i]) + v.vtype.n),
                           fcols=slice(i * p, (i + 1) * p))
        try:
            law.build(target)
        except UserError as exc:  # e.g. designs.DesignError: weights or poles that cannot be used
            raise ConfigError(f"{exp.path}: fleet[{i}].controller: {exc}") from None
    if not np.all(np.isfinite(K)) or not np.all(np.isfinite(laws.F)):
        raise ConfigError(f"{exp.path}: a regulator gain is not finite")
    return K, laws
