"""``fleet report DIR``: rebuild a run's report from what it left on disk.

Reads ``DIR/experiment.yaml`` and either the bus recorder's crash-safe ``DIR/bus/truth.chunks``
(also after the recorder was killed: the complete records are used, a torn last record is
skipped) or the simulator's ``DIR/log.npz``; writes ``DIR/report.json`` (and ``DIR/log.npz`` for
bus runs) and prints the error table. The rebuilt report is the one the run wrote, ``closed_loop``
section included (the strategy is designed again for it, as deterministic as the run's design). For an output directory of ``fleet compare`` (one folder
per strategy under it) it rebuilds every strategy's report and ``DIR/compare.json``.
"""

from __future__ import annotations

import argparse
import json
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

from ..config import ConfigError
from .common import error_table, fail, say

if TYPE_CHECKING:
    from ..runlog import RunLog


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="rebuild report.json from a run directory (also after a crash)",
                       description=__doc__.split("\n\n")[1] if __doc__ else None)
    p.add_argument("directory", type=Path, help="output directory of fleet run")
    p.add_argument("--quiet", action="store_true", help="no table")
    p.set_defaults(handler=run)


class DamagedRun(ConfigError):
    """A run folder whose files cannot be read; names the file and what is wrong with it."""


#: what reading a damaged log.npz can raise (numpy, zipfile, json)
_UNREADABLE = (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile)


def load_run(directory: Path, experiment: Path | None = None) -> tuple[object, str, "RunLog", str]:
    """(experiment, strategy, log, source description) of a run directory; ``experiment`` is the
    experiment file when it is not ``directory/experiment.yaml`` (a strategy folder of fleet compare)."""
    from ..experiment import load_experiment
    from ..pipeline import prepare
    from ..runlog import ASCENT_ARRAYS, AscentLog, LogFileError, RunLog, read_log_arrays

    exp = load_experiment(experiment or directory / "experiment.yaml")
    chunks = directory / "bus" / "truth.chunks"
    if chunks.is_file():
        from ..bus.recorder import rebuild
        from ..chunks import ChunkFileError

        prep = prepare(exp)
        try:
            table, info, torn = rebuild(chunks.parent, exp, [m.x0 for m in prep.models])
            info["mode"], info["strategy"]
        except ChunkFileError as exc:
            raise DamagedRun(str(exc)) from None
        except _UNREADABLE as exc:
            raise DamagedRun(f"{chunks.parent}: run.json or truth.chunks cannot be read "
                             f"({type(exc).__name__}: {exc})") from None
        kept = table.progress()
        previous = _previous_report(directory)
        if previous and previous.get("status", "").startswith("aborted"):
            status, message = previous["status"], previous.get("message", "")
        elif kept < table.ticks:
            status = "incomplete"
            message = (f"the recording ends at tick {kept} of {table.ticks} (t = {kept * exp.control_period:.3f} s); "
                       f"the report covers ticks 0..{max(kept - 1, 0)}" + (f"; a torn last record ({torn} bytes) was "
                       "skipped" if torn else ""))
        else:
            status, message = "completed", ""
        log = table.log(status, message, info["mode"])
        table.log_take_off(log, table.told_ascent())
        return exp, info["strategy"], log, f"{chunks} ({kept} complete ticks)"
    path = directory / "log.npz"
    if not path.is_file():
        raise DamagedRun(f"{directory}: neither log.npz nor bus/truth.chunks: nothing to rebuild the report from")
    try:
        arrays, meta = read_log_arrays(path, ascent=True)
    except LogFileError as exc:
        raise DamagedRun(f"{exc}; run the experiment again (fleet run DIR/experiment.yaml)") from None
    for key in ("status", "strategy"):
        if not isinstance(meta.get(key), str):
            raise DamagedRun(f"{path}: meta has no {key!r} text; run the experiment again (fleet run "
                             "DIR/experiment.yaml)")
    N, p = exp.N, exp.vehicles[0].vtype.p
    n, m = max(v.vtype.n for v in exp.vehicles), max(v.vtype.m for v in exp.vehicles)
    widths = {"r": (len(exp.channels),), "z": (N, p), "c": (N, p), "x": (N, n), "u": (N, m), "xi": (N, p)}
    wrong = [f"{name} {arrays[name].shape[1:]} (expected {shape})" for name, shape in widths.items()
             if arrays[name].shape[1:] != shape]
    if meta["vehicles"] != [v.id for v in exp.vehicles] or wrong:
        raise DamagedRun(f"{path}: not a log of {exp.path} (vehicles {', '.join(meta['vehicles'])}"
                         + (f"; {', '.join(wrong)}" if wrong else "") + ")")
    took_off = [arrays.pop(name) for name in ASCENT_ARRAYS if name in arrays]
    ascent = AscentLog(*took_off) if took_off else None  # t, z, x, u, seconds: the fields' order
    log = RunLog(**arrays, status=meta["status"], message=meta.get("message", ""), ascent=ascent)
    return exp, meta["strategy"], log, str(path)


def _previous_report(directory: Path) -> dict | None:
    try:
        return json.loads((directory / "report.json").read_text())
    except (OSError, ValueError):
        return None


def strategy_folders(directory: Path) -> list[Path]:
    """The per-strategy run folders of a fleet compare output directory (each with a log)."""
    return [d for d in sorted(directory.iterdir()) if d.is_dir() and
            ((d / "log.npz").is_file() or (d / "bus" / "truth.chunks").is_file())]


def run(args: argparse.Namespace) -> int:
    from ..output import write_json, write_log
    from ..pipeline import gains, prepare, strategy_report

    directory = args.directory
    experiment = directory / "experiment.yaml"
    if not experiment.is_file() and (directory.parent / "compare.json").is_file():  # one strategy of a compare
        experiment = directory.parent / "experiment.yaml"
    if not experiment.is_file():
        return fail(f"{directory}: no experiment.yaml (is this an output directory of fleet run or fleet compare?)")
    single = (directory / "log.npz").is_file() or (directory / "bus").is_dir()
    folders = [] if single else strategy_folders(directory)
    runs = folders or [directory]
    reports = {}
    for folder in runs:
        try:
            exp, strategy, log, source = load_run(folder, experiment)
        except DamagedRun as exc:
            return fail(str(exc))
        prep = prepare(exp)  # the design again (deterministic): the report's closed_loop section needs its gain
        K, laws = gains(exp, prep, strategy)
        report = strategy_report(exp, prep, strategy, K, laws, log)
        write_json(folder / "report.json", report)
        if (folder / "bus" / "truth.chunks").is_file():
            write_log(folder / "log.npz", exp, strategy, log)
        say(args, f"from {source}: {report['status']}" + (f" - {report['message']}" if report["message"] else ""))
        reports[strategy] = report
    if folders:  # in the experiment's order of strategies, as fleet compare writes it
        order = [st.name for st in exp.strategies]
        reports = dict(sorted(reports.items(), key=lambda kv: order.index(kv[0]) if kv[0] in order else len(order)))
        write_json(directory / "compare.json", reports)
    say(args, error_table(exp, reports))
    return 0
