"""Pieces shared by the experiment subcommands."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..experiment import Experiment


def add_experiment_args(p: argparse.ArgumentParser, out_required: bool = True) -> None:
    p.add_argument("experiment", type=Path, help="experiment YAML file (see docs/experiment-files.md)")
    p.add_argument("--out", type=Path, required=out_required, metavar="DIR", help="output directory (created)")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary table")


def add_strict_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--strict", action="store_true",
                   help="refuse the experiment (exit code 2) instead of warning when its reference leaves a "
                        "vehicle's safety envelope or a reference segment starts after the end of the run")


def add_strategy_arg(p: argparse.ArgumentParser, help: str, repeatable: bool = False) -> None:
    """``--strategy NAME``: any strategy the experiment names (checked by :func:`chosen_strategies`)."""
    p.add_argument("--strategy", metavar="NAME", action="append" if repeatable else "store", help=help)


def chosen_strategies(exp: "Experiment", names: list[str]) -> list[str]:
    """``names`` (from ``--strategy``), each a strategy of ``exp``; :class:`UsageError` listing its strategies."""
    from ..config.errors import UsageError

    known = [s.name for s in exp.strategies]
    for name in names:
        if name not in known:
            raise UsageError(f"--strategy {name}: not a strategy of {exp.path}; its strategies: {', '.join(known)}")
    return names


def fly(exp: "Experiment", prep, strategy: str, kind, backend, progress: bool):
    """``(log, report)`` of one strategy flown by ``backend`` (of :class:`fleet.backend.BackendKind` ``kind``),
    or the exit code after a one-line message when the backend could not fly it (its ``failures``: 1)
    or was interrupted before the run started (its ``interruptions``: 130)."""
    from ..pipeline import run_strategy
    from .run import INTERRUPTED

    try:
        return run_strategy(exp, prep, strategy, progress=progress, backend=backend)
    except kind.interruptions as exc:
        fail(f"{exp.path}: {kind.name} run: {exc}; the processes started here were ended")
        return INTERRUPTED
    except kind.failures as exc:
        return fail(f"{exp.path}: {kind.name} run: {exc}")


def out_dir(path: Path) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    return path


#: fleets larger than this get a summary per output (mean, worst vehicle) instead of one column per vehicle
WIDE_FLEET = 10


def error_table(exp: "Experiment", reports: dict[str, dict]) -> str:
    """Liu & Nowotny Table 10 style: rows = strategies, columns = per-vehicle errors and totals
    per output (one total per unit: a mixed fleet never adds deg*s^0.5 to m*s^0.5), plus the
    change of each total against serial in percent when serial and another strategy are shown.
    Fleets of more than :data:`WIDE_FLEET` vehicles get mean and worst vehicle instead of a
    column per vehicle."""
    if exp.topology_name == "serial" and exp.N <= 9:  # the paper's names
        pairs = ["e_1"] + [f"e_{i}{i + 1}" for i in range(1, exp.N)]
    else:  # any other topology: the error of each vehicle against its own command
        pairs = [f"e[{v.id}]" for v in exp.vehicles]
    wide = exp.N > WIDE_FLEET
    compare = "serial" in reports and len(reports) > 1
    lines = []
    first = next(iter(reports.values()))
    from ..report import UNEXCITED

    quiet = unexcited_outputs(exp, reports)
    for name in exp.channels:
        if name in quiet:
            lines += [f"{name}: not excited (every error below {UNEXCITED:g} of the largest output's; no numbers shown)",
                      ""]
            continue
        unit = first["units"][name]
        units = [unit] * exp.N if isinstance(unit, str) else list(unit)
        groups = list(dict.fromkeys(units))  # one total per unit, in fleet order
        totals = ["E"] if len(groups) == 1 else [f"E[{u.split('*')[0]}]" for u in groups]
        lines.append(f"{name} [{', '.join(groups)}]" + (f" ({exp.N} vehicles)" if wide else ""))
        changes = ["vs serial"] if len(groups) == 1 else [f"vs serial[{u.split('*')[0]}]" for u in groups]
        cols = (["mean e", "max e", "worst"] if wide else pairs) + totals + (changes if compare else [])
        widths = [max(9, len(c) + 1) for c in cols]
        if wide:
            widths[2] = max(widths[2], 2 + max(len(v.id) for v in exp.vehicles))
        lines.append(f"  {'strategy':<14}" + "".join(f"{c:>{w}}" for c, w in zip(cols, widths)))
        base = _unit_totals(reports["serial"]["errors"][name], units, groups) if compare else None
        for strategy, rep in reports.items():
            errs = rep["errors"][name]
            sums = _unit_totals(errs, units, groups)
            if wide:
                worst = max(range(exp.N), key=lambda i: errs[i])
                cells = [_number(sum(errs) / exp.N) if len(groups) == 1 else "-", _number(errs[worst]),
                         exp.vehicles[worst].id]
            else:
                cells = [_number(e) for e in errs]
            cells += [_number(total) for total in sums]
            if compare:
                cells += [f"{100.0 * (total - b) / b:+.1f}%" if b > 1e-6 and strategy != "serial" else "-"
                          for total, b in zip(sums, base)]
            flag = "" if rep["status"] == "completed" else f"  ({rep['status']})"
            lines.append(f"  {strategy:<14}" + "".join(f"{c:>{w}}" for c, w in zip(cells, widths)) + flag)
        lines.append("")
    return "\n".join(lines)


def unexcited_outputs(exp: "Experiment", reports: dict[str, dict]) -> set[str]:
    """Outputs whose errors in every report stay below :data:`fleet.report.UNEXCITED` of the largest
    error of any output (travel in an elevation-only step: numerical noise of 1e-14)."""
    from ..report import UNEXCITED

    peak = {name: max((abs(e) for rep in reports.values() for e in rep["errors"][name]), default=0.0)
            for name in exp.channels}
    top = max(peak.values(), default=0.0)
    return {name for name, value in peak.items() if top > 0 and value < UNEXCITED * top}


def _unit_totals(errors: list[float], units: list[str], groups: list[str]) -> list[float]:
    """Sum of the errors of each unit group, in the order of ``groups``."""
    return [float(sum(e for e, u in zip(errors, units) if u == g)) for g in groups]


def _number(value: float) -> str:
    return f"{value:.3f}" if value == 0 or abs(value) >= 1e-3 else f"{value:.1e}"


def say(args: argparse.Namespace, text: str) -> None:
    if not args.quiet:
        print(text)


#: prefix of every message on stderr, ``fleet COMMAND`` once :func:`fleet.cli.main` parsed the command line
PREFIX = "fleet"


def fail(text: str) -> int:
    """Print ``fleet COMMAND: error: TEXT`` on stderr; returns exit code 1 (a run that failed)."""
    print(f"{PREFIX}: error: {text}", file=sys.stderr)
    return 1
