"""Step metrics of the reports against python-control's step_info and a second-order system's
analytic values."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from fleet.report import l2, step_metrics


@pytest.mark.parametrize("zeta, wn", [(0.3, 2.0), (0.5, 1.0), (0.7, 5.0), (1.2, 3.0)])
def test_step_metrics_equal_control_step_info(zeta, wn):
    sys = control.tf([wn**2], [1, 2 * zeta * wn, wn**2])
    t = np.linspace(0, 20 / (zeta * wn), 200_001)
    resp = control.step_response(sys, t)
    y = np.squeeze(resp.outputs)
    ours = step_metrics(t, y, np.where(t > 0, 1.0, 0.0), 0.0)
    ref = control.step_info(sys, t, final_output=1.0)
    dt = t[1] - t[0]
    assert ours["rise_time"] == pytest.approx(ref["RiseTime"], abs=2 * dt)
    assert ours["overshoot_percent"] == pytest.approx(ref["Overshoot"], abs=1e-3)
    assert ours["settling_time"] == pytest.approx(ref["SettlingTime"], abs=2 * dt)
    if zeta < 1:  # the analytic overshoot of an underdamped second-order system
        assert ours["overshoot_percent"] == pytest.approx(100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)),
                                                          rel=1e-4)
    else:
        assert ours["overshoot_percent"] == pytest.approx(0.0, abs=1e-9)


def test_first_order_analytic_rise_and_settling():
    tau = 0.5
    t = np.linspace(0, 10, 100_001)
    y = 1 - np.exp(-t / tau)
    m = step_metrics(t, y, np.where(t > 0, 1.0, 0.0), 0.0)
    assert m["rise_time"] == pytest.approx(tau * math.log(9), abs=1e-3)  # 10-90 %: tau ln 9
    assert m["settling_time"] == pytest.approx(tau * math.log(50), abs=1e-3)  # 2 %: tau ln 50
    assert m["overshoot_percent"] == 0.0


def test_a_response_still_outside_the_band_at_the_end_has_no_settling_time():
    t = np.linspace(0, 5, 5001)
    y = 1 - np.exp(-0.2 * t) * np.cos(3 * t)
    assert step_metrics(t, y, np.where(t > 0, 1.0, 0.0), 0.0)["settling_time"] is None


def test_l2_norm_of_a_known_signal():
    t = np.linspace(0, 2 * math.pi, 200_001)
    assert l2(np.sin(t), t) == pytest.approx(math.sqrt(math.pi), rel=1e-9)


def test_a_command_that_returns_is_judged_on_its_range():
    """Waypoints out and back (net change 0.02 of a 30 deg range): no step, a band of 2 % of the range."""
    t = np.linspace(0.0, 60.0, 6001)
    c = np.interp(t, [0, 5, 20, 25, 60], [0.0, 30.0, 30.0, 0.02, 0.02])
    y = np.interp(t, [0, 7, 22, 29, 40, 60], [0.0, 30.0, 30.0, -1.0, 0.3, 0.02])
    m = step_metrics(t, y, c, 0.0)
    assert m["basis"] == "range" and m["rise_time"] is None and m["overshoot_percent"] is None
    # band: |y - 0.02| <= 0.02 * 30 = 0.6 deg, last entered at y = -0.58 on the rise from -1.0 (t = 29) to 0.3 (t = 40)
    enter = np.interp(-0.58, [-1.0, 0.3], [29.0, 40.0])
    assert m["settling_time"] == pytest.approx(enter, abs=0.011)
    assert step_metrics(t, y, np.where(t > 0, 30.0, 0.0), 0.0)["basis"] == "step"
