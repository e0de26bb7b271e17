"""Zero-order-hold discretisation, the one helilab uses everywhere (designs, regulators, estimators)."""

from __future__ import annotations

import numpy as np
import scipy.linalg


def zoh(A: np.ndarray, B: np.ndarray, sample_period: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Ad, Bd)`` of ``x' = A x + B u`` with u held over each period (s).

    ``expm([[A, B], [0, 0]] Ts) = [[Ad, Bd], [0, I]]``: the very computation of
    ``scipy.signal.cont2discrete(..., method="zoh")`` (bit for bit, tests/test_designs_lq.py), without
    importing ``scipy.signal``, which costs a command about 0.3 s of start-up.
    """
    A, B = np.asarray(A), np.asarray(B)
    n, m = B.shape
    em = np.vstack((np.hstack((A, B)), np.zeros((m, n + m))))
    ms = scipy.linalg.expm(sample_period * em)[:n, :]
    return ms[:, :n], ms[:, n:]
