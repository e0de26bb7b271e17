"""The compiled input pass (fleet.metric_kernels.residual_squares) gives the vectorised definitions' values
bit for bit: effort_rms and noise_rms as numpy and scipy's uniform_filter1d computed them before it.

Logs: real simulated runs, a strided view (a tick-major log that is not a run's own segment), an
aborted run's NaN rows, saturated and padded inputs, a mixed fleet, logs of 0, 1, 2 and 7 ticks, and
windows longer than the log.
"""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.ndimage import uniform_filter1d

from fleet.experiment import load_experiment
from fleet.metrics import time_last
from fleet.report import run_metrics
from fleet.sweep.effort import NOISE_WINDOW, TruthInputs, effort_columns, input_use

ROOT = Path(__file__).resolve().parents[1]
ELEVATION = ROOT / "experiments" / "liu2006_elevation_step.yaml"


def reference_inputs(exp, log, truth):
    """(lo, hi, effort_rms, noise_rms, saturated) as numpy and scipy computed them."""
    u = time_last(log.u)
    if u.shape[-1]:
        lo, hi = np.fmin.reduce(u, axis=-1), np.fmax.reduce(u, axis=-1)
    else:
        lo = hi = np.full(u.shape[:-1], np.nan)
    valid = ~np.isnan(truth.trim)
    used = u[valid]

    def mean_square(a):
        sq = a * a
        total = float(sq.sum())
        if not math.isnan(total):
            return total / sq.size if sq.size else math.nan
        count = int(np.count_nonzero(~np.isnan(sq)))
        return float(np.nansum(sq)) / count if count else math.nan

    window = max(1, int(round(NOISE_WINDOW * exp.run.control_rate)))
    rms = math.sqrt(mean_square(used - truth.trim[valid][:, None])) if used.shape[-1] else math.nan
    noise = math.sqrt(mean_square(used - uniform_filter1d(used, window, axis=-1, mode="nearest"))) \
        if used.shape[-1] else math.nan
    tol = 1e-9 * (1.0 + np.abs(truth.hi) + np.abs(truth.lo))
    hit = ((u >= (truth.hi - tol)[:, :, None]) | (u <= (truth.lo + tol)[:, :, None])).any(axis=(0, 1))
    return lo, hi, rms, noise, float(hit.mean()) if hit.size else math.nan


def same(a, b) -> bool:
    """Bit for bit, NaN equal to NaN."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and bool(np.all((a == b) | (np.isnan(a) & np.isnan(b))))


def check(exp, log, truth=None):
    metrics = run_metrics(exp, log)
    truth = truth or TruthInputs.of(exp)
    lo, hi, rms, noise, saturated = reference_inputs(exp, log, truth)
    assert same(metrics.inputs.lo, lo) and same(metrics.inputs.hi, hi)
    if log.t.size:
        cols = effort_columns(exp, log, metrics.inputs, truth)
        assert same(cols["effort_rms"], rms) and same(cols["noise_rms"], noise)
        if any(v.plant.saturation for v in exp.vehicles):
            assert same(input_use(exp, log, metrics.inputs, truth)[0], saturated)
    return metrics


@pytest.fixture(scope="module")
def flown():
    from fleet.pipeline import prepare, run_strategy

    exp = load_experiment(ELEVATION)
    prep = prepare(exp)
    return exp, prep, {name: run_strategy(exp, prep, name, progress=False)[0] for name in ("serial", "centralized")}


def test_a_simulated_run_gives_the_numpy_input_metrics_bit_for_bit(flown):
    exp, _, logs = flown
    for log in logs.values():
        assert np.all(np.isfinite(check(exp, log).inputs.lo))


def test_a_strided_log_gives_the_same_bits(flown):
    exp, _, logs = flown
    a, b = logs["serial"], logs["centralized"]
    both = np.concatenate([a.u.reshape(a.t.size, -1), b.u.reshape(b.t.size, -1)], axis=1)  # two runs side by side
    view = SimpleNamespace(t=b.t, r=b.r, z=b.z, u=both[:, a.u[0].size:].reshape(b.u.shape))
    assert not view.u.flags.c_contiguous
    check(exp, view)


def test_nan_rows_and_short_logs(flown):
    exp, _, logs = flown
    log = logs["serial"]
    T = 3000
    cut = SimpleNamespace(t=log.t[:T].copy(), r=log.r[:T].copy(), z=log.z[:T].copy(), u=log.u[:T].copy())
    cut.u[-1, 1] = np.nan  # an aborted run's last row
    m = check(exp, cut)
    assert np.isfinite(m.inputs.lo).all()
    for n in (0, 1, 2, 7):
        check(exp, SimpleNamespace(t=log.t[:n], r=log.r[:n], z=log.z[:n], u=log.u[:n]))


def test_saturated_and_noisy_inputs_give_the_numpy_effort_bit_for_bit(flown):
    exp, _, logs = flown
    log = logs["centralized"]
    vt = exp.vehicles[0].vtype
    lo, hi = (b[0] for b in vt.input_limits(vt.make_params([exp.vehicles[0].params])))
    rng = np.random.default_rng(3)
    u = np.clip(log.u + rng.normal(0.0, 2.0, log.u.shape), lo, hi)  # ticks at both limits
    noisy = SimpleNamespace(t=log.t, r=log.r, z=log.z, u=u)
    m = check(exp, noisy)
    saturated, use = input_use(exp, noisy, m.inputs)
    assert 0 < saturated < 1 and use == pytest.approx(1.0)
    truth = TruthInputs.of(exp)  # a mixed fleet's padding: heli1 with one input less
    for a in (truth.trim, truth.lo, truth.hi):
        a[0, 1] = np.nan
    padded = SimpleNamespace(t=log.t, r=log.r, z=log.z, u=u.copy())
    padded.u[:, 0, 1] = np.nan
    m = check(exp, padded, truth)
    assert np.isnan(m.inputs.lo[0, 1]) and np.isfinite(effort_columns(exp, padded, m.inputs, truth)["noise_rms"])


def test_a_mixed_fleet_with_padded_inputs():
    import yaml

    from fleet.experiment import resolve_experiment
    from fleet.pipeline import prepare, run_strategy

    mixed = ROOT / "experiments" / "mixed_fleet_elevation.yaml"
    doc = yaml.safe_load(mixed.read_text())
    doc["run"]["duration"] = 2.0
    exp = resolve_experiment(doc, mixed)
    log, _ = run_strategy(exp, prepare(exp), exp.strategies[0].name, progress=False)
    assert len({v.vtype.name for v in exp.vehicles}) > 1
    check(exp, log)


@pytest.mark.parametrize("ticks", [1, 2, 3, 50, 99, 100, 101, 5000])
@pytest.mark.parametrize("window", [1, 2, 3, 100, 150])
def test_input_noise_rms_is_the_uniform_filter_residual_bit_for_bit(ticks, window):
    from fleet.sweep.effort import input_noise_rms

    u = np.random.default_rng(ticks * 1000 + window).normal(6.0, 1.0, (ticks, 3, 2))  # a log's (T, N, m)
    u[ticks // 2, 1, 0] = np.nan if ticks > 10 else u[ticks // 2, 1, 0]
    signals = np.ascontiguousarray(np.moveaxis(u, 0, -1)).reshape(6, ticks)
    fast = signals - uniform_filter1d(signals, window, axis=-1, mode="nearest")
    sq = fast * fast
    expected = math.sqrt(float(np.nansum(sq)) / np.count_nonzero(~np.isnan(sq)))
    assert same(input_noise_rms(u, window), expected)
