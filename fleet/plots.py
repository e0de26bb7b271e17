"""Figures in the style of Liu & Nowotny Figures 4-8: every vehicle's outputs against its
command, the inputs and the remaining attitude state (pitch for ``tandem3dof``).

Every panel column has a time axis and every line a legend entry; outputs that are never
excited (range below :data:`UNEXCITED` of the excited outputs' range) are not drawn; dimensionless
units read ``[-]``; fleets of more than ten vehicles get colours from a colour map and legends
outside the axes; a run that did not complete is marked where it stopped.

Values: outputs are deviations from each vehicle's trim, except the outputs its type lists in
``absolute_outputs`` (the trim added back, as the type's paper plots them, e.g. Pallett's stand
altitude 0.75 -> 1.20 m; the axis label says ``absolute``). In a mixed fleet, vehicles whose output
has another unit than the leader's (or is absolute where the leader's is not) get their own y axis
(right), and so do their tracking errors when the unit differs (degrees left, metres right, with
the zeros of both axes at one height). Inputs get one panel per unit; a panel whose inputs sit at very different levels (one input's excursion below :data:`FLAT` of the
panel's range, e.g. a stand's collective 1.6 next to its tail rotor 7.5) shows deviations from
the trim inputs, labelled ``- trim``. A take-off from rest (``initial: rest``) is drawn dotted before
t = 0 on a grey band, the experiment's clock starting at the line at t = 0."""

from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .experiment import Experiment  # noqa: E402
from .report import commands  # noqa: E402
from .units import display_factor  # noqa: E402

import numpy as np  # noqa: E402

COLORS = plt.get_cmap("tab10").colors
STRATEGY_STYLE = {"serial": ":", "decentralized": "--", "centralized": "-"}
#: an output whose range stays below this fraction of the largest excited output's range is not drawn
UNEXCITED = 1e-6
#: fleets larger than this get colours from a colour map and their legends outside the axes
MANY = 10
#: an input panel shows deviations from trim when some input's excursion is below this fraction of its range
FLAT = 0.05


def _color(i: int, n: int = 1):
    return plt.get_cmap("viridis")(i / max(n - 1, 1)) if n > MANY else COLORS[i % len(COLORS)]


def _unit(unit: str) -> str:
    """A unit for an axis label; dimensionless ('1', '') reads '-'."""
    return "-" if unit in ("1", "", "-") else unit


def _pair(exp: Experiment, i: int) -> str:
    """'e(heli1->heli2)': the error of vehicle i against what it tracks ('r' the reference)."""
    sources = ["r" if e.leader is None else exp.vehicles[e.leader].id for e in exp.edges if e.follower == i]
    return f"e({'+'.join(sources)}->{exp.vehicles[i].id})"


def _legend(ax, n_lines: int, many: bool, fontsize: float = 8) -> None:
    """Legend inside the axes, or to its right for large fleets."""
    if not ax.get_legend_handles_labels()[0]:
        return
    if many:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=6, ncol=max(1, -(-n_lines // 16)),
                  borderaxespad=0.0)
    else:
        ax.legend(loc="best", fontsize=fontsize, ncol=2 if n_lines > 3 else 1)


def _status(status: str, width: int = 70) -> str:
    """A run's status short enough for a title or a legend entry (an abort can name every rig's reason)."""
    return textwrap.shorten(status, width, placeholder=" ...")


def _mark_stop(axes, log) -> None:
    """A vertical line where a run that did not complete stopped, labelled with its status (once)."""
    if log.completed or log.t.size == 0:
        return
    for n, ax in enumerate(axes):
        ax.axvline(log.t[-1], color="red", lw=1.2, ls="-", alpha=0.8, label=_status(log.status) if n == 0 else None)


def _span(values: np.ndarray) -> float:
    finite = values[np.isfinite(values)]
    return float(finite.max() - finite.min()) if finite.size else 0.0


def excited_channels(exp: Experiment, logs) -> list[int]:
    """Indices of the performance outputs that move (reference or any vehicle) in any of ``logs``."""
    spans = np.zeros(len(exp.channels))
    for log in logs:
        for k in range(len(exp.channels)):
            spans[k] = max(spans[k], _span(log.r[:, k]), *(_span(log.z[:, i, k]) for i in range(exp.N)))
    top = spans.max() if spans.size else 0.0
    return [k for k in range(len(exp.channels)) if top > 0 and spans[k] >= UNEXCITED * top] or [0]


def _align_zero(*axes) -> None:
    """Set the y limits of axes that share a panel (a left and a twin right axis) so that their zeros
    lie at the same height and one zero line serves both; every axis still shows all its data."""
    lims = [ax.get_ylim() for ax in axes]
    below = [max(-lo, 0.0) / max(hi - lo, 1e-300) for lo, hi in lims]
    above = [max(hi, 0.0) / max(hi - lo, 1e-300) for lo, hi in lims]
    fl, fu = max(below), max(above)
    for ax, (lo, hi) in zip(axes, lims):
        scale = max(max(-lo, 0.0) / fl if fl > 0 else 0.0, max(hi, 0.0) / fu if fu > 0 else 0.0)
        if scale > 0:
            ax.set_ylim(-fl * scale, fu * scale)


def run_figure(exp: Experiment, strategy: str, log, path: Path) -> Path:
    """Outputs vs commands, tracking errors, inputs and extra states of one run, saved as PNG."""
    return _save(build_run_figure(exp, strategy, log), path)


def compare_figure(exp: Experiment, logs: dict, channel: int, path: Path) -> Path:
    """One output of every vehicle under every strategy (overlay), saved as PNG."""
    return _save(build_compare_figure(exp, logs, channel), path)


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def output_offsets(exp: Experiment) -> np.ndarray:
    """(N, p) SI offsets added to the logged deviations for display: the trim value of each output
    its vehicle type plots absolute (``VehicleType.absolute_outputs``), else 0."""
    out = np.zeros((exp.N, len(exp.channels)))
    for i, v in enumerate(exp.vehicles):
        if v.vtype.absolute_outputs:
            x0 = v.vtype.trim(exp.param_array([i]))[0][0]
            for k, sig in enumerate(v.vtype.outputs):
                if sig.name in v.vtype.absolute_outputs:
                    out[i, k] = x0[v.vtype.output_states[k]]
    return out


def input_panels(exp: Experiment, log) -> list[tuple[str, list[tuple[int, int]], np.ndarray | None]]:
    """Input panels: (unit, [(vehicle, input)], trim inputs to subtract (N, m) or None), one per unit."""
    groups: dict[str, list[tuple[int, int]]] = {}
    for i, v in enumerate(exp.vehicles):
        for j, sig in enumerate(v.vtype.inputs):
            groups.setdefault(_unit(sig.unit), []).append((i, j))
    panels = []
    for unit, members in groups.items():
        whole = _span(np.concatenate([log.u[:, i, j] for i, j in members])) if log.t.size else 0.0
        moving = [span for span in (_span(log.u[:, i, j]) for i, j in members) if span > 0.0]
        trims = None
        if moving and min(moving) < FLAT * whole:
            trims = np.full(log.u.shape[1:], np.nan)
            for i in {i for i, _ in members}:
                trims[i, :len(exp.vehicles[i].vtype.inputs)] = exp.vehicles[i].vtype.trim(exp.param_array([i]))[1][0]
        panels.append((unit, members, trims))
    return panels


def build_run_figure(exp: Experiment, strategy: str, log):
    """The :func:`run_figure` as a matplotlib Figure."""
    leader = exp.vehicles[0].vtype
    shown = excited_channels(exp, [log])
    extra = [k for k in leader.angle_states if k not in leader.output_states]
    panels = input_panels(exp, log)
    rows = len(shown) + len(panels)
    many = exp.N > MANY
    mixed = len({(k, _axis_key(v.vtype, k)) for v in exp.vehicles for k in shown}) > len(shown)
    fig, axes = plt.subplots(rows, 2, figsize=(14 if many or mixed else 12, 2.6 * rows), sharex=True, squeeze=False)
    c = commands(exp, log.r, log.z)
    offset = output_offsets(exp)
    serial = exp.topology_name == "serial"
    ascent = getattr(log, "ascent", None)
    ascent = ascent if ascent is not None and ascent.t.size else None
    twins = {}
    for row, k in enumerate(shown):
        factor, lead_unit = display_factor(leader.outputs[k].unit)
        ax, ax_e = axes[row]
        ax.plot(log.t, factor * (log.r[:, k] + offset[0, k]), color="black", ls="--", lw=1.2, label="reference r")
        for i, v in enumerate(exp.vehicles):
            f_i, unit_i = display_factor(v.vtype.outputs[k].unit)
            target = ax
            if _axis_key(v.vtype, k) != _axis_key(leader, k):  # mixed fleet: another unit (or absolute
                # values next to deviations) gets its own (right) axis
                if ax not in twins:
                    twins[ax] = ax.twinx()
                    twins[ax].set_ylabel(_output_label(v.vtype, k, unit_i))
                target = twins[ax]
            target.plot(log.t, f_i * (log.z[:, i, k] + offset[i, k]), color=_color(i, exp.N), lw=1.4, label=v.id)
            pair = (f"e_{i + 1}" if i == 0 else f"e_{i}{i + 1}") if serial and exp.N <= 9 else _pair(exp, i)
            target_e = ax_e
            if unit_i != lead_unit:  # errors are deviations: only another unit needs its own (right) axis
                if ax_e not in twins:
                    twins[ax_e] = ax_e.twinx()
                    twins[ax_e].set_ylabel(f"error: {v.vtype.outputs[k].name} [{_unit(unit_i)}]")
                target_e = twins[ax_e]
            target_e.plot(log.t, f_i * (c[:, i, k] - log.z[:, i, k]), color=_color(i, exp.N), lw=1.2, label=pair)
            told = ~np.isnan(ascent.z[:, i, k]) if ascent is not None else None
            if told is not None and told.any():  # the take-off, before the clock started (its rows only)
                target.plot(ascent.t[told], f_i * (ascent.z[told, i, k] + offset[i, k]), color=_color(i, exp.N),
                            lw=1.2, ls=":", label=f"{v.id} take-off")
        ax.set_ylabel(_output_label(leader, k, lead_unit))
        ax_e.set_ylabel(f"error: {leader.outputs[k].name} [{_unit(lead_unit)}]")
        ax_e.axhline(0, color="0.6", lw=0.8, label="_zero")
        if ax_e in twins:
            _align_zero(ax_e, twins[ax_e])
    for n, (unit, members, trims) in enumerate(panels):
        ax_u = axes[len(shown) + n, 0]
        for i, j in members:
            v = exp.vehicles[i]
            u = log.u[:, i, j] - (trims[i, j] if trims is not None else 0.0)
            ax_u.plot(log.t, u, color=_color(i, exp.N), lw=1.0, ls="-" if j == 0 else "--",
                      label=f"{v.id} {v.vtype.inputs[j].name}")
            told = ~np.isnan(ascent.u[:, i, j]) if ascent is not None else None
            if told is not None and told.any():
                ax_u.plot(ascent.t[told], ascent.u[told, i, j] - (trims[i, j] if trims is not None else 0.0),
                          color=_color(i, exp.N), lw=0.8, ls=":", label="_take-off")
        ax_u.set_ylabel(f"inputs - trim [{unit}]" if trims is not None else f"inputs [{unit}]")
        if trims is not None:
            ax_u.axhline(0, color="0.6", lw=0.8)
    ax_x = axes[len(shown), 1]
    if extra and _span(display_factor(leader.states[extra[0]].unit)[0] * log.x[:, :, extra[0]]) >= \
            UNEXCITED * max(_span(display_factor(leader.outputs[k].unit)[0] * log.z[:, :, k]) for k in shown):
        k = extra[0]
        factor, unit = display_factor(leader.states[k].unit)
        for i, v in enumerate(exp.vehicles):
            if v.vtype.name == leader.name:  # mixed fleets: the state exists for the leader's type only
                ax_x.plot(log.t, factor * log.x[:, i, k], color=_color(i, exp.N), lw=1.0, label=v.id)
        ax_x.set_ylabel(f"{leader.states[k].name} [{_unit(unit)}]")
    else:
        ax_x.set_visible(False)
    for ax in axes[len(shown) + 1:, 1]:
        ax.set_visible(False)
    visible = [ax for ax in axes.flat if ax.get_visible()]
    _mark_stop(visible, log)
    if ascent is not None:  # the take-off shaded, the experiment's clock from the line at t = 0 on
        for n, ax in enumerate(visible):
            ax.axvspan(float(ascent.t[0]), 0.0, color="0.92", zorder=0, label="_take-off")
            ax.axvline(0.0, color="0.3", lw=0.9, ls="-.", label="clock starts (airborne)" if n == 0 else "_clock")
    for column in range(2):  # a time axis under the lowest visible panel of each column
        bottom = [ax for ax in axes[:, column] if ax.get_visible()][-1]
        bottom.set_xlabel("time [s]")
        bottom.xaxis.set_tick_params(labelbottom=True)
    for ax in visible:
        ax.grid(True, alpha=0.3)
        if ax in twins:  # one legend for both y axes
            lines = [ln for ln in ax.get_lines() + twins[ax].get_lines() if not ln.get_label().startswith("_")]
            ax.legend(lines, [ln.get_label() for ln in lines], loc="best", fontsize=8, ncol=2 if len(lines) > 3 else 1)
        else:
            _legend(ax, len(ax.get_lines()), many, fontsize=7 if ax in axes[len(shown):, 0] else 8)
    fig.suptitle(f"{exp.name} - {strategy} ({_status(log.status)})")
    return fig


def _axis_key(vtype, k: int) -> tuple[str, bool]:
    """What output k of a vehicle type can share a y axis with: its display unit and whether it is absolute."""
    return display_factor(vtype.outputs[k].unit)[1], vtype.outputs[k].name in vtype.absolute_outputs


def _output_label(vtype, k: int, unit: str) -> str:
    """'altitude [m]', or 'altitude (absolute) [m]' for an output the type plots with its trim added."""
    sig = vtype.outputs[k]
    return f"{sig.name}{' (absolute)' if sig.name in vtype.absolute_outputs else ''} [{_unit(unit)}]"


def build_compare_figure(exp: Experiment, logs: dict, channel: int):
    """One output of every vehicle under every strategy (overlay), one panel per vehicle; the grey
    line is the command each vehicle tracked in the first strategy's run."""
    leader = exp.vehicles[0].vtype
    name = exp.channels[channel]
    many = exp.N > MANY
    fig, axes = plt.subplots(exp.N, 1, figsize=(12 if many else 10, (1.4 if many else 2.3) * exp.N + 0.6),
                             sharex=True, squeeze=False)
    first = next(iter(logs))
    offset = output_offsets(exp)
    for i, v in enumerate(exp.vehicles):
        ax = axes[i, 0]
        signal = v.vtype.outputs[channel]
        factor, unit = display_factor(signal.unit)
        for s, (strategy, log) in enumerate(logs.items()):
            if s == 0 and signal.unit == leader.outputs[channel].unit:
                ax.plot(log.t, factor * (log.r[:, channel] + offset[i, channel]), color="black", lw=1.0, ls="-.",
                        label="reference r")
            ax.plot(log.t, factor * (log.z[:, i, channel] + offset[i, channel]), color=COLORS[s % len(COLORS)],
                    ls=STRATEGY_STYLE.get(strategy, "-"), lw=1.5, label=strategy)
            if i > 0 and s == 0:
                c = commands(exp, log.r, log.z)
                ax.plot(log.t, factor * (c[:, i, channel] + offset[i, channel]), color="0.5", lw=0.8,
                        label=f"command ({first} run)")
            if not log.completed and log.t.size:
                ax.axvline(log.t[-1], color=COLORS[s % len(COLORS)], lw=1.0, alpha=0.8,
                           label=f"{strategy}: {_status(log.status)}")
        ax.set_ylabel(f"{v.id}\n{_output_label(v.vtype, channel, unit)}", fontsize=7 if many else None)
        ax.grid(True, alpha=0.3)
        if i < 2 or not many:  # every distinct line appears in the first two panels' legends
            _legend(ax, len(ax.get_lines()), many)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(f"{exp.name}: {name} of every vehicle, strategies overlaid")
    return fig
