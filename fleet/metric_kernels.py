"""Compiled (numba) passes behind the input metrics (:mod:`fleet.sweep.effort`): one pass over each input's
ticks where numpy would make five (a moving average, two differences, two squares).

Each value is computed by the same floating-point operations in the same order as the vectorised
definition it replaces (:func:`scipy.ndimage.uniform_filter1d`, numpy's elementwise arithmetic), so the
results are bit for bit theirs (tests/test_metric_kernels.py); the sums of squares are left to numpy
(its pairwise summation over the (inputs, T) array the pass writes).
"""

from __future__ import annotations

import numba


@numba.njit(cache=True, error_model="numpy")
def residual_squares(u, centre, window, dev_sq, fast_sq):
    """For each input v of ``u`` (V, T): ``dev_sq[v]`` := (u - centre[v])^2 and ``fast_sq[v]`` := (u minus its
    centred moving average over ``window`` ticks)^2, (V, T) each.

    The average is :func:`scipy.ndimage.uniform_filter1d`'s (``mode="nearest"``, origin 0): a running
    sum over the signal extended by its edge values (``window // 2`` ticks before, the rest after),
    started with the first ``window`` values and updated by (entering - leaving) each tick, divided by
    the window at every tick."""
    V, n = u.shape
    before = window // 2
    for v in range(V):
        total = 0.0
        for s in range(window):
            total += u[v, min(max(s - before, 0), n - 1)]
        c = centre[v]
        for q in range(n):
            if q > 0:
                total += u[v, min(q + window - 1 - before, n - 1)] - u[v, max(q - 1 - before, 0)]
            x = u[v, q]
            d = x - c
            dev_sq[v, q] = d * d
            f = x - total / window
            fast_sq[v, q] = f * f
