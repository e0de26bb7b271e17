"""Figures of sweeps and tuning studies (PNG, matplotlib Agg), in the strategies' colours of
:mod:`fleet.style`; every axis a quantity and a unit (:func:`parameter_label`, :func:`column_label`)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..style import STRATEGIES, strategy_style
from .write import atomic

#: plant keys' units (see :data:`fleet.sweep.spec.PLANT_KEYS`)
PLANT_UNITS = {"delay": "s", "motor_lag": "s", "seed": "-", "encoder_counts": "counts/rev", "input_resolution": "V"}


def parameter_label(name: str, par, exp) -> str:
    """An axis label for swept parameter ``name`` (its :class:`~fleet.sweep.spec.Parameter` ``par``):
    the quantity and its unit, e.g. ``delay: plant.delay [s]``, ``K_f: factor on params.K_f [-]``."""
    from ..units import display_factor

    head, _, rest = par.target.partition(".")
    if par.relative:
        return f"{name}: factor on {par.target} [-]"
    unit = "-"
    if head in ("params", "design_params"):
        spec = next((q for q in exp.vehicles[0].vtype.parameters if q.name == rest), None)
        unit = spec.unit if spec is not None else "-"
    elif head == "plant":
        unit = PLANT_UNITS.get(rest, "-")
    elif head == "friction":
        unit = "V"
    elif head == "reference":
        channel = rest.split("[", 1)[0]
        if channel in exp.channels:
            unit = display_factor(exp.vehicles[0].vtype.outputs[exp.channels.index(channel)].unit)[1]
    elif head == "noise":
        state = next((s for s in exp.vehicles[0].vtype.states if s.name == rest), None)
        unit = display_factor(state.unit)[1] if state is not None else "-"
    return f"{name}: {par.target} [{'-' if unit in ('1', '') else unit}]"


def column_label(column: str, unit: str) -> str:
    """``followers.elevation`` -> ``L2 error, followers' sum: elevation [deg*s^0.5]`` (the table's columns)."""
    who, _, output = column.partition(".")
    whose = {"followers": "followers' sum", "total": "fleet's sum", "leader": "leader"}.get(who, who)
    return f"L2 error, {whose}: {output} [{unit}]" if output else f"{column} [{unit}]"


def _strategies(rows: list[dict]) -> list[str]:
    """The strategies in ``rows``: the built-in ones in their order, then the others as they come."""
    seen = list(dict.fromkeys(r["strategy"] for r in rows))
    return [s for s in STRATEGIES if s in seen] + [s for s in seen if s not in STRATEGIES]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path, keep: bool = False):
    """Write ``fig`` to ``path`` (temporary name, renamed); returns the path, or the figure with ``keep``."""
    atomic(path, lambda tmp: fig.savefig(tmp, dpi=120, format="png", bbox_inches="tight"))
    if keep:
        return fig
    _plt().close(fig)
    return path


def error_distributions(rows: list[dict], column: str, unit: str, path: Path, keep: bool = False):
    """Histogram-like violin of ``column`` per strategy (completed runs), with the share of failed runs."""
    plt = _plt()
    strategies = _strategies(rows)
    fig, ax = plt.subplots(figsize=(7, 4.2), layout="constrained")
    data, labels = [], []
    for s in strategies:
        mine = [r for r in rows if r["strategy"] == s]
        values = [r[column] for r in mine if r["status"] == "completed" and math.isfinite(r[column])]
        failed = len(mine) - len(values)
        data.append(values or [np.nan])
        labels.append(f"{s}\n{len(values)} runs" + (f", {failed} failed" if failed else ""))
    pos = np.arange(len(strategies))
    finite = [d for d in data if np.isfinite(d).any()]
    if finite and max(len(d) for d in finite) > 2:
        parts = ax.violinplot([d if np.isfinite(d).any() else [0.0] for d in data], pos, showmedians=True)
        for body, s in zip(parts["bodies"], strategies):
            body.set_facecolor(strategy_style(s).color)
            body.set_alpha(0.35)
        for key in ("cmedians", "cmins", "cmaxes", "cbars"):  # median and range lines in each strategy's colour
            parts[key].set_color([strategy_style(s).color for s in strategies])
    for k, (d, s) in enumerate(zip(data, strategies)):
        jitter = np.random.default_rng(k).uniform(-0.08, 0.08, len(d))
        ax.plot(pos[k] + jitter, d, "o", ms=3, color=strategy_style(s).color, alpha=0.7)
    ax.set_xticks(pos, labels)
    ax.set_xlabel("strategy")
    ax.set_ylabel(column_label(column, unit))
    ax.set_title(f"{column}: distribution over the sweep's scenarios")
    ax.grid(axis="y", alpha=0.3)
    return _save(fig, path, keep)


def error_vs_parameter(rows: list[dict], parameter: str, column: str, unit: str, path: Path,
                       xlabel: str | None = None, keep: bool = False):
    """``column`` against one swept parameter (axis label ``xlabel``, see :func:`parameter_label`), one
    colour per strategy; failed runs marked at the bottom."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.2), layout="constrained")
    for s in _strategies(rows):
        color = strategy_style(s).color
        mine = sorted((r for r in rows if r["strategy"] == s), key=lambda r: r[parameter])
        if not mine:
            continue
        ok = [r for r in mine if r["status"] == "completed" and math.isfinite(r[column])]
        bad = [r for r in mine if r not in ok]
        x = np.array([r[parameter] for r in ok], dtype=float)
        y = np.array([r[column] for r in ok], dtype=float)
        ax.plot(x, y, "o", ms=3.5, color=color, alpha=0.6, label=s)
        levels = np.unique(x)
        if 1 < levels.size <= 30:  # a grid: the median over the other parameters at each value
            ax.plot(levels, [np.median(y[x == v]) for v in levels], "-", color=color, lw=1.5,
                    label=f"{s}: median")
        if bad:
            ax.plot([r[parameter] for r in bad], [0.0] * len(bad), "x", color=color, ms=7,
                    label=f"{s}: aborted / invalid (drawn at 0)")
    ax.set_xlabel(xlabel or f"{parameter} [-]")
    ax.set_ylabel(column_label(column, unit))
    ax.set_title(f"{column} against {parameter}")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    return _save(fig, path, keep)


def convergence_figure(studies: dict, penalty: float, path: Path, ylabel: str = "objective [deg*s^0.5]",
                       keep: bool = False):
    """Objective of every trial (feasible dots; infeasible crosses in their own strip above a dashed line,
    inside the axes) and best-so-far, per study; whole trial numbers on the x axis."""
    plt = _plt()
    from matplotlib.ticker import MaxNLocator

    fig, axes = plt.subplots(len(studies), 1, figsize=(8.5, 2.8 * len(studies) + 0.4), squeeze=False,
                             layout="constrained")
    for ax, (name, study) in zip(axes[:, 0], studies.items()):
        trials = [t for t in study.trials if t.value is not None]
        ok = [(t.number, t.value) for t in trials if t.value < penalty]
        bad = [t.number for t in trials if t.value >= penalty]
        lo, hi = 0.0, 1.0
        if ok:
            n, v = zip(*ok)
            ax.plot(n, v, ".", color=strategy_style(name).color, ms=4, alpha=0.5, label="feasible trial")
            best = np.minimum.accumulate(np.array(v))
            last = trials[-1].number
            ax.step(list(n) + [last], list(best) + [best[-1]], where="post", color="k", lw=1.5,
                    label=f"best so far ({best[-1]:.4g})")
            pad = 0.06 * (max(v) - min(v)) or 0.05 * max(abs(min(v)), 1e-12)
            lo, hi = min(v) - pad, max(v) + pad  # every feasible trial below the infeasible strip
            start = next((t for t in trials if t.user_attrs.get("start")), None)
            if start is not None and start.value < penalty:
                ax.axhline(start.value, color="tab:red", ls="--", lw=1, label=f"start ({start.value:.4g})")
        strip = 0.18 * (hi - lo)  # infeasible trials get a strip of their own above the feasible range
        ax.set_ylim(lo, hi + (strip if bad else 0.0))
        if bad:
            ax.axhline(hi, color="0.5", ls="--", lw=0.8, label="_strip")
            ax.plot(bad, [hi + 0.5 * strip] * len(bad), "x", color="tab:gray", ms=4, alpha=0.7,
                    label=f"infeasible ({len(bad)}; above the dashed line)")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_title(f"{name}: objective per trial")
        ax.set_xlabel("trial number [-]")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    return _save(fig, path, keep)
