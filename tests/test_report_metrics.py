"""The vectorised metrics (fleet.metrics) against per-signal references written from the definitions,
and report.json and the sweep rows of shipped experiments against the fixture the per-vehicle report
code wrote before the metrics were vectorised (tests/report_cases.py)."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from fleet.experiment import load_experiment
from fleet.metrics import Inputs, extremes, l2_norms, step_responses
from fleet.report import commands, run_metrics, tracking_report
from fleet.sweep.effort import effort_columns, input_use
from tests import report_cases

ELEVATION = report_cases.ROOT / "experiments" / "liu2006_elevation_step.yaml"


def same(old, new, where=""):
    """Equal keys, strings and nulls; numbers to 1e-9 relative (1e-12 absolute: the unexcited outputs)."""
    if isinstance(old, dict):
        assert sorted(old) == sorted(new), where
        for key in old:
            same(old[key], new[key], f"{where}.{key}")
    elif isinstance(old, list):
        assert len(old) == len(new), where
        for k, (a, b) in enumerate(zip(old, new)):
            same(a, b, f"{where}[{k}]")
    elif isinstance(old, float) and isinstance(new, float):
        assert (math.isnan(old) and math.isnan(new)) or new == pytest.approx(old, rel=1e-9, abs=1e-12), where
    else:
        assert old == new, where


@pytest.fixture(scope="module")
def fixture():
    return json.loads(report_cases.FIXTURE.read_text())


def test_reports_of_shipped_experiments_are_those_of_the_per_vehicle_code(fixture):
    new = json.loads(json.dumps(report_cases.reports()))
    assert sorted(new) == sorted(fixture["reports"])
    for case, old in fixture["reports"].items():
        report = new[case]
        if case.endswith("/nan_tail"):
            # the one deliberate change: the old code rebuilt the commands by a dense matrix product, so a NaN
            # output made every command NaN at that tick (0 * NaN); the leader tracks r, its response exists
            flown = new[case.replace("nan_tail", "flown")]["vehicles"][0]["outputs"]
            for name, out in report["vehicles"][0]["outputs"].items():
                if out["step_response"] is not None and flown[name]["step_response"]["basis"] == "step":
                    assert out["step_response"]["basis"] == "step"
                    assert out["step_response"]["rise_time"] == flown[name]["step_response"]["rise_time"]
                    assert old["vehicles"][0]["outputs"][name]["step_response"]["basis"] == "range"
                old["vehicles"][0]["outputs"][name]["step_response"] = out["step_response"]
        same(old, report, case)


def test_sweep_rows_are_those_of_the_per_vehicle_code(fixture):
    rows = json.loads(json.dumps(report_cases.sweep_rows()))
    assert len(rows) == len(fixture["rows"])
    for old, new in zip(fixture["rows"], rows):
        same(old, new, f"{new['scenario']}/{new['strategy']}")


# ---------------------------------------------------------------- references written from the definitions
def step_reference(t, y, c, t_ref):
    """Rise 10-90 %, overshoot % of the step, 2 % settling from t_ref; a returning command: 2 % of its range."""
    delta, span = c[-1] - c[0], c.max() - c.min()
    if t_ref is None or len(t) < 2 or span < 1e-9:
        return None
    if abs(delta) >= 0.5 * span:
        progress = [(yk - y[0]) / delta for yk in y]
        k10 = next((k for k, p in enumerate(progress) if p >= 0.1), None)
        k90 = next((k for k, p in enumerate(progress) if p >= 0.9), None)
        rise = None if k10 is None or k90 is None else t[k90] - t[k10]
        overshoot = max(0.0, max((yk - c[-1]) / delta for yk in y) * 100.0)
        band, basis = 0.02 * abs(delta), "step"
    else:
        rise, overshoot, band, basis = None, None, 0.02 * span, "range"
    outside = [k for k in range(len(t)) if abs(y[k] - c[-1]) > band]
    if not outside:
        settling = 0.0
    elif outside[-1] == len(t) - 1:
        settling = None
    else:
        settling = t[outside[-1] + 1] - t_ref
    return {"rise_time": rise, "overshoot_percent": overshoot, "settling_time": settling, "step": delta,
            "basis": basis}


def signals(T: int = 1500, seed: int = 3):
    """(t, y, c, t_ref) of 4 vehicles x 5 outputs: steps up and down (under- and overdamped, one never
    settling), a command out and back (range basis), a still command, one without a reference change."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) * 0.01
    y, c = np.zeros((4, 5, T)), np.zeros((4, 5, T))
    for i in range(4):
        for k in range(5):
            size = rng.uniform(-20, 20)
            zeta = rng.uniform(0.05, 1.5)
            wn = rng.uniform(0.5, 4)
            s = np.clip(t - 1.0, 0.0, None)
            if zeta < 1:
                wd = wn * math.sqrt(1 - zeta**2)
                resp = 1 - np.exp(-zeta * wn * s) * (np.cos(wd * s) + zeta * wn / wd * np.sin(wd * s))
            else:
                resp = 1 - np.exp(-wn * s / (2 * zeta)) * (1 + wn * s / (2 * zeta))
            c[i, k] = np.where(t >= 1.0, size, 0.0)
            y[i, k] = size * resp + rng.normal(0, 0.01, T)
    c[1, 2] = np.interp(t, [0, 2, 6, 8, 15], [0, 30, 30, 0.2, 0.2])  # out and back
    y[1, 2] = np.interp(t, [0, 3, 7, 10, 12, 15], [0, 30, 30, -1, 0.3, 0.2])
    c[2, 3] = 0.0  # never moves
    y[3, 1] = c[3, 1] * (1 + 0.1 * np.sin(3 * t))  # never settles
    t_ref = np.array([1.0, 1.0, 1.0, np.nan, 1.0])  # output 3: no reference change
    return t, y, c, t_ref


def test_step_responses_of_every_vehicle_and_output_equal_the_per_signal_definition():
    t, y, c, t_ref = signals()
    f = np.array([[180 / math.pi] * 5, [1.0] * 5, [2.0] * 5, [0.5] * 5])  # display factors, one row per vehicle
    got = step_responses(t, y, c, t_ref, f)
    bases = set()
    for i in range(4):
        for k in range(5):
            ref = step_reference(t, f[i, k] * y[i, k], f[i, k] * c[i, k], None if np.isnan(t_ref[k]) else t_ref[k])
            entry = got.entry((i, k))
            assert entry == ref, (i, k)  # bit for bit: the same floating-point operations
            bases.add(None if ref is None else (ref["basis"], ref["settling_time"] is None))
    assert bases >= {None, ("step", False), ("step", True), ("range", False)}


def test_step_responses_without_ticks_or_reference_change_are_none():
    t, y, c, _ = signals(T=1)
    assert all(step_responses(t, y, c, 1.0).entry((i, k)) is None for i in range(4) for k in range(5))
    t, y, c, _ = signals()
    assert step_responses(t, y, c, np.nan).entry((0, 0)) is None


def test_l2_norms_and_peaks_equal_the_per_signal_definition():
    t, y, c, _ = signals()
    t = t + 1e-4 * np.sin(t)  # uneven ticks
    e = c - y
    norms = l2_norms(e, t)
    assert norms.shape == (4, 5)
    for i in range(4):
        for k in range(5):
            assert norms[i, k] == math.sqrt(np.trapezoid(e[i, k] ** 2, t))  # bit for bit
    u = y.copy()
    u[0, 0, -1] = np.nan  # an aborted run's last row
    u[2, 4] = np.nan      # a mixed fleet's padding
    top = Inputs.of(np.moveaxis(u, -1, 0)).peak
    assert top[0, 0] == np.nanmax(np.abs(u[0, 0])) and np.isnan(top[2, 4])
    assert np.array_equal(top[1], np.abs(u[1]).max(axis=-1))
    lo, hi = extremes(u)
    assert lo[0, 0] == np.nanmin(u[0, 0]) and hi[3, 3] == u[3, 3].max() and np.isnan(lo[2, 4])


def test_input_use_and_effort_equal_their_definitions_on_saturated_inputs():
    exp = load_experiment(ELEVATION)
    vt = exp.vehicles[0].vtype
    lo, hi = (b[0] for b in vt.input_limits(vt.make_params([exp.vehicles[0].params])))
    hover = vt.trim(vt.make_params([exp.vehicles[0].params]))[1][0]
    T = 2000
    rng = np.random.default_rng(0)
    u = hover + rng.normal(0.0, 1.5, (T, exp.N, vt.m))
    u = np.clip(u, lo, hi)  # the truth plant saturates: some ticks at a limit
    u[-1, 2, :] = np.nan
    log = SimpleNamespace(t=np.arange(T) / 1000.0, u=u)
    saturated, use = input_use(exp, log)
    at_limit = ((u >= hi - 1e-9 * (1 + abs(hi) + abs(lo))) | (u <= lo + 1e-9 * (1 + abs(hi) + abs(lo)))).any(axis=(1, 2))
    assert saturated == at_limit.mean() and 0 < saturated < 1
    assert use == np.nanmax(np.abs(u - (hi + lo) / 2) / ((hi - lo) / 2)) == 1.0
    cols = effort_columns(exp, log)
    assert cols["effort_peak"] == np.nanmax(np.abs(u - hover))
    assert cols["effort_rms"] == pytest.approx(math.sqrt(np.nanmean((u - hover) ** 2)), rel=1e-13)
    quiet = np.clip(hover + rng.normal(0.0, 0.1, (T, exp.N, vt.m)), lo, hi)  # never at a limit
    assert input_use(exp, SimpleNamespace(t=log.t, u=quiet))[0] == 0.0


def test_a_command_is_nan_only_where_a_source_it_tracks_is():
    """An aborted run's last row with heli3 non-finite: heli1 (tracks r) and heli2 (tracks heli1) keep their
    commands and their step responses; the dense matrix product made every command NaN there."""
    exp = load_experiment(ELEVATION)
    T = 3000
    t = np.arange(T) / 1000.0
    r = np.zeros((T, 2))
    r[1000:, 0] = math.radians(10.0)
    z = np.broadcast_to(r[:, None, :], (T, 3, 2)).copy() * 0.999
    z[-1, 2, :] = np.nan
    c = commands(exp, r, z)
    assert np.isfinite(c[-1]).all()  # nobody tracks heli3
    u = np.zeros((T, 3, 2))
    log = SimpleNamespace(t=t, r=r, z=z, c=c, u=u, x=None, xi=None, status="aborted: non-finite state",
                          message="", meta={}, ascent=None)
    report = tracking_report(exp, "serial", log, run_metrics(exp, log))
    steps = [v["outputs"]["elevation"]["step_response"] for v in report["vehicles"]]
    assert steps[0]["basis"] == "step" and steps[0]["step"] == pytest.approx(10.0)
    assert steps[1]["basis"] == "step" and steps[1]["rise_time"] is not None
    assert math.isnan(report["errors"]["elevation"][2]) and math.isfinite(report["errors"]["elevation"][0])
