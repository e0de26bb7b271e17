"""Zero-order-hold discretisation, the one helilab uses everywhere (designs, regulators, estimators)."""

from __future__ import annotations

import numpy as np
import scipy.signal


def zoh(A: np.ndarray, B: np.ndarray, sample_period: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Ad, Bd)`` of ``x' = A x + B u`` with u held over each period (s): ``scipy.signal.cont2discrete``."""
    n, m = B.shape
    Ad, Bd, _, _, _ = scipy.signal.cont2discrete((A, B, np.zeros((0, n)), np.zeros((0, m))), sample_period,
                                                 method="zoh")
    return Ad, Bd
