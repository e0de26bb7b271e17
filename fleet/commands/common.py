"""Pieces shared by the experiment subcommands."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..experiment import Experiment


def add_experiment_args(p: argparse.ArgumentParser, out_required: bool = True) -> None:
    p.add_argument("experiment", type=Path, help="experiment YAML file (see README, 'Experiment files')")
    p.add_argument("--out", type=Path, required=out_required, metavar="DIR", help="output directory (created)")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary table")


def add_strict_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--strict", action="store_true",
                   help="refuse the experiment (exit code 2) instead of warning when its reference leaves a "
                        "vehicle's safety envelope or a reference segment starts after the end of the run")


def out_dir(path: Path) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    return path


def error_table(exp: "Experiment", reports: dict[str, dict]) -> str:
    """Liu & Nowotny Table 10 style: rows = strategies, columns = per-vehicle errors and totals
    per output, plus the change of each total against serial in percent."""
    if exp.topology_name == "serial" and exp.N <= 9:  # the paper's names
        pairs = ["e_1"] + [f"e_{i}{i + 1}" for i in range(1, exp.N)]
    else:  # any other topology: the error of each vehicle against its own command
        pairs = [f"e[{v.id}]" for v in exp.vehicles]
    lines = []
    first = next(iter(reports.values()))
    for name in exp.channels:
        unit = first["units"][name]
        header = f"{name} [{unit if isinstance(unit, str) else ', '.join(unit)}]"
        cols = pairs + ["E", "vs serial"]
        widths = [max(9, len(c) + 1) for c in cols]
        lines.append(header)
        lines.append(f"  {'strategy':<14}" + "".join(f"{c:>{w}}" for c, w in zip(cols, widths)))
        base = reports.get("serial", {}).get("totals", {}).get(name)
        for strategy, rep in reports.items():
            errs = rep["errors"][name]
            total = rep["totals"][name]
            meaningful = base is not None and base > 1e-6 and strategy != "serial"
            change = f"{100.0 * (total - base) / base:+.1f}%" if meaningful else "-"
            cells = [_number(e) for e in errs] + [_number(total), change]
            flag = "" if rep["status"] == "completed" else f"  ({rep['status']})"
            lines.append(f"  {strategy:<14}" + "".join(f"{c:>{w}}" for c, w in zip(cells, widths)) + flag)
        lines.append("")
    return "\n".join(lines)


def _number(value: float) -> str:
    return f"{value:.3f}" if value == 0 or abs(value) >= 1e-3 else f"{value:.1e}"


def say(args: argparse.Namespace, text: str) -> None:
    if not args.quiet:
        print(text)


def fail(text: str) -> int:
    print(f"error: {text}", file=sys.stderr)
    return 1
