"""The Pareto-front figure: error against effort, coloured by damping, one marker per strategy."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .figures import _plt, _save

MARKERS = {"serial": "o", "decentralized": "s", "centralized": "^"}
OTHER_MARKERS = "DvP*X<>"
EFFORTS = (("effort_peak", "peak |u - u_trim|"), ("effort_rms", "rms of u - u_trim"))
NOISE = ("noise_rms", "input noise rms (u minus its 0.1 s moving average)")


def marker_of(strategy: str, strategies: list[str]) -> str:
    others = [s for s in strategies if s not in MARKERS]
    return MARKERS.get(strategy) or OTHER_MARKERS[others.index(strategy) % len(OTHER_MARKERS)]


def front_figure(rows: list[dict], units: dict[str, str], path: Path, title: str = "",
                 error_label: str = "followers' L2 error, sum over outputs", noise: bool = False) -> Path:
    """:func:`draw_fronts` saved as a PNG."""
    return _save(draw_fronts(rows, units, title, error_label, noise), path)


def draw_fronts(rows: list[dict], units: dict[str, str], title: str = "",
                error_label: str = "followers' L2 error, sum over outputs", noise: bool = False):
    """The figure: two panels (three with ``noise``: against the input noise rms too; a log error axis
    when the errors span more than 20x) (error against peak and against rms effort) of the front rows (:mod:`fleet.sweep.pareto`):
    front points filled and coloured by damping, the shipped weights as a large red-edged marker of their
    strategy (wherever they fall); the legend and the colour bar sit outside the axes."""
    plt = _plt()
    from matplotlib.colors import Normalize
    from matplotlib.lines import Line2D

    strategies = list(dict.fromkeys(r["strategy"] for r in rows))
    front = [r for r in rows if r["on_front"]]
    zetas = [r["damping"] for r in front if np.isfinite(r["damping"])] or [0.0, 1.0]
    norm = Normalize(min(zetas), max(max(zetas), min(zetas) + 1e-3))
    panels = EFFORTS + ((NOISE,) if noise else ())
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4.6), sharey=True, layout="constrained")
    errors = [r["error"] for r in front if np.isfinite(r["error"]) and r["error"] > 0]
    scatter = None
    for ax, (column, label) in zip(axes, panels):
        for s in strategies:
            mine = [r for r in front if r["strategy"] == s]
            if mine:
                scatter = ax.scatter([r[column] for r in mine], [r["error"] for r in mine],
                                     c=[r["damping"] for r in mine], cmap="viridis", norm=norm,
                                     marker=marker_of(s, strategies), s=28, edgecolors="k", linewidths=0.3,
                                     label=f"{s}: front ({len(mine)})")
            for r in (r for r in rows if r["strategy"] == s and r["shipped"]):
                ax.scatter([r[column]], [r["error"]], marker=marker_of(s, strategies), s=170, facecolors="none",
                           edgecolors="tab:red", linewidths=2.0, label=f"{s}: shipped weights")
        ax.set_xlabel(f"{label} [{units['input']}]")
        ax.grid(alpha=0.3)
        if errors and max(errors) > 20 * min(errors):
            ax.set_yscale("log")
    axes[0].set_ylabel(f"{error_label} [{units['error']}]")
    if scatter is not None:
        fig.colorbar(scatter, ax=list(axes), label="dominant closed-loop damping ratio ζ [-]")
    handles = [Line2D([], [], ls="", marker=marker_of(s, strategies), color="0.5", markeredgecolor="k",
                      label=f"{s}: Pareto front") for s in strategies]
    handles += [Line2D([], [], ls="", marker="o", ms=11, markerfacecolor="none", markeredgecolor="tab:red", mew=2,
                       label="shipped weights (marker of the strategy)")]
    fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize=8, frameon=False)
    fig.suptitle(f"{title}: tracking error against control effort, per strategy" if title else
                 "tracking error against control effort, per strategy")
    return fig
