"""python-control interop: every design model and closed loop is a ``control.StateSpace``, checked
against python-control's own ``lqr``/``dlqr`` (the gains helilab designs) and ``step_info`` (the step
metrics of helilab's reports on a noise-free linear flight of the same design)."""

from __future__ import annotations

from pathlib import Path

import control
import numpy as np
import pytest
import yaml

from fleet.experiment import load_experiment
from fleet.pipeline import design_strategies, prepare, run_strategy

ROOT = Path(__file__).resolve().parents[1]
PERIOD = 0.001  # s, the experiment's control period


def liu_fleet(tmp_path: Path, sample_period: float | None):
    """Liu & Nowotny's three helicopters, elevation step at t = 1 s, linear plant without saturation or noise."""
    doc = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())
    doc["plant"] = {"model": "linear", "saturation": False}
    doc["design"]["sample_period"] = sample_period
    doc["run"]["duration"] = 12.0
    doc["outputs"] = {"figures": False}
    path = tmp_path / "liu_linear.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    exp = load_experiment(path)
    return exp, prepare(exp)


def test_a_vehicle_linearisation_is_a_statespace_with_named_signals(tmp_path):
    _, prep = liu_fleet(tmp_path, None)
    model = prep.models[0]
    ss = model.to_statespace()
    assert isinstance(ss, control.StateSpace) and ss.isctime()
    np.testing.assert_array_equal(ss.A, model.A)
    np.testing.assert_array_equal(ss.B, model.B)
    np.testing.assert_array_equal(ss.C, model.H)
    assert ss.input_labels == ["V_f", "V_b"] and ss.output_labels == ["elevation", "travel"]
    # Liu & Nowotny Table 2: eps'' = 0.398 (V_f + V_b), theta'' = 2.44 (V_f - V_b), lambda'' = -0.524 theta
    assert ss.B[3] == pytest.approx([0.398, 0.398], abs=5e-4)
    assert ss.B[4] == pytest.approx([2.44, -2.44], abs=5e-3)
    assert ss.A[5, 1] == pytest.approx(-0.524, abs=5e-4)


@pytest.mark.parametrize("sample_period", [None, PERIOD], ids=["continuous", "discrete"])
def test_the_centralized_gain_is_python_controls_lqr_on_the_augmented_statespace(tmp_path, sample_period):
    exp, prep = liu_fleet(tmp_path, sample_period)
    design = design_strategies(exp, prep, ["centralized"])["centralized"]
    ss = design.system.to_statespace()
    m = design.system.m
    assert ss.ninputs == m + design.system.p and ss.input_labels[:2] == ["heli1_V_f", "heli1_V_b"]
    assert ss.dt == (sample_period or 0)
    plant = ss[:, :m]  # the inputs u only
    lqr = control.dlqr if sample_period else control.lqr
    # method scipy: python-control's slycot path leaves a relative Riccati residual of 1e-7 on this
    # ill-conditioned discrete problem (cond P ~ 2e5), i.e. gains 3e-5 off; scipy's and helilab's are ~1e-15
    K, _, poles = lqr(plant, design.Q, design.R, method="scipy")
    scale = np.abs(design.K).max()
    np.testing.assert_allclose(K, design.K, rtol=0, atol=1e-8 * scale)
    ours = control.poles(design.closed_loop())
    assert len(ours) == len(poles) == design.system.n
    assert max(np.abs(poles - z).min() for z in ours) < 1e-6 * np.abs(poles).max()


def test_step_info_of_the_closed_loop_equals_the_report_of_a_linear_flight(tmp_path):
    """A design discrete at the control period is what the simulator flies (ZOH, linear plant): the
    closed loop's step_info and the report's step metrics agree to a control period."""
    exp, prep = liu_fleet(tmp_path, PERIOD)
    closed = design_strategies(exp, prep, ["centralized"])["centralized"].closed_loop()
    assert closed.dt == PERIOD and closed.input_labels == ["r[0]", "r[1]"]
    # integral action: every elevation follows the elevation reference with unit DC gain, travel not at all
    gain = control.dcgain(closed)
    for v in ("heli1", "heli2", "heli3"):
        k = closed.output_labels.index(f"{v}_elevation")
        assert gain[k, 0] == pytest.approx(1.0, abs=1e-9)
        assert gain[closed.output_labels.index(f"{v}_travel"), 0] == pytest.approx(0.0, abs=1e-9)
    _, report = run_strategy(exp, prep, "centralized", progress=False)
    assert report["status"] == "completed"
    T = np.arange(0.0, 11.0 + PERIOD / 2, PERIOD)
    for vehicle in report["vehicles"]:
        ours = vehicle["outputs"]["elevation"]["step_response"]
        info = control.step_info(closed[f"{vehicle['id']}_elevation", "r[0]"], T=T)
        assert ours["rise_time"] == pytest.approx(info["RiseTime"], abs=1.01 * PERIOD)
        assert ours["settling_time"] == pytest.approx(info["SettlingTime"], abs=1.01 * PERIOD)
        assert ours["overshoot_percent"] == pytest.approx(info["Overshoot"], abs=1e-3)
        assert 0.3 < info["RiseTime"] < 0.5 and 2.0 < info["Overshoot"] < 15.0  # the paper's fast elevation loops
