"""Figures of sweeps and tuning studies (PNG, matplotlib Agg)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .write import atomic

STRATEGY_COLORS = {"serial": "tab:red", "decentralized": "tab:orange", "centralized": "tab:blue", "own": "tab:green"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    atomic(path, lambda tmp: fig.savefig(tmp, dpi=120, format="png"))
    _plt().close(fig)
    return path


def error_distributions(rows: list[dict], column: str, unit: str, path: Path) -> Path:
    """Histogram-like violin of ``column`` per strategy (completed runs), with the share of failed runs."""
    plt = _plt()
    strategies = [s for s in STRATEGY_COLORS if any(r["strategy"] == s for r in rows)]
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
            body.set_facecolor(STRATEGY_COLORS[s])
            body.set_alpha(0.35)
    for k, (d, s) in enumerate(zip(data, strategies)):
        jitter = np.random.default_rng(k).uniform(-0.08, 0.08, len(d))
        ax.plot(pos[k] + jitter, d, "o", ms=3, color=STRATEGY_COLORS[s], alpha=0.7)
    ax.set_xticks(pos, labels)
    ax.set_ylabel(f"{column} [{unit}]")
    ax.set_title(f"{column}: distribution over the sweep's scenarios")
    ax.grid(axis="y", alpha=0.3)
    return _save(fig, path)


def error_vs_parameter(rows: list[dict], parameter: str, column: str, unit: str, path: Path) -> Path:
    """``column`` against one swept parameter, one colour per strategy; failed runs marked at the bottom."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.2), layout="constrained")
    for s, color in STRATEGY_COLORS.items():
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
    ax.set_xlabel(parameter)
    ax.set_ylabel(f"{column} [{unit}]")
    ax.set_title(f"{column} against {parameter}")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    return _save(fig, path)


def convergence_figure(studies: dict, penalty: float, path: Path) -> Path:
    """Objective of every trial (feasible dots, infeasible crosses at the top) and best-so-far, per study."""
    plt = _plt()
    fig, axes = plt.subplots(len(studies), 1, figsize=(7.5, 2.8 * len(studies) + 0.4), squeeze=False,
                             layout="constrained")
    for ax, (name, study) in zip(axes[:, 0], studies.items()):
        trials = [t for t in study.trials if t.value is not None]
        ok = [(t.number, t.value) for t in trials if t.value < penalty]
        bad = [t.number for t in trials if t.value >= penalty]
        if ok:
            n, v = zip(*ok)
            ax.plot(n, v, ".", color="tab:blue", ms=4, alpha=0.5, label="feasible trial")
            best = np.minimum.accumulate(np.array(v))
            last = trials[-1].number
            ax.step(list(n) + [last], list(best) + [best[-1]], where="post", color="k", lw=1.5,
                    label=f"best so far ({best[-1]:.4g})")
            top = float(np.percentile(v, 95))
            ax.set_ylim(min(v) * 0.95, top * 1.05 if top > min(v) else min(v) * 1.5)
            start = next((t for t in trials if t.user_attrs.get("start")), None)
            if start is not None and start.value < penalty:
                ax.axhline(start.value, color="tab:red", ls="--", lw=1, label=f"start ({start.value:.4g})")
        if bad:
            y = ax.get_ylim()[1] if ok else 1.0
            ax.plot(bad, [y] * len(bad), "x", color="tab:gray", ms=3, alpha=0.6,
                    label=f"infeasible ({len(bad)}; drawn at the top)")
        ax.set_title(f"{name}: objective per trial")
        ax.set_xlabel("trial")
        ax.set_ylabel("objective")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    return _save(fig, path)
