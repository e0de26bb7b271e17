"""LQ gain designs for coordinated tracking (Liu & Nowotny, sections III-IV).

Build the augmented tracking system of a fleet with :func:`build_augmented` and a
:class:`Topology` (who tracks whom), then design gains with :func:`design` or
:func:`design_all`: ``serial`` (single-vehicle tracker repeated), ``decentralized``
(structured LQ, block-diagonal by default, Newton-CG from the serial gain or from a
certified LMI gain) and ``centralized`` (full LQR via SLICOT).
Convention ``u = u0 - K x_a`` on deviation variables; see :data:`CONVENTIONS`.
"""

from __future__ import annotations

import vehicles.blas  # noqa: F401  (before numpy loads: one BLAS thread per process)
from .augment import AugmentedSystem, build_augmented
from .checks import check_cost_ordering, uncontrollable_modes
from .errors import CostOrderingError, DesignError
from .lmi import LmiGain, lmi_gain
from .lq import STRATEGIES, design, design_all
from .lyapunov import LyapunovSolver
from .masks import block_diagonal, full, own_plus_predecessor_outputs
from .result import CONVENTIONS, Design
from .structured import StructuredLQ
from .topology import Edge, Topology
from .weights import initial_covariance, step_directions

__all__ = [
    "AugmentedSystem", "build_augmented", "check_cost_ordering", "uncontrollable_modes", "CostOrderingError",
    "DesignError", "LmiGain", "lmi_gain", "STRATEGIES", "design", "design_all", "LyapunovSolver",
    "block_diagonal", "full", "own_plus_predecessor_outputs", "CONVENTIONS", "Design", "StructuredLQ", "Edge",
    "Topology", "initial_covariance", "step_directions",
]
