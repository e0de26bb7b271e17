"""Figures in the style of Liu & Nowotny Figures 4-8: every vehicle's outputs against its
command, the tracking errors, the inputs and the remaining attitude state (pitch for ``tandem3dof``).

Layout: one row per panel (no empty cells); the whole run on the left and, when the action is short
(:func:`action_window`), the same panels zoomed on it on the right ("transient"); a time axis under
each column; every line a legend entry, the legends right of the panels, never over data. Outputs
that are never excited (range below :data:`fleet.report.UNEXCITED` of the excited outputs' range) are
not drawn; dimensionless units read ``[-]``; fleets of more than ten vehicles get colours from a
colour map. A run that did not complete is marked where it stopped, its full reason printed under
the panels. Colours and line styles come from :mod:`fleet.style` (a strategy looks the same in every
figure).

Values: outputs are deviations from each vehicle's trim, except the outputs its type lists in
``absolute_outputs`` (the trim added back, as the type's paper plots them, e.g. Pallett's stand
altitude 0.75 -> 1.20 m; the axis label says ``absolute``). In a mixed fleet, vehicles whose output
has another unit than the leader's (or is absolute where the leader's is not) get their own y axis
(right), and so do their tracking errors when the unit differs (degrees left, metres right, with
the zeros of both axes at one height); legend entries then say ``(left axis)`` or ``(right axis)``.
Inputs get one panel per unit, with the vehicles' input limits (dotted; named in the legend when off
scale) and the spans where an input sits at a limit shaded; a panel whose inputs sit at very
different levels (one input's excursion below :data:`FLAT` of the panel's range, e.g. a stand's
collective 1.6 next to its tail rotor 7.5) shows deviations from the trim inputs, labelled
``- trim``. Inputs that coincide (V_f = V_b) are drawn once and named together; a noisy input
(:data:`NOISY`) is drawn as its mean with its min-max band behind. A take-off from rest
(``initial: rest``) is drawn dotted before t = 0 on a grey band, the experiment's clock starting at
the line at t = 0."""

from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .config.errors import UsageError  # noqa: E402
from .experiment import Experiment  # noqa: E402
from .report import UNEXCITED, commands  # noqa: E402
from .style import (  # noqa: E402
    COMMAND,
    INPUT_LINESTYLES,
    LIMIT,
    REFERENCE,
    STOP,
    strategy_style,
    vehicle_color,
)
from .units import display_factor  # noqa: E402

#: fleets larger than this get colours from a colour map and their legends outside the axes
MANY = 10
#: an input panel shows deviations from trim when some input's excursion is below this fraction of its range
FLAT = 0.05


def _color(i: int, n: int = 1):
    return plt.get_cmap("viridis")(i / max(n - 1, 1)) if n > MANY else vehicle_color(i)


def _input_color(i: int, j: int, n: int):
    """Vehicle i's colour for its input j, darker for every other input (V_b next to V_f), so that two
    inputs of one vehicle differ in shade as well as in line style."""
    rgb = np.array(matplotlib.colors.to_rgb(_color(i, n)))
    return tuple(rgb * (0.55 if j % 2 else 1.0))


def _unit(unit: str) -> str:
    """A unit for an axis label; dimensionless ('1', '') reads '-'."""
    return "-" if unit in ("1", "", "-") else unit


def _pair(exp: Experiment, i: int) -> str:
    """'e(heli1->heli2)': the error of vehicle i against what it tracks ('r' the reference)."""
    sources = ["r" if e.leader is None else exp.vehicles[e.leader].id for e in exp.edges if e.follower == i]
    return f"e({'+'.join(sources)}->{exp.vehicles[i].id})"


def _status(status: str, width: int = 70) -> str:
    """A run's status short enough for a title (an abort can name every rig's reason)."""
    return textwrap.shorten(status, width, placeholder=" ...")


def _legend_outside(ax, twin=None, many: bool = False) -> None:
    """The legend of a panel (and its twin right axis) to the right of the axes, never over data; with a
    twin, each entry says which axis its curve uses."""
    handles = [h for h in ax.get_lines() + [c for c in ax.collections if c.get_label()]
               if not h.get_label().startswith("_")]
    labels = [h.get_label() for h in handles]
    if twin is not None:
        right = [h for h in twin.get_lines() if not h.get_label().startswith("_")]
        labels = [lb if h.get_gid() == "marker" else f"{lb} (left axis)" for h, lb in zip(handles, labels)]
        labels += [f"{h.get_label()} (right axis)" for h in right]
        handles = handles + right
    if not handles:
        return
    ncol = max(1, -(-len(handles) // 16))
    ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.13 if twin is not None else 1.01, 1.0),
              borderaxespad=0.0, fontsize=6 if many else 7, ncol=ncol)


def _marker(line):
    """Tag a vertical marker line (stop, clock start): it belongs to no y axis."""
    line.set_gid("marker")
    return line


def _mark_stop(axes, log) -> None:
    """A vertical line where a run that did not complete stopped (its reason goes in the footnote)."""
    if log.completed or log.t.size == 0:
        return
    for n, ax in enumerate(axes):
        _marker(ax.axvline(log.t[-1], color=STOP, lw=1.2, ls="-", alpha=0.8,
                               label=f"run stopped (t = {log.t[-1]:.3f} s)" if n == 0 else "_stop"))


def _footnote(fig, log) -> None:
    """The full reason of a run that did not complete, wrapped, under the panels."""
    if log.completed:
        return
    fig.text(0.01, 0.005, textwrap.fill(f"{log.status}" + (f" - {log.message}" if log.message else ""), 180),
             fontsize=7, va="bottom", ha="left", color=STOP)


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


#: a run whose action (reference changes and errors above SETTLED of their peak) fills less than this
#: share of the run gets a second column zoomed on it
SHORT = 0.4
#: an error below this fraction of its peak counts as settled
SETTLED = 0.02
#: an input whose median distance to its mean (over TAU s, or 1/200 of a long run) exceeds this fraction
#: of the mean's range is noisy: it is drawn as its mean with its min-max band behind
NOISY = 0.05
TAU = 0.1
#: what ``fleet plot --what`` can pick
KINDS = ("outputs", "errors", "inputs", "states")


def run_figure(exp: Experiment, strategy: str, log, path: Path, what=None, window=None) -> Path:
    """Outputs vs commands, tracking errors, inputs and extra states of one run, saved as PNG."""
    return _save(build_run_figure(exp, strategy, log, what, window), path)


def compare_figure(exp: Experiment, logs: dict, channel: int, path: Path, window=None) -> Path:
    """One output of every vehicle under every strategy (overlay), saved as PNG."""
    return _save(build_compare_figure(exp, logs, channel, window), path)


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=110, bbox_inches="tight", format="png")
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


def action_window(exp: Experiment, logs) -> tuple[float, float] | None:
    """(t0, t1) s around where the runs' action is (reference changes, errors above :data:`SETTLED` of
    their peak), with margins; None when the action fills more than :data:`SHORT` of the run."""
    t0, t1, end = np.inf, -np.inf, 0.0
    for log in logs:
        if log.t.size < 3:
            continue
        end = max(end, float(log.t[-1]))
        c = commands(exp, log.r, log.z)
        for k in excited_channels(exp, logs):
            moved = np.nonzero(np.abs(log.r[:, k] - log.r[0, k]) > 1e-9 * max(_span(log.r[:, k]), 1e-300))[0]
            if moved.size:
                t0 = min(t0, float(log.t[moved[0]]))
                still = np.abs(log.r[:, k] - log.r[-1, k]) > 1e-9 * max(_span(log.r[:, k]), 1e-300)
                t1 = max(t1, float(log.t[np.nonzero(still)[0][-1]]) if still.any() else t0)
            e = np.abs(c[:, :, k] - log.z[:, :, k])
            peak = np.nanmax(e, axis=0)
            for i in np.nonzero(peak > 0)[0]:
                busy = np.nonzero(e[:, i] > SETTLED * peak[i])[0]
                if busy.size:
                    t0, t1 = min(t0, float(log.t[busy[0]])), max(t1, float(log.t[busy[-1]]))
    if not np.isfinite(t0) or t1 <= t0 or end <= 0:
        return None
    width = t1 - t0
    lo, hi = max(t0 - 0.15 * width, min(float(log.t[0]) for log in logs if log.t.size)), min(t1 + 0.25 * width, end)
    return (lo, hi) if hi - lo < SHORT * end else None


def _fit_y(ax, t0: float, t1: float) -> None:
    """Y limits of ``ax`` from its curves between t0 and t1 s (matplotlib scales to all the data; horizontal
    reference lines such as limits do not widen a zoomed view)."""
    lo, hi = np.inf, -np.inf
    for ln in ax.get_lines():
        if ln.get_gid() == "marker":
            continue
        x, y = (np.asarray(a, dtype=float) for a in ln.get_data())
        inside = (x >= t0) & (x <= t1) & np.isfinite(y)  # axhline's x is in axes coordinates: left out
        if inside.sum() > 1:
            lo, hi = min(lo, y[inside].min()), max(hi, y[inside].max())
    if np.isfinite(lo):
        pad = 0.06 * (hi - lo) if hi > lo else max(abs(hi), 1.0) * 0.05
        ax.set_ylim(lo - pad, hi + pad)


def _mean_window(t: np.ndarray) -> float:
    """Seconds over which a noisy input is averaged: :data:`TAU`, or 1/200 of a long run (an
    oscillation of a few hertz cannot be resolved on a 2-minute axis anyway: its band shows it)."""
    return max(TAU, float(t[-1] - t[0]) / 200.0) if t.size > 1 else TAU


def _smooth(t: np.ndarray, u: np.ndarray, seconds: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool] | None:
    """(mean, min, max) of u over windows of ``seconds`` and whether u is noisy (the median distance to
    its mean above :data:`NOISY` of the mean's range); None when the log is too short to average."""
    if t.size < 20:
        return None
    n = max(1, round(seconds / max(float(np.median(np.diff(t))), 1e-9)))
    if n < 3 or t.size < 4 * n:
        return None
    from numpy.lib.stride_tricks import sliding_window_view

    view = sliding_window_view(np.pad(u, (n // 2, n - 1 - n // 2), mode="edge"), n)
    mean = view.mean(axis=1)
    wiggle = float(np.nanmedian(np.abs(u - mean)))  # the median: a short sharp transient is no noise
    return mean, view.min(axis=1), view.max(axis=1), wiggle > NOISY * max(_span(mean), 1e-12)


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Two inputs that would be drawn on top of each other (equal to 1e-9 of their range)."""
    return bool(np.allclose(a, b, rtol=0.0, atol=1e-9 * max(_span(a), _span(b), 1e-12), equal_nan=True))


class _RunPanels:
    """The panels of one run's figure; each ``draw_*`` draws its panel into an axes (called once per
    column, so the transient view is the same drawing zoomed) and returns the twin right axis or None."""

    def __init__(self, exp: Experiment, strategy: str, log):
        self.exp, self.strategy, self.log = exp, strategy, log
        self.leader = exp.vehicles[0].vtype
        self.c = commands(exp, log.r, log.z)
        self.offset = output_offsets(exp)
        ascent = getattr(log, "ascent", None)
        self.ascent = ascent if ascent is not None and ascent.t.size else None
        self.many = exp.N > MANY

    def panels(self, what=None) -> list[tuple[str, object]]:
        """(kind, draw) for every panel to show, in order: outputs, errors, inputs, states."""
        shown = excited_channels(self.exp, [self.log])
        found = {"outputs": [lambda ax, k=k: self.draw_output(ax, k) for k in shown],
                 "errors": [lambda ax, k=k: self.draw_error(ax, k) for k in shown],
                 "inputs": [lambda ax, p=p: self.draw_inputs(ax, *p) for p in input_panels(self.exp, self.log)],
                 "states": [lambda ax, k=k: self.draw_state(ax, k) for k in self.extra_states(shown)]}
        return [(kind, draw) for kind in KINDS if not what or kind in what for draw in found[kind]]

    def extra_states(self, shown: list[int]) -> list[int]:
        """The leader's angle states that are no performance output and move (pitch of a tandem)."""
        log, lead = self.log, self.leader
        top = max(_span(display_factor(lead.outputs[k].unit)[0] * log.z[:, :, k]) for k in shown)
        return [k for k in lead.angle_states if k not in lead.output_states
                and _span(display_factor(lead.states[k].unit)[0] * log.x[:, :, k]) >= UNEXCITED * top > 0]

    def _twin(self, ax, label: str):
        twin = ax.twinx()
        twin.set_ylabel(label)
        return twin

    def draw_output(self, ax, k: int):
        exp, log, leader = self.exp, self.log, self.leader
        factor, lead_unit = display_factor(leader.outputs[k].unit)
        ax.plot(log.t, factor * (log.r[:, k] + self.offset[0, k]), label="reference r", **REFERENCE)
        twin = None
        for i, v in enumerate(exp.vehicles):
            f_i, unit_i = display_factor(v.vtype.outputs[k].unit)
            target = ax
            if _axis_key(v.vtype, k) != _axis_key(leader, k):  # mixed fleet: another unit (or absolute values
                twin = twin or self._twin(ax, _output_label(v.vtype, k, unit_i))  # next to deviations): right axis
                target = twin
            target.plot(log.t, f_i * (log.z[:, i, k] + self.offset[i, k]), color=_color(i, exp.N), lw=1.4, label=v.id)
            told = ~np.isnan(self.ascent.z[:, i, k]) if self.ascent is not None else None
            if told is not None and told.any():  # the take-off, before the clock started (its rows only)
                target.plot(self.ascent.t[told], f_i * (self.ascent.z[told, i, k] + self.offset[i, k]),
                            color=_color(i, exp.N),
                            lw=1.2, ls=":", label=f"{v.id} take-off")
        ax.set_ylabel(_output_label(leader, k, lead_unit))
        return twin

    def draw_error(self, ax, k: int):
        exp, log, leader = self.exp, self.log, self.leader
        lead_unit = display_factor(leader.outputs[k].unit)[1]
        serial = exp.topology_name == "serial"
        twin = None
        for i, v in enumerate(exp.vehicles):
            f_i, unit_i = display_factor(v.vtype.outputs[k].unit)
            pair = (f"e_{i + 1}" if i == 0 else f"e_{i}{i + 1}") if serial and exp.N <= 9 else _pair(exp, i)
            target = ax
            if unit_i != lead_unit:  # errors are deviations: only another unit needs its own (right) axis
                twin = twin or self._twin(ax, f"error: {v.vtype.outputs[k].name} [{_unit(unit_i)}]")
                target = twin
            target.plot(log.t, f_i * (self.c[:, i, k] - log.z[:, i, k]), color=_color(i, exp.N), lw=1.2, label=pair)
        ax.set_ylabel(f"error: {leader.outputs[k].name} [{_unit(lead_unit)}]")
        _marker(ax.axhline(0, color="0.6", lw=0.8, label="_zero"))
        if twin is not None:
            _align_zero(ax, twin)
        return twin

    def draw_inputs(self, ax, unit: str, members, trims):
        exp, log = self.exp, self.log
        saturated = np.zeros(log.t.shape, dtype=bool)
        seconds = _mean_window(log.t)
        smooth = {(i, j): _smooth(log.t, log.u[:, i, j], seconds) for i, j in members}
        noisy = {key for key, sm in smooth.items() if sm is not None and sm[3]}
        limits = set()
        for i, j in members:
            v = exp.vehicles[i]
            trim = trims[i, j] if trims is not None else 0.0
            u = log.u[:, i, j]
            name = v.vtype.inputs[j].name
            if any((i, jj) in members and _same(log.u[:, i, jj], u) for jj in range(j)):
                continue  # drawn with the first input it equals (V_f = V_b of a symmetric command)
            twins = [v.vtype.inputs[jj].name for jj in range(j + 1, len(v.vtype.inputs))
                     if (i, jj) in members and _same(log.u[:, i, jj], u)]
            label = f"{v.id} {' = '.join([name, *twins])}"
            style = {"color": _input_color(i, j, exp.N), "ls": INPUT_LINESTYLES[j % len(INPUT_LINESTYLES)]}
            if (i, j) not in noisy:
                ax.plot(log.t, u - trim, lw=1.0, label=label, **style)
            else:  # noise: the band of the raw input behind its mean, so that no vehicle hides another
                mean, lo, hi, _ = smooth[i, j]
                ax.fill_between(log.t, lo - trim, hi - trim, color=style["color"], alpha=0.15, lw=0,
                                label="_band")
                ax.plot(log.t, mean - trim, lw=1.3, label=f"{label} ({seconds:.2g} s mean)", **style)
            told = ~np.isnan(self.ascent.u[:, i, j]) if self.ascent is not None else None
            if told is not None and told.any():  # the take-off's rows (a bus run's rigs tell a thinned climb)
                ax.plot(self.ascent.t[told], self.ascent.u[told, i, j] - trim, color=style["color"], lw=0.8, ls=":",
                        label="_take-off")
            lo, hi = (float(a[0, j]) for a in v.vtype.input_limits(exp.param_array([i])))
            saturated |= (u <= lo + 1e-9 * max(abs(lo), 1.0)) | (u >= hi - 1e-9 * max(abs(hi), 1.0))
            if trims is None:
                limits.update((lo, hi))
        if noisy:
            ax.fill_between([], [], [], color="0.5", alpha=0.15, lw=0, label=f"raw input, min-max over {seconds:.2g} s")
        if limits:
            data = np.concatenate([log.u[:, i, j] for i, j in members])
            data = data[np.isfinite(data)]
            span = max(_span(data), 1e-9) if data.size else 0.0
            near = sorted(x for x in limits if not data.size or data.min() - 0.5 * span <= x <= data.max() + 0.5 * span)
            for n, x in enumerate(near):
                ax.axhline(x, label="input limit" if n == 0 else "_limit", **LIMIT)
            far = sorted(limits - set(near))
            if far:  # drawn they would flatten the inputs: named in the legend
                ax.plot([], [], label=f"limits {', '.join(f'{x:g}' for x in far)} {unit} (off scale)", **LIMIT)
        if saturated.any():
            ax.fill_between(log.t, 0, 1, where=saturated, transform=ax.get_xaxis_transform(), color=STOP,
                            alpha=0.15, lw=0, label="at an input limit")
        ax.set_ylabel(f"inputs - trim [{unit}]" if trims is not None else f"inputs [{unit}]")
        if trims is not None:
            ax.axhline(0, color="0.6", lw=0.8, label="_zero")
        return None

    def draw_state(self, ax, k: int):
        exp, log, leader = self.exp, self.log, self.leader
        factor, unit = display_factor(leader.states[k].unit)
        for i, v in enumerate(exp.vehicles):
            if v.vtype.name == leader.name:  # mixed fleets: the state exists for the leader's type only
                ax.plot(log.t, factor * log.x[:, i, k], color=_color(i, exp.N), lw=1.0, label=v.id)
        ax.set_ylabel(f"{leader.states[k].name} [{_unit(unit)}]")
        return None


def _layout(fig, rows: int, columns: int, many: bool):
    """Axes of equal width (fixed margins, room on the right for the legends outside)."""
    width = fig.get_figwidth()
    legend = 3.6 if many else 2.7  # in
    axes = fig.subplots(rows, columns, sharex="col", squeeze=False)
    fig.subplots_adjust(left=0.75 / width, right=1 - legend / width, wspace=0.16,
                        hspace=0.22, top=1 - 0.85 / fig.get_figheight(), bottom=0.75 / fig.get_figheight())
    return axes


def _column_titles(axes, window) -> None:
    """'whole run' and 'transient' over the two columns; 'window t0-t1 s' over a window's one column."""
    if window:
        axes[0, 0].set_title(f"window {window[0]:g} - {window[1]:g} s", fontsize=9)
    elif axes.shape[1] == 2:
        axes[0, 0].set_title("whole run", fontsize=9)
        axes[0, 1].set_title("transient", fontsize=9)


def _finish_columns(axes, twins: dict, window, zoom, log, ascent, many: bool) -> None:
    """Time labels, zoom, take-off shading, the stop of ``log`` (None: marked by the caller) and the
    legends (right of the last column)."""
    rows, columns = axes.shape
    for column in range(columns):
        axes[-1, column].set_xlabel("time [s]")
        view = window if (columns == 1 and window) else (zoom if column == 1 else None)
        for ax in axes[:, column]:
            ax.grid(True, alpha=0.3)
            if view is not None:
                ax.set_xlim(*view)
                for a in (ax, twins.get(ax)):
                    if a is not None:
                        _fit_y(a, *view)
                if twins.get(ax) is not None and ax.get_ylabel().startswith("error"):
                    _align_zero(ax, twins[ax])
    flat = list(axes.flat)
    if log is not None:
        _mark_stop(flat, log)
    if ascent is not None:  # the take-off shaded, the experiment's clock from the line at t = 0 on
        for n, ax in enumerate(flat):
            ax.axvspan(float(ascent.t[0]), 0.0, color="0.92", zorder=0, label="_take-off")
            _marker(ax.axvline(0.0, color="0.3", lw=0.9, ls="-.", label="clock starts (airborne)" if n == 0 else "_clock"))
    for row in range(rows):  # the right column repeats the left one's curves: its legend serves the row
        _legend_outside(axes[row, -1], twins.get(axes[row, -1]), many)


def build_run_figure(exp: Experiment, strategy: str, log, what=None, window=None):
    """The :func:`run_figure` as a matplotlib Figure: one row per panel (outputs, errors, inputs, other
    states; ``what`` picks kinds of :data:`KINDS`), the whole run on the left and, when the action is
    short (:func:`action_window`), the same panels zoomed on it on the right; ``window`` (t0, t1) s
    draws one column zoomed on that window instead."""
    runs = _RunPanels(exp, strategy, log)
    panels = runs.panels(what)
    if not panels:
        raise UsageError(f"nothing to draw: this run has no moving {' or '.join(what or KINDS)} panel")
    zoom = None if window else action_window(exp, [log])
    columns = 2 if zoom else 1
    fig = plt.figure(figsize=(16.5 if columns == 2 else 11.5, 2.3 * len(panels) + 1.3))
    axes = _layout(fig, len(panels), columns, runs.many)
    twins = {}
    for row, (_, draw) in enumerate(panels):
        for column in range(columns):
            twin = draw(axes[row, column])
            if twin is not None:
                twins[axes[row, column]] = twin
    _column_titles(axes, window)
    _finish_columns(axes, twins, window, zoom, log, runs.ascent, runs.many)
    fig.suptitle(f"{exp.name} - {strategy} ({_status(log.status.split(':')[0], 40)})")
    _footnote(fig, log)
    return fig


def _axis_key(vtype, k: int) -> tuple[str, bool]:
    """What output k of a vehicle type can share a y axis with: its display unit and whether it is absolute."""
    return display_factor(vtype.outputs[k].unit)[1], vtype.outputs[k].name in vtype.absolute_outputs


def _output_label(vtype, k: int, unit: str) -> str:
    """'altitude [m]', or 'altitude (absolute) [m]' for an output the type plots with its trim added."""
    sig = vtype.outputs[k]
    return f"{sig.name}{' (absolute)' if sig.name in vtype.absolute_outputs else ''} [{_unit(unit)}]"


def build_compare_figure(exp: Experiment, logs: dict, channel: int, window=None):
    """One output of every vehicle under every strategy (overlay, each strategy in its
    :mod:`fleet.style`), one row per vehicle; the grey line is the command each vehicle tracked in
    the first strategy's run. A short transient gets a zoomed second column, as in the run figure."""
    leader = exp.vehicles[0].vtype
    name = exp.channels[channel]
    many = exp.N > MANY
    first = next(iter(logs))
    offset = output_offsets(exp)
    zoom = None if window else action_window(exp, list(logs.values()))
    columns = 2 if zoom else 1
    fig = plt.figure(figsize=(16.5 if columns == 2 else 11.5, (1.4 if many else 2.2) * exp.N + 1.3))
    axes = _layout(fig, exp.N, columns, many)
    for i, v in enumerate(exp.vehicles):
        signal = v.vtype.outputs[channel]
        factor, unit = display_factor(signal.unit)
        for ax in axes[i]:
            for s, (strategy, log) in enumerate(logs.items()):
                if s == 0 and signal.unit == leader.outputs[channel].unit:
                    ax.plot(log.t, factor * (log.r[:, channel] + offset[i, channel]), label="reference r",
                            **{**REFERENCE, "ls": "-.", "lw": 1.0})
                ax.plot(log.t, factor * (log.z[:, i, channel] + offset[i, channel]), lw=1.5, label=strategy,
                        **strategy_style(strategy).kwargs())
                if i > 0 and s == 0:
                    c = commands(exp, log.r, log.z)
                    ax.plot(log.t, factor * (c[:, i, channel] + offset[i, channel]), label=f"command ({first} run)",
                            **COMMAND)
                if not log.completed and log.t.size:
                    _marker(ax.axvline(log.t[-1], color=strategy_style(strategy).color, lw=1.0, alpha=0.8,
                                       label=f"{strategy} stopped (t = {log.t[-1]:.3f} s)"))
            ax.set_ylabel(f"{v.id}\n{_output_label(v.vtype, channel, unit)}", fontsize=7 if many else None)
    _column_titles(axes, window)
    _finish_columns(axes, {}, window, zoom, None, None, many)
    fig.suptitle(f"{exp.name}: {name} of every vehicle, strategies overlaid")
    stopped = [f"{s}: {log.status}" + (f" - {log.message}" if log.message else "") for s, log in logs.items()
               if not log.completed]
    if stopped:
        fig.text(0.01, 0.005, textwrap.fill("; ".join(stopped), 180), fontsize=7, va="bottom", color=STOP)
    return fig
