"""Is a measurement physically possible? A controller's guard against absurd samples.

The rig's envelope (:mod:`fleet.bus.safety`) lands a vehicle that leaves its safe limits; a
controller must not act on a measurement no sensor of the vehicle can produce in the first
place (1e300 rad, a value of the wrong length), whoever sent it. Decoding already refuses
non-finite values (:mod:`fleet.wire`).

Physical range of a state (absolute, SI units): ``PHYSICAL_MULTIPLE`` times the largest
magnitude of its safety envelope (``vtype.safety_defaults["envelope"]`` in display units, e.g.
elevation [-40, 45] deg -> |y| <= 450 deg), and ``UNBOUNDED`` for a state the envelope does
not limit (e.g. the travel angle, which may turn freely: 1e6 rad are 159 155 turns).
"""

from __future__ import annotations

import numpy as np

from ..units import display_factor

PHYSICAL_MULTIPLE = 10.0
UNBOUNDED = 1e6  # SI units


def physical_range(vtype) -> np.ndarray:
    """Largest plausible magnitude of each state of ``vtype`` (shape (n,), SI units)."""
    envelope = dict(vtype.safety_defaults).get("envelope", {})
    bound = np.full(vtype.n, UNBOUNDED)
    for i, state in enumerate(vtype.states):
        if state.name in envelope:
            lo, hi = envelope[state.name]
            bound[i] = PHYSICAL_MULTIPLE * max(abs(lo), abs(hi)) / display_factor(state.unit)[0]
    return bound


class Plausibility:
    """Checks measured states of the vehicles of one fleet (``vtypes`` in fleet order)."""

    def __init__(self, vtypes: list):
        self.bounds = [physical_range(vt) for vt in vtypes]
        self.names = [[s.name for s in vt.states] for vt in vtypes]

    def check(self, vehicle: int, y: np.ndarray) -> tuple[str, str] | None:
        """None if ``y`` can be a measured state of vehicle ``vehicle``; else (reason, detail)."""
        bound = self.bounds[vehicle]
        if y.shape != bound.shape:
            return "length", f"state of vehicle {vehicle}: {y.size} values, not {bound.size}"
        if (np.abs(y) <= bound).all():  # the common case in one pass (False for NaN: named below)
            return None
        if not np.isfinite(y).all():
            return "nonfinite", f"state of vehicle {vehicle} is not finite"
        far = np.abs(y) > bound
        if far.any():
            i = int(np.argmax(far))
            return "implausible", f"state of vehicle {vehicle}: {self.names[vehicle][i]} = {y[i]:.4g} beyond " \
                                  f"its physical range +-{bound[i]:.4g}"
        return None
