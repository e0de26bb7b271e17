"""Figures a person would rather look at than read: a time axis under every
panel column, a legend entry for every line, no panel for outputs that never move, [-] for
dimensionless units, a colour map and outside legends for large fleets, the abort marked; inputs
of other units or very different levels on their own axes or as deviations from trim, and
absolute values where the vehicle's paper plots them."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
import pytest
import yaml

from fleet.experiment import load_experiment
from fleet.pipeline import prepare, run_strategy
from fleet.plots import (
    build_compare_figure,
    build_run_figure,
    excited_channels,
    input_panels,
    output_offsets,
)

ROOT = Path(__file__).resolve().parents[1]


def flown(path: Path, duration: float, strategies=("serial",)) -> tuple:
    exp = load_experiment(path)
    exp.run.duration = duration
    prep = prepare(exp)
    return exp, {name: run_strategy(exp, prep, name, progress=False)[0] for name in strategies}


def check_axes(fig) -> None:
    axes = [ax for ax in fig.axes if ax.get_visible()]
    columns = {}
    for ax in axes:
        columns.setdefault(round(ax.get_position().x0, 2), []).append(ax)
    for column in columns.values():
        lowest = min(ax.get_position().y0 for ax in column)
        assert "time [s]" in [ax.get_xlabel() for ax in column if ax.get_position().y0 == lowest]
    legends = {t.get_text().removesuffix(" (left axis)").removesuffix(" (right axis)")
               for ax in axes if ax.get_legend() for t in ax.get_legend().get_texts()}
    for ax in axes:
        drawn = [ln for ln in ax.get_lines() if not ln.get_label().startswith("_")]
        unlabelled = [ln for ln in ax.get_lines() if ln.get_label().startswith("_") and len(ln.get_xdata()) > 2]
        assert not unlabelled, ax.get_ylabel()
        if ax.get_legend() is None and drawn:  # a twin y axis or the whole-run column: legend on its sibling
            assert {ln.get_label() for ln in drawn} <= legends, ax.get_ylabel()


def assert_legends_beside_data(fig) -> None:
    """No legend overlaps any axes that holds data (legends sit outside, right of the panels)."""
    fig.canvas.draw()
    boxes = [ax.get_window_extent() for ax in fig.axes if ax.get_visible() and ax.has_data()]
    for ax in fig.axes:
        if ax.get_legend() is not None:
            box = ax.get_legend().get_window_extent()
            assert not any(box.overlaps(b) for b in boxes), ax.get_ylabel()


@pytest.fixture(scope="module")
def mixed():
    return flown(ROOT / "experiments" / "mixed_fleet_elevation.yaml", 12.0, ("serial", "centralized"))


def test_run_figure_of_a_mixed_fleet(mixed):
    exp, logs = mixed
    fig = build_run_figure(exp, "serial", logs["serial"])
    check_axes(fig)
    labels = [ax.get_ylabel() for ax in fig.axes]
    # volts and the stands' dimensionless collectives get a panel each (not one axis "[-, V]"); the
    # stands' u1 (about 1.6) and u2 (about 7.5) barely move against their gap: deviations from trim
    assert "inputs [V]" in labels and "inputs - trim [-]" in labels and "inputs [-, V]" not in labels
    panel = next(ax for ax in fig.axes if ax.get_ylabel() == "inputs - trim [-]")
    assert max(abs(y) for ln in panel.get_lines() for y in ln.get_ydata()) < 0.5
    # the stands' altitude (m, absolute: about 2.15 m) on its own right-hand axis next to the heli's deg
    twin = next(ax for ax in fig.axes if ax.get_ylabel() == "altitude (absolute) [m]")
    stand = next(ln for ln in twin.get_lines() if ln.get_label() == "stand1")
    assert 2.0 < np.mean(stand.get_ydata()) < 2.5
    errors = [t.get_text() for ax in fig.axes for t in (ax.get_legend().get_texts() if ax.get_legend() else [])]
    assert "e(heli->stand1) (right axis)" in errors and "e(r->heli) (left axis)" in errors
    plt.close(fig)


def test_errors_of_different_units_get_their_own_axes(mixed):
    """The heli's elevation error (deg) and the stands' altitude errors (m) on one axis made the
    metres look flat (a 10 deg step against centimetres): each unit gets its own axis, zeros aligned."""
    exp, logs = mixed
    fig = build_run_figure(exp, "serial", logs["serial"])
    check_axes(fig)
    left = next(ax for ax in fig.axes if ax.get_ylabel() == "error: elevation [deg]")
    right = next(ax for ax in fig.axes if ax.get_ylabel() == "error: altitude [m]")
    assert right.get_position().bounds == pytest.approx(left.get_position().bounds)  # a twin of that panel
    drawn = {ax: {ln.get_label(): ln for ln in ax.get_lines() if not ln.get_label().startswith("_")}
             for ax in (left, right)}
    assert set(drawn[left]) == {"e(r->heli)"} and set(drawn[right]) == {"e(heli->stand1)", "e(stand1->stand2)"}
    for ax in (left, right):  # every error fills a visible part of its own axis
        lo, hi = ax.get_ylim()
        assert max(np.ptp(ln.get_ydata()) for ln in drawn[ax].values()) > 0.3 * (hi - lo), ax.get_ylabel()
    (l_lo, l_hi), (r_lo, r_hi) = left.get_ylim(), right.get_ylim()
    assert -l_lo / (l_hi - l_lo) == pytest.approx(-r_lo / (r_hi - r_lo))  # one zero line for both
    legend = {t.get_text() for t in left.get_legend().get_texts()}  # one legend saying which axis each uses
    assert {"e(r->heli) (left axis)", "e(heli->stand1) (right axis)", "e(stand1->stand2) (right axis)"} <= legend
    plt.close(fig)


def test_compare_figure_labels_the_command_line(mixed):
    exp, logs = mixed
    fig = build_compare_figure(exp, logs, 0)
    check_axes(fig)
    assert "command (serial run)" in [t.get_text() for t in fig.axes[1].get_legend().get_texts()]
    plt.close(fig)


def test_unexcited_outputs_are_not_drawn():
    exp, logs = flown(ROOT / "experiments" / "liu2006_elevation_step.yaml", 3.0)
    log = logs["serial"]
    assert np.abs(log.z[:, :, 1]).max() < 1e-9  # travel: numerically zero
    assert excited_channels(exp, [log]) == [0]
    fig = build_run_figure(exp, "serial", log)
    labels = [ax.get_ylabel() for ax in fig.axes if ax.get_visible()]
    assert not any("travel" in lb for lb in labels) and not any("pitch" in lb for lb in labels)
    check_axes(fig)
    plt.close(fig)


def test_large_fleet_and_abort(tmp_path):
    doc = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())
    doc["fleet"] = [{"id": f"heli{i + 1}", "type": "tandem3dof", "params": "tandem3dof-liu2006"} for i in range(12)]
    doc["design"]["strategies"] = {"serial": None}
    path = tmp_path / "twelve.yaml"
    path.write_text(yaml.safe_dump(doc))
    exp, logs = flown(path, 2.0)
    log = logs["serial"]
    keep = log.t.size // 2
    aborted = dataclasses.replace(log, t=log.t[:keep], r=log.r[:keep], z=log.z[:keep], c=log.c[:keep], x=log.x[:keep],
                                  u=log.u[:keep], xi=log.xi[:keep], status="aborted: runaway state at t = 1.000 s")
    fig = build_run_figure(exp, "serial", aborted)
    check_axes(fig)
    ax = fig.axes[0]
    colours = {tuple(np.round(ln.get_color(), 3)) for ln in ax.get_lines()[1:13]}
    assert len(colours) == 12  # a colour map, not tab10 repeating
    legend = ax.get_legend()
    assert legend.get_bbox_to_anchor().x0 > ax.get_window_extent().x1 - 1  # outside the axes
    assert "e(heli9->heli10)" in [t.get_text() for t in fig.axes[1].get_legend().get_texts()]
    marks = [ln for ln in ax.get_lines() if ln.get_label() == "run stopped (t = 0.999 s)"]
    assert len(marks) == 1 and marks[0].get_xdata()[0] == pytest.approx(aborted.t[-1])
    assert any(aborted.status in t.get_text() for t in fig.texts)  # the reason in the footnote
    plt.close(fig)


def test_stand_altitude_is_absolute_and_inputs_are_split_by_level():
    """Pallett & Ahmad plot the stand's height 0.75 -> 1.20 m; Dzul et al.'s collectives u1 ~ 1.6 and
    u2 ~ 7.5 share a unit but not a level, so they are drawn as deviations from the trim inputs."""
    exp, logs = flown(ROOT / "experiments" / "pallett_height_step.yaml", 8.0, ("own",))
    log = logs["own"]
    assert output_offsets(exp)[:, 0] == pytest.approx([0.75, 0.75])
    fig = build_run_figure(exp, "own", log)
    check_axes(fig)
    ax = next(a for a in fig.axes if a.get_ylabel() == "altitude (absolute) [m]")
    ref = next(ln for ln in ax.get_lines() if ln.get_label() == "reference r").get_ydata()
    assert ref[0] == pytest.approx(0.75) and ref[-1] == pytest.approx(1.20)
    lq = next(ln for ln in ax.get_lines() if ln.get_label() == "lq").get_ydata()
    assert lq[0] == pytest.approx(0.75, abs=1e-6) and abs(lq[-1] - 1.20) < 0.02
    plt.close(fig)

    exp, logs = flown(ROOT / "experiments" / "dzul2003_adaptive_altitude.yaml", 3.0, ("own",))
    (unit, members, trims), = input_panels(exp, logs["own"])
    assert unit == "-" and trims is not None
    assert trims[0] == pytest.approx(exp.vehicles[0].vtype.trim(exp.param_array([0]))[1][0])
    fig = build_run_figure(exp, "own", logs["own"])
    check_axes(fig)
    panel = next(a for a in fig.axes if a.get_ylabel() == "inputs - trim [-]")
    assert max(abs(y) for ln in panel.get_lines() for y in ln.get_ydata()) < 0.05  # starts at hover
    plt.close(fig)


def test_inputs_of_one_level_stay_absolute():
    exp, logs = flown(ROOT / "experiments" / "liu2006_elevation_step.yaml", 3.0)
    panels = input_panels(exp, logs["serial"])
    assert [(unit, trims is None) for unit, _, trims in panels] == [("V", True)]
    assert not output_offsets(exp).any()  # Liu & Nowotny plot deviations (elevation from 0)


def test_a_long_abort_reason_does_not_take_over_the_figure():
    """A watchdog abort names every rig's reason (over 200 characters): title and legend get it shortened."""
    exp, logs = flown(ROOT / "experiments" / "liu2006_elevation_step.yaml", 0.5)
    log = logs["serial"]
    reason = "; ".join(f"rig heli{i}: ABORTED: watchdog: no fresh command for 3 periods (6 ms)" for i in (1, 2, 3))
    aborted = dataclasses.replace(log, status=f"aborted: {reason}")
    fig = build_run_figure(exp, "serial", aborted)
    check_axes(fig)
    assert fig._suptitle.get_text() == "liu2006_elevation_step - serial (aborted)"
    labels = [t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()]
    assert not any("watchdog" in lb for lb in labels)  # the legend stays short and beside the data
    assert any("rig heli3: ABORTED: watchdog" in t.get_text().replace("\n", " ") for t in fig.texts)
    width = fig.get_window_extent().width
    assert all(ax.get_window_extent().width > 0.25 * width for ax in fig.axes if ax.get_visible())
    assert_legends_beside_data(fig)
    plt.close(fig)


@pytest.fixture(scope="module")
def step():
    return flown(ROOT / "experiments" / "liu2006_elevation_step.yaml", 20.0, ("serial", "centralized"))


def test_elevation_step_has_no_empty_panel_and_a_transient_view(step):
    """The pitch panel was dropped and left a hole; the 20 s axis hid a 1-4 s transient."""
    exp, logs = step
    fig = build_run_figure(exp, "serial", logs["serial"])
    check_axes(fig)
    assert all(ax.has_data() for ax in fig.axes)  # no empty panel
    widths = sorted({round(np.diff(ax.get_xlim())[0], 3) for ax in fig.axes})
    assert widths[0] < 5.0 and widths[-1] >= 20.0  # a transient column next to the whole run
    zoomed = [ax for ax in fig.axes if np.diff(ax.get_xlim())[0] < 5.0]
    assert all(ax.get_xlim()[0] < 1.0 < ax.get_xlim()[1] for ax in zoomed)  # the step at t = 1 s inside
    assert_legends_beside_data(fig)
    plt.close(fig)


def test_inputs_that_coincide_are_named_together_and_limits_drawn(step):
    exp, logs = step
    fig = build_run_figure(exp, "serial", logs["serial"])
    labels = {t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()}
    assert "heli1 V_f = V_b" in labels and "heli1 V_b" not in labels
    assert "input limit" in labels or any(lb.startswith("limits") for lb in labels)
    plt.close(fig)


def test_a_noisy_input_is_drawn_as_its_mean_with_the_band_behind(step):
    exp, logs = step
    log = logs["serial"]
    noisy = dataclasses.replace(log, u=log.u + np.random.default_rng(1).normal(0.0, 0.5, log.u.shape))
    fig = build_run_figure(exp, "serial", noisy, what=["inputs"])
    ax = fig.axes[0]
    means = [ln for ln in ax.get_lines() if ln.get_label().endswith("(0.1 s mean)")]
    assert len(means) == 6 and all(np.std(np.diff(ln.get_ydata())) < 0.2 for ln in means)
    bands = [c for c in ax.collections if c.get_label() == "_band"]
    assert len(bands) == 6 and all(b.get_zorder() <= min(ln.get_zorder() for ln in means) for b in bands)
    plt.close(fig)


def test_saturation_is_marked(step):
    exp, logs = step
    log = logs["serial"]
    clipped = dataclasses.replace(log, u=np.clip(log.u * 3, -5.0, 5.0))  # peaks of 12 V held at 5 V
    fig = build_run_figure(exp, "serial", clipped, what=["inputs"])
    labels = {t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()}
    assert "at an input limit" in labels
    plt.close(fig)


def test_mixed_fleet_panels_have_equal_widths(mixed):
    exp, logs = mixed
    fig = build_run_figure(exp, "serial", logs["serial"])
    fig.canvas.draw()
    widths = {round(ax.get_position().width, 4) for ax in fig.axes}
    assert len(widths) == 1
    assert_legends_beside_data(fig)
    plt.close(fig)


def test_a_strategy_has_one_colour_and_line_style_everywhere(step, tmp_path):
    from fleet.style import strategy_style
    from fleet.sweep.figures import error_vs_parameter

    exp, logs = step
    fig = build_compare_figure(exp, logs, 0)
    check_axes(fig)
    for name in ("serial", "centralized"):
        line = next(ln for ln in fig.axes[0].get_lines() if ln.get_label() == name)
        assert matplotlib.colors.to_hex(line.get_color()) == strategy_style(name).color
        assert line.get_linestyle() == strategy_style(name).linestyle
    assert_legends_beside_data(fig)
    plt.close(fig)
    rows = [{"strategy": s, "status": "completed", "step": v, "followers.elevation": v * (2 if s == "serial" else 1)}
            for s in ("serial", "centralized") for v in (5.0, 10.0, 15.0)]
    fig = error_vs_parameter(rows, "step", "followers.elevation", "deg*s^0.5", tmp_path / "x.png", keep=True)
    ax = fig.axes[0]
    for name in ("serial", "centralized"):
        line = next(ln for ln in ax.get_lines() if ln.get_label() == name)
        assert matplotlib.colors.to_hex(line.get_color()) == strategy_style(name).color


def test_the_dashboard_reads_the_same_colours():
    from fleet.style import style_json

    assert (ROOT / "fleet" / "dashboard" / "static" / "style.json").read_text() == style_json()


def test_sweep_axes_name_a_quantity_and_a_unit(tmp_path):
    from fleet.experiment import load_experiment
    from fleet.sweep.figures import column_label, parameter_label
    from fleet.sweep.spec import Parameter

    exp = load_experiment(ROOT / "experiments" / "liu2006_elevation_step.yaml")
    assert parameter_label("step", Parameter(target="reference.elevation[0].step.magnitude", values=[5.0]), exp) \
        == "step: reference.elevation[0].step.magnitude [deg]"
    assert parameter_label("delay", Parameter(target="plant.delay", values=[0.0]), exp) == "delay: plant.delay [s]"
    assert parameter_label("K_f", Parameter(target="params.K_f", values=[1.0], relative=True), exp) \
        == "K_f: factor on params.K_f [-]"
    assert parameter_label("m", Parameter(target="params.m_h", values=[1.0]), exp) == "m: params.m_h [kg]"
    assert column_label("followers.elevation", "deg*s^0.5") == "L2 error, followers' sum: elevation [deg*s^0.5]"


class _Trial:
    def __init__(self, number, value, start=False):
        self.number, self.value, self.user_attrs = number, value, {"start": start}


class _Study:
    def __init__(self, values):
        self.trials = [_Trial(n, v, n == 0) for n, v in enumerate(values)]


def test_convergence_keeps_infeasible_trials_inside_and_counts_whole_trials(tmp_path):
    from fleet.sweep.figures import convergence_figure

    fig = convergence_figure({"serial": _Study([3.0, 2.5, 1e6, 2.0, 1e6] + [2.1] * 20 + [40.0])}, 1e5,
                             tmp_path / "c.png", keep=True)
    ax = fig.axes[0]
    hi = ax.get_ylim()[1]
    crosses = next(ln for ln in ax.get_lines() if ln.get_label().startswith("infeasible"))
    best = max(y for ln in ax.get_lines() if ln is not crosses and ln.get_gid() is None for y in ln.get_ydata())
    assert all(best < y < hi for y in crosses.get_ydata())  # above the feasible ones, not on the edge
    fig.canvas.draw()
    ticks = [t for t in ax.get_xticks() if ax.get_xlim()[0] <= t <= ax.get_xlim()[1]]
    assert all(float(t).is_integer() for t in ticks)
    assert "[" in ax.get_ylabel() and "[" in ax.get_xlabel()
    assert_legends_beside_data(fig)
    plt.close(fig)


def test_two_inputs_of_one_vehicle_differ_in_shade_and_style(step):
    exp, logs = step
    log = logs["serial"]
    apart = dataclasses.replace(log, u=log.u + np.array([0.0, 0.3])[None, None, :])  # V_b 0.3 V above V_f
    fig = build_run_figure(exp, "serial", apart, what=["inputs"])
    lines = {ln.get_label(): ln for ln in fig.axes[0].get_lines()}
    front, back = lines["heli1 V_f"], lines["heli1 V_b"]
    assert front.get_color() != back.get_color() and front.get_linestyle() != back.get_linestyle()
    plt.close(fig)


def test_a_sharp_transient_is_not_taken_for_noise():
    """Pallett's stand kicks its tail rotor by 80 us for a few ticks: drawn as it is, not as a mean."""
    exp, logs = flown(ROOT / "experiments" / "pallett_height_step.yaml", 4.0, ("own",))
    fig = build_run_figure(exp, "own", logs["own"], what=["inputs"])
    labels = [ln.get_label() for ln in fig.axes[0].get_lines()]
    assert "pole_placement u_tc" in labels  # the kick drawn raw (u_th, dithering by 1 us on 3 us, as a mean)
    plt.close(fig)


def test_violin_lines_take_their_strategy_colour(tmp_path):
    from fleet.style import strategy_style
    from fleet.sweep.figures import error_distributions

    rows = [{"strategy": s, "status": "completed", "followers.elevation": v + (3 if s == "serial" else 0)}
            for s in ("serial", "centralized") for v in (1.0, 2.0, 3.0, 4.0)]
    fig = error_distributions(rows, "followers.elevation", "deg*s^0.5", tmp_path / "e.png", keep=True)
    from matplotlib.collections import LineCollection

    want = [strategy_style("serial").color, strategy_style("centralized").color]
    lines = [c for c in fig.axes[0].collections if isinstance(c, LineCollection)]
    assert len(lines) == 4 and all([matplotlib.colors.to_hex(c) for c in lc.get_colors()] == want for lc in lines)
    plt.close(fig)


def test_a_run_interrupted_before_its_first_tick_still_gets_its_figure(step):
    """A bus run stopped before tick 0 has a log of 0 rows: its figure is drawn (limits included), not a
    numpy error on an empty array."""
    from fleet.sim.harness import empty_log

    exp, _ = step
    fig = build_run_figure(exp, "serial", empty_log(exp, "interrupted before tick 0", "nothing was flown"))
    labels = [text.get_text() for ax in fig.axes if ax.get_legend() for text in ax.get_legend().get_texts()]
    assert "input limit" in labels or any("off scale" in label for label in labels), labels
    plt.close(fig)
