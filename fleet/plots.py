"""Figures in the style of Liu & Nowotny Figures 4-8: every vehicle's outputs against its
command, the inputs and the remaining attitude state (pitch for ``tandem3dof``).

Every panel column has a time axis and every line a legend entry; outputs that are never
excited (range below :data:`UNEXCITED` of the excited outputs' range) are not drawn; dimensionless
units read ``[-]``; fleets of more than ten vehicles get colours from a colour map and legends
outside the axes; a run that did not complete is marked where it stopped."""

from __future__ import annotations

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


def _mark_stop(axes, log) -> None:
    """A vertical line where a run that did not complete stopped, labelled with its status (once)."""
    if log.completed or log.t.size == 0:
        return
    for n, ax in enumerate(axes):
        ax.axvline(log.t[-1], color="red", lw=1.2, ls="-", alpha=0.8, label=log.status if n == 0 else None)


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


def _channel_label(exp: Experiment, k: int) -> str:
    """'elevation [deg]', or 'elevation [deg] / altitude [m]' for mixed fleets."""
    seen = []
    for v in exp.vehicles:
        sig = v.vtype.outputs[k]
        text = f"{sig.name} [{_unit(display_factor(sig.unit)[1])}]"
        if text not in seen:
            seen.append(text)
    return " / ".join(seen)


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


def build_run_figure(exp: Experiment, strategy: str, log):
    """The :func:`run_figure` as a matplotlib Figure."""
    leader = exp.vehicles[0].vtype
    shown = excited_channels(exp, [log])
    extra = [k for k in leader.angle_states if k not in leader.output_states]
    rows = len(shown) + 1
    many = exp.N > MANY
    fig, axes = plt.subplots(rows, 2, figsize=(14 if many else 12, 2.6 * rows), sharex=True, squeeze=False)
    c = commands(exp, log.r, log.z)
    serial = exp.topology_name == "serial"
    for row, k in enumerate(shown):
        factor = display_factor(leader.outputs[k].unit)[0]
        ax, ax_e = axes[row]
        ax.plot(log.t, factor * log.r[:, k], color="black", ls="--", lw=1.2, label="reference r")
        for i, v in enumerate(exp.vehicles):
            f_i = display_factor(v.vtype.outputs[k].unit)[0]
            ax.plot(log.t, f_i * log.z[:, i, k], color=_color(i, exp.N), lw=1.4, label=v.id)
            pair = (f"e_{i + 1}" if i == 0 else f"e_{i}{i + 1}") if serial and exp.N <= 9 else _pair(exp, i)
            ax_e.plot(log.t, f_i * (c[:, i, k] - log.z[:, i, k]), color=_color(i, exp.N), lw=1.2, label=pair)
        label = _channel_label(exp, k)
        ax.set_ylabel(label)
        ax_e.set_ylabel(f"error: {label}")
        ax_e.axhline(0, color="0.6", lw=0.8)
    ax_u = axes[-1, 0]
    for i, v in enumerate(exp.vehicles):
        for j, sig in enumerate(v.vtype.inputs):
            ax_u.plot(log.t, log.u[:, i, j], color=_color(i, exp.N), lw=1.0, ls="-" if j == 0 else "--",
                      label=f"{v.id} {sig.name}")
    ax_u.set_ylabel("inputs [" + ", ".join(sorted({_unit(s.unit) for v in exp.vehicles for s in v.vtype.inputs})) + "]")
    ax_x = axes[-1, 1]
    if extra and _span(display_factor(leader.states[extra[0]].unit)[0] * log.x[:, :, extra[0]]) >= \
            UNEXCITED * max(_span(display_factor(leader.outputs[k].unit)[0] * log.z[:, :, k]) for k in shown):
        k = extra[0]
        factor, unit = display_factor(leader.states[k].unit)
        for i, v in enumerate(exp.vehicles):
            if v.vtype.name == leader.name:  # mixed fleets: the state exists for the leader's type only
                ax_x.plot(log.t, factor * log.x[:, i, k], color=_color(i, exp.N), lw=1.0, label=v.id)
        ax_x.set_ylabel(f"{leader.states[k].name} [{_unit(unit)}]")
        bottom = [ax_u, ax_x]
    else:
        ax_x.set_visible(False)
        bottom = [ax_u, axes[-2, 1]]
        bottom[1].xaxis.set_tick_params(labelbottom=True)
    visible = [ax for ax in axes.flat if ax.get_visible()]
    _mark_stop(visible, log)
    for ax in bottom:
        ax.set_xlabel("time [s]")
    for ax in visible:
        ax.grid(True, alpha=0.3)
        _legend(ax, len(ax.get_lines()), many, fontsize=7 if ax is ax_u else 8)
    fig.suptitle(f"{exp.name} - {strategy} ({log.status})")
    return fig


def build_compare_figure(exp: Experiment, logs: dict, channel: int):
    """One output of every vehicle under every strategy (overlay), one panel per vehicle; the grey
    line is the command each vehicle tracked in the first strategy's run."""
    leader = exp.vehicles[0].vtype
    name = exp.channels[channel]
    many = exp.N > MANY
    fig, axes = plt.subplots(exp.N, 1, figsize=(12 if many else 10, (1.4 if many else 2.3) * exp.N + 0.6),
                             sharex=True, squeeze=False)
    first = next(iter(logs))
    for i, v in enumerate(exp.vehicles):
        ax = axes[i, 0]
        signal = v.vtype.outputs[channel]
        factor, unit = display_factor(signal.unit)
        for s, (strategy, log) in enumerate(logs.items()):
            if s == 0 and signal.unit == leader.outputs[channel].unit:
                ax.plot(log.t, factor * log.r[:, channel], color="black", lw=1.0, ls="-.", label="reference r")
            ax.plot(log.t, factor * log.z[:, i, channel], color=COLORS[s % len(COLORS)],
                    ls=STRATEGY_STYLE.get(strategy, "-"), lw=1.5, label=strategy)
            if i > 0 and s == 0:
                c = commands(exp, log.r, log.z)
                ax.plot(log.t, factor * c[:, i, channel], color="0.5", lw=0.8, label=f"command ({first} run)")
            if not log.completed and log.t.size:
                ax.axvline(log.t[-1], color=COLORS[s % len(COLORS)], lw=1.0, alpha=0.8,
                           label=f"{strategy}: {log.status}")
        ax.set_ylabel(f"{v.id}\n{signal.name} [{_unit(unit)}]", fontsize=7 if many else None)
        ax.grid(True, alpha=0.3)
        if i < 2 or not many:  # every distinct line appears in the first two panels' legends
            _legend(ax, len(ax.get_lines()), many)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(f"{exp.name}: {name} of every vehicle, strategies overlaid")
    return fig
