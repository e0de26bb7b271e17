"""The paper's protocol (Liu & Nowotny, Table 10), fairly: every strategy tuned on its own, the
reductions of the followers' error against serial read off the Pareto fronts at equal damping and
at equal peak effort (docs/fair-comparison.md).

    python3 scripts/liu2006_protocol.py --out runs/protocol_elevation             # tune, then report
    python3 scripts/liu2006_protocol.py --out runs/protocol_elevation --report    # report an existing front
    python3 scripts/liu2006_protocol.py --out runs/protocol_trajectory --step trajectory --noise 0.05 0.1 0.3

Tuning is ``fleet tune --pareto`` with the constraints of the shipped examples (dominant damping >=
0.3 with every mode slower than 2 1/s counted, 2 % settling inside the run, peak input within 80 % of
+-5 V, R = r I); it resumes from DIR/study.db. The report prints Markdown tables (error in the
report's L2 unit, deg s^0.5; effort = peak |u - u_trim| in V) with the paper's reductions beside them.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fleet.cli import main as fleet  # noqa: E402
from fleet.sweep.pareto import best_point, read_front, reduction_table  # noqa: E402

EXPERIMENTS = {"elevation": ROOT / "experiments" / "liu2006_protocol_elevation.yaml",
               "travel": ROOT / "experiments" / "liu2006_protocol_travel.yaml",
               "trajectory": ROOT / "experiments" / "liu2006_trajectory.yaml"}  # its strategies have their own weights
FLAGS = ["--scalar-r", "--X0", "identity", "--dominant-rate", "2", "--max-input", "0.8"]
#: a trajectory has no step to settle, so nothing keeps its leader from lagging: every vehicle's error
EXTRA = {"trajectory": ["--allow-unsettled", "--objective", "total_l2"]}
#: the paper's reductions of the followers' error e_12 + e_23 against serial, Table 10 with the digits the
#: extracted text lost restored so that every row sums to its printed total (docs/fair-comparison.md):
#: elevation, nonlinear model: 1086.4 serial, 651.6 decentralized, 127.6 centralized (the text: "around
#: 40 %", "more than 80 %"); travel: 5364.8 serial, 3562.0 decentralized (nonlinear model), centralized
#: 289.0 against 5359.5 (state-space model; the nonlinear row cannot be restored unambiguously)
PAPER = {"elevation": {"decentralized": 0.40, "centralized": 0.88},
         "travel": {"decentralized": 0.34, "centralized": 0.95}, "trajectory": {}}
STRATEGIES = ("serial", "decentralized", "centralized")


def pct(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{100 * x:.0f} %"


def report(front: Path, step: str, dampings: list[float], efforts: list[float], noises: list[float] = (),
           max_leader: float | None = None) -> str:
    """Markdown: each strategy's best point, then the reductions at equal damping, at equal peak effort
    and (``noises``) at equal input noise rms; only points whose leader error is at most ``max_leader``."""
    rows = [r for r in read_front(front) if max_leader is None or r["leader_error"] <= max_leader or r["shipped"]]
    lines = ["| strategy | best error objective [deg s^0.5] | its leader's error | its damping | its peak effort [V] | "
             "shipped error | front points |", "|---|---|---|---|---|---|---|"]
    for s in STRATEGIES:
        b = best_point(rows, s, max_leader=max_leader)
        shipped = next((r for r in rows if r["strategy"] == s and r["shipped"]), None)
        n = sum(1 for r in rows if r["strategy"] == s and r["on_front"])
        lines.append(f"| {s} | {b['error']:.2f} | {b['leader_error']:.2f} | {b['damping']:.2f} | "
                     f"{b['effort_peak']:.2f} | {shipped['error']:.2f}{'' if shipped['feasible'] else ' (infeasible)'} "
                     f"| {n} |" if b else f"| {s} | - | - | - | - | - | {n} |")
    paper = PAPER.get(step, {})
    tables = (("damping", "damping >=", reduction_table(rows, dampings, [], max_leader=max_leader)),
              ("effort", "peak effort <= [V]", reduction_table(rows, [], efforts, max_leader=max_leader)),
              ("noise", "input noise rms <= [V]", reduction_table(rows, [], list(noises), effort="noise_rms",
                                                                   max_leader=max_leader)))
    for kind, head, table in tables:
        if not table:
            continue
        lines += ["", f"| {head} | serial | decentralized | reduction | centralized | reduction |",
                  "|---|---|---|---|---|---|"]
        for line in table:
            err = {s: line.get(f"{s}.error", math.nan) for s in STRATEGIES}
            red = {s: line.get(f"{s}.reduction", math.nan) for s in STRATEGIES}
            lines.append(f"| {line['level']:g} | {err['serial']:.2f} | {err['decentralized']:.2f} | "
                         f"{pct(red['decentralized'])} | {err['centralized']:.2f} | {pct(red['centralized'])} |")
        if paper:
            lines.append(f"| paper (Table 10) | | | {pct(paper['decentralized'])} | | {pct(paper['centralized'])} |")
    return "\n".join(lines)


def reduction_figure(front: Path, step: str, path: Path) -> Path:
    """The reductions against serial as curves over the damping floor and over the peak-effort budget,
    the paper's as dashed lines."""
    import numpy as np

    from fleet.sweep.figures import _plt, _save
    from fleet.sweep.front_figure import MARKERS

    rows = read_front(front)
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True, layout="constrained")
    zeta = np.round(np.arange(0.3, 0.91, 0.02), 2)
    peaks = sorted({r["effort_peak"] for r in rows if r["on_front"]})
    budget = np.geomspace(max(min(peaks), 0.02), max(peaks), 40)
    colors = {"decentralized": "tab:orange", "centralized": "tab:blue"}
    for ax, kind, levels in ((axes[0], "damping", zeta), (axes[1], "effort", budget)):
        table = reduction_table(rows, list(levels) if kind == "damping" else [], [] if kind == "damping" else
                                list(budget))
        for s in ("decentralized", "centralized"):
            ax.plot(levels, [100 * r[f"{s}.reduction"] for r in table], marker=MARKERS[s], ms=4, color=colors[s],
                    label=f"{s}: fronts")
            if s in PAPER.get(step, {}):
                ax.axhline(100 * PAPER[step][s], color=colors[s], ls="--", lw=1, label=f"{s}: paper, Table 10")
        ax.grid(alpha=0.3)
    axes[0].set_xlabel("dominant damping ratio at least ζ [-]")
    axes[1].set_xlabel("peak |u - u_trim| at most [V]")
    axes[1].set_xscale("log")
    who = "every vehicle's" if "--objective" in EXTRA.get(step, []) else "the followers'"
    axes[0].set_ylabel("error reduction against serial [%]")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=4, fontsize=8, frameon=False)
    fig.suptitle(f"{step}: reduction of {who} L2 error, best front point of each strategy")
    return _save(fig, path)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, required=True, help="the fronts' directory (fleet tune --pareto --out)")
    p.add_argument("--step", choices=sorted(EXPERIMENTS), default="elevation")
    p.add_argument("--trials", type=int, default=500, help="trials per strategy (500)")
    p.add_argument("--engine", default="local", help="fleet tune --engine (local)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--report", action="store_true", help="only report an existing front")
    p.add_argument("--figure", type=Path, metavar="PNG", help="also draw the reductions against damping and effort")
    p.add_argument("--damping", type=float, nargs="+", default=[0.3, 0.4, 0.5, 0.6, 0.7])
    p.add_argument("--effort", type=float, nargs="+", default=[0.25, 0.5, 1.0, 2.0, 3.4])
    p.add_argument("--noise", type=float, nargs="*", default=[], help="input noise rms levels [V] (noisy plants)")
    p.add_argument("--max-leader", type=float, metavar="L2",
                   help="only points whose leader's error is at most this (deg s^0.5): no lazy leaders")
    args = p.parse_args()
    if not args.report:
        code = fleet(["tune", str(EXPERIMENTS[args.step]), "--pareto", "--out", str(args.out), "--trials",
                      str(args.trials), "--engine", args.engine, "--workers", str(args.workers), *FLAGS,
                      *EXTRA.get(args.step, [])])
        if code:
            return code
    print(report(args.out / "front.parquet", args.step, args.damping, args.effort, args.noise, args.max_leader))
    if args.figure:
        reduction_figure(args.out / "front.parquet", args.step, args.figure)
    return 0


if __name__ == "__main__":
    sys.exit(main())
