"""A whole sweep: scenarios -> tasks -> engine -> result table -> summary and figures.

Output directory (all files written atomically):

* ``sweep.json``: experiment, sweep file, strategies, fingerprint and every scenario's inputs;
  a resumed sweep must have the same fingerprint (same experiment, sweep file and strategies);
* ``parts/``: finished rows as they arrive; ``results.parquet`` / ``results.csv``: all rows;
* ``summary.json``: per strategy, count, share of failed runs (aborted or invalid) and mean,
  median and 95th percentile of every ``followers.*`` and ``total.*`` column over completed runs;
* ``errors-<column>.png`` (distribution per strategy) and ``vs-<parameter>.png`` (error against
  each swept parameter).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..experiment import load_experiment
from .engines import Task, run_tasks
from .evaluate import Unit
from .scenarios import base_document, build_scenarios
from .spec import SweepError, load_sweep
from .table import ResultTable
from .write import write_json


@dataclass
class SweepResult:
    rows: list[dict]
    summary: dict
    skipped: int  # scenarios already finished by an earlier (resumed) sweep
    ran: int      # scenarios run now
    seconds: float
    figures: list[Path]


def plan(experiment: Path, sweep: Path):
    """(experiment, base document, scenarios, strategies) of a sweep, all validated."""
    exp = load_experiment(experiment)
    spec = load_sweep(sweep)
    names = [s.name for s in exp.strategies]
    strategies = list(spec.strategies or names)
    for k, s in enumerate(strategies):
        if s not in names:
            raise SweepError(f"{sweep}: strategies[{k}]: {s!r} is not in {exp.path}'s design.strategies "
                             f"({', '.join(names)})")
    base = base_document(exp)
    return exp, spec, base, build_scenarios(spec, exp, base, Path(sweep)), strategies


def run_sweep(experiment: Path, sweep: Path, out: Path, engine: str = "local", scheduler: str | None = None,
              workers: int | None = None, batch: int | None = None, progress: bool = True,
              figures: bool = True, dominant_rate: float = 0.0, security=None) -> SweepResult:
    """Run (or resume) a sweep into ``out``; see the module docstring for the files. ``security``: the
    credentials of a shared scheduler (:func:`fleet.sweep.engines.tls_security`)."""
    import time

    from ..progress import bar

    exp, spec, base, scenarios, strategies = plan(experiment, sweep)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fingerprint = hashlib.sha256(json.dumps([base, spec.model_dump(), strategies], sort_keys=True,
                                            default=str).encode()).hexdigest()[:16]
    meta_path = out / "sweep.json"
    if meta_path.exists():
        old = json.loads(meta_path.read_text()).get("fingerprint")
        if old != fingerprint:
            raise SweepError(f"{out}: holds a different sweep (fingerprint {old}, this one {fingerprint}); "
                             f"use a new --out directory")
    write_json(meta_path, {"experiment": str(exp.path), "sweep": str(sweep), "fingerprint": fingerprint,
                           "strategies": strategies, "spec": spec.model_dump(),
                           "scenarios": {s.id: s.inputs for s in scenarios}})
    table = ResultTable(out)
    done = table.done()
    todo = [s for s in scenarios if any((s.id, name) not in done for name in strategies)]
    size = batch or max(1, min(8, math.ceil(len(todo) / (4 * (workers or 2))))) if todo else 1
    tasks = [Task([Unit(s.id, name, s.assignments, s.inputs) for s in todo[k:k + size] for name in strategies
                   if (s.id, name) not in done]) for k in range(0, len(todo), size)]
    t0 = time.perf_counter()
    with bar(total=len(todo), unit="scenario", desc=f"sweep {exp.name}", disable=not progress, delay=1.0,
             smoothing=0.1) as shown:
        for rows in run_tasks(base, str(exp.path), tasks, engine, scheduler, workers, dominant_rate,
                              security=security):
            table.append(rows)
            shown.update(len({r["scenario"] for r in rows}))
    seconds = time.perf_counter() - t0
    table.consolidate()
    rows = table.rows()
    summary = summarise(rows, strategies)
    summary.update(experiment=exp.name, scenarios=len(scenarios), seconds_this_session=seconds,
                   norm="L2 norms as in report.json (deg*s^0.5 or m*s^0.5); statistics over completed runs")
    write_json(out / "summary.json", summary)
    written = draw_figures(rows, exp, spec, out) if figures and rows else []
    return SweepResult(rows, summary, len(scenarios) - len(todo), len(todo), seconds, written)


def summarise(rows: list[dict], strategies: list[str]) -> dict:
    """Per strategy: runs, failed share, and mean / median / p95 of the followers.* and total.* columns."""
    out = {}
    for name in strategies:
        mine = [r for r in rows if r["strategy"] == name]
        ok = [r for r in mine if r["status"] == "completed"]
        stats = {}
        for key in sorted({k for r in ok for k in r if k.startswith(("followers.", "total."))}):
            v = np.array([r[key] for r in ok if r[key] is not None], dtype=float)
            stats[key] = {"mean": float(np.mean(v)), "median": float(np.median(v)),
                          "p95": float(np.percentile(v, 95))} if v.size else None
        out[name] = {"runs": len(mine), "completed": len(ok),
                     "share_aborted": _share(mine, lambda r: r["status"].startswith("aborted")),
                     "share_invalid": _share(mine, lambda r: r["status"] == "invalid"),
                     "share_failed": _share(mine, lambda r: r["status"] != "completed"), **stats}
    return {"strategies": out}


def _share(rows: list[dict], pred) -> float:
    return float(sum(1 for r in rows if pred(r)) / len(rows)) if rows else float("nan")


def main_column(exp, rows: list[dict]) -> str:
    """The followers' error of the most excited output (the leader's total when there are no followers)."""
    best, best_value = f"total.{exp.channels[0]}", -1.0
    for name in exp.channels:
        key = f"followers.{name}" if exp.N > 1 else f"total.{name}"
        vals = [r.get(key) for r in rows if r["status"] == "completed" and r.get(key) is not None]
        value = float(np.nanmean(vals)) if vals else -1.0
        if value > best_value:
            best, best_value = key, value
    return best


def draw_figures(rows: list[dict], exp, spec, out: Path) -> list[Path]:
    from ..units import display_factor
    from .figures import error_distributions, error_vs_parameter, parameter_label

    column = main_column(exp, rows)
    k = exp.channels.index(column.split(".", 1)[1])
    unit = f"{display_factor(exp.vehicles[-1].vtype.outputs[k].unit)[1]}*s^0.5"
    paths = [error_distributions(rows, column, unit, out / f"errors-{column}.png")]
    for name in spec.parameters:
        if len({r.get(name) for r in rows}) > 1:
            paths.append(error_vs_parameter(rows, name, column, unit, out / f"vs-{name}.png",
                                            parameter_label(name, spec.parameters[name], exp)))
    return paths

