"""``fleet run``: run one strategy of an experiment and write its report, log and figures."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..backend import backend_names
from ..interrupts import Flown, Interrupts
from .common import (add_experiment_args, add_strategy_arg, add_strict_arg, chosen_strategies, error_table, fail, fly,
                     out_dir, say)

INTERRUPTED = 130  # exit code after SIGINT/SIGTERM (128 + SIGINT), as shells report it


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run", help="run one strategy of an experiment: report.json, log.npz, figures",
        description="Design the gains and run the experiment's scenario with one strategy. Writes "
        "DIR/report.json (L2 tracking errors per vehicle and totals, step-response figures), DIR/log.npz, "
        "DIR/<experiment>-<strategy>.png and DIR/experiment.yaml (the resolved experiment with provenance).",
    )
    add_experiment_args(p)
    add_strict_arg(p)
    add_strategy_arg(p, "strategy to run, one the experiment names (default: the first in design.strategies)")
    p.add_argument("--backend", metavar="NAME", help="override the experiment's backend: " + ", ".join(backend_names()))
    p.add_argument("--mode", choices=["lockstep", "realtime"],
                   help="bus timing: lockstep (deterministic, equals the simulation) or realtime (wall clock)")
    p.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help="bus: join this router instead of hosting one on loopback (repeatable)")
    p.add_argument("--security", metavar="FILE", type=Path,
                   help="bus: lab security file (this run's controller identity), see docs/security.md")
    p.add_argument("--no-lowlatency", dest="lowlatency", action="store_false", default=None,
                   help="bus: zenoh's default transport instead of its lowlatency one (backend.lowlatency: false)")
    p.add_argument("--recorder-sync", type=float, metavar="SECONDS", default=None,
                   help="bus: seconds between the recorder's fsyncs of DIR/bus/truth.chunks, i.e. the most a "
                        "crash of fleet run can lose (default 0.1)")
    p.set_defaults(handler=run)


def timing_text(t: dict) -> str:
    lat = t["latency_us"]
    text = f"bus {t['mode']}: latency state->cmd at the rigs"
    us = lambda v: "lost" if v is None else f"{v:.0f} us"  # noqa: E731  (None: a command that never came)
    text += f" p50 {us(lat['p50'])}, p99 {us(lat['p99'])}, max {us(lat['max'])}" if lat else " n/a"
    if t.get("jitter_us"):
        text += f"; tick jitter p99 {t['jitter_us']['p99']:.0f} us"
    text += f"; deadline misses {t['deadline_misses']} ({t['miss_percent']:.3f} %"
    if t.get("deadline_misses"):
        text += f": {t.get('late', 0)} late, {t.get('lost', 0)} lost"
        text += f"; {t['overruns']} ticks the host started a period late" if t.get("overruns") else ""
    return text + ")"


def run(args: argparse.Namespace) -> int:
    from ..experiment import load_experiment
    from ..sanity import check
    from ..output import write_resolved_experiment
    from ..pipeline import prepare

    exp = load_experiment(args.experiment)
    check(exp, args.strict, "run")
    from ..backend import get_backend

    kind = get_backend(args.backend or exp.backend.type)
    strategy = chosen_strategies(exp, [args.strategy])[0] if args.strategy else exp.strategies[0].name
    out = out_dir(args.out)
    write_resolved_experiment(out / "experiment.yaml", exp)
    backend = kind.open(exp, args, out)  # refuses a bad backend section before the design
    with Interrupts() as guard:  # a second Ctrl-C while the results are written is only counted
        try:
            code = fly_and_write(args, exp, prepare(exp), strategy, kind, backend, out, guard)
        except KeyboardInterrupt:  # before the backend started: the preparation, the design
            write_unflown(exp, strategy, out, guard, "while preparing the run (linearisation, design)")
            code = INTERRUPTED
    return INTERRUPTED if guard.count and code == 0 else code


def write_unflown(exp, strategy: str, out: Path, guard: Interrupts, when: str) -> dict:
    """Write report.json and log.npz of a run interrupted before its first tick (nothing flown), say so on
    stderr; the report."""
    from ..report import tracking_report
    from ..sim.harness import empty_log

    guard.writing()
    log = empty_log(exp, "interrupted before tick 0", f"SIGINT or SIGTERM {when}: nothing was flown")
    guard.announce(f"writing report.json, log.npz in {out} (nothing was flown)", interrupted=True)
    report = tracking_report(exp, strategy, log)
    unwritten = write_outputs(out, exp, strategy, log, report, figure=False)
    fail(f"{exp.path}: {strategy}: {log.status}: {log.message}"
         + (f"; cannot write {', '.join(unwritten)} in {out}" if unwritten else ""))
    return report


def fly_and_write(args: argparse.Namespace, exp, prep, strategy: str, kind, backend, out: Path,
                  guard: Interrupts) -> int:
    """Fly the strategy on ``backend`` (of :class:`fleet.backend.BackendKind` ``kind``; signals counted by
    ``guard`` from its end on), write the outputs; the exit code."""
    with LogWriter(out, exp, strategy) as log_write:
        flown = fly(exp, prep, strategy, kind, Flown(backend, guard, then=log_write.start), progress=not args.quiet)
        return _write(args, exp, strategy, kind, out, guard, flown, log_write)


def _write(args: argparse.Namespace, exp, strategy: str, kind, out: Path, guard: Interrupts, flown,
           log_write: "LogWriter") -> int:
    """The outputs of ``flown`` (``(log, report)`` or an exit code) and the exit code."""
    if flown == INTERRUPTED:  # the backend was interrupted before its first tick (its message is printed)
        write_unflown(exp, strategy, out, guard, f"before the {kind.name} run started")
        return INTERRUPTED
    if isinstance(flown, int):
        return flown
    log, report = flown
    announce_writing(guard, out, exp, strategy, log)
    unwritten = write_outputs(out, exp, strategy, log, report, log_write=log_write)
    say(args, error_table(exp, {strategy: report}))
    if "closed_loop" in report:
        from ..closed_loop import closed_loop_text

        say(args, closed_loop_text(report["closed_loop"]))
    if "timing" in report:
        say(args, timing_text(report["timing"]))
    if not unwritten:
        say(args, f"wrote {out}/report.json, log.npz, experiment.yaml" + (" and figures" if exp.outputs.figures else ""))
    problems = [] if log.completed else [f"{log.status}: {log.message}"]
    if unwritten:
        kept = f"; the recording stays readable in {out}/bus/truth.chunks ('fleet report {out}' rebuilds the " \
               "rest once there is room)" if (out / "bus" / "truth.chunks").is_file() else ""
        problems.append(f"cannot write {', '.join(unwritten)} in {out}{kept}")
    if problems:
        fail(f"{exp.path}: {strategy}: " + "; ".join(problems))
        return INTERRUPTED if log.status.startswith("interrupted") else 1
    return 0


def announce_writing(guard: Interrupts, out: Path, exp, strategy: str, log) -> None:
    """Say on stderr (now if a signal came, else at the first signal) which files are written, with what."""
    names = ["report.json", "log.npz"] + ([f"{exp.name}-{strategy}.png"] if exp.outputs.figures else [])
    flown = f"the run up to t = {log.t[-1]:.3f} s" if len(log.t) else "nothing was flown"
    guard.announce(f"writing {', '.join(names)} in {out} ({flown})", log.status.startswith("interrupted"))


class LogWriter:
    """log.npz written on a thread of its own (its checksum, compression and disk writes release the GIL),
    from :meth:`start` on: ``fleet run`` starts it as the flight ends, so that it is written while the
    report is computed and report.json and the figure are written. Leaving the block waits for it."""

    def __init__(self, out: Path, exp, strategy: str) -> None:
        from concurrent.futures import ThreadPoolExecutor

        self.out, self.exp, self.strategy = out, exp, strategy
        self.pool = ThreadPoolExecutor(1, thread_name_prefix="log.npz")
        self.future = None

    def start(self, log) -> None:
        from ..output import write_log

        if self.future is None:
            log.meta.setdefault("strategy", self.strategy)  # (before the thread reads the meta)
            self.future = self.pool.submit(write_log, self.out / "log.npz", self.exp, self.strategy, log)

    def error(self, log) -> OSError | None:
        """Wait for the log (started now if it was not yet); the OSError that kept it from the disk, or None."""
        self.start(log)
        try:
            self.future.result()
        except OSError as exc:
            return exc
        return None

    def __enter__(self) -> "LogWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.pool.shutdown(wait=True)


def write_outputs(out: Path, exp, strategy: str, log, report: dict, figure: bool = True,
                  log_write: LogWriter | None = None) -> list[str]:
    """report.json (small: it holds the reason of an abort), log.npz and the figure (unless ``figure``
    is False), each written to a temporary name and renamed; returns what could not be written, with
    the reason. The log is written by ``log_write`` (already started, or started here), on a thread of
    its own while report.json and the figure are; this returns once all are done. report.json comes
    first: if the disk had no room for it while the log was being written, it is written again once
    the log is done (a log that failed has freed its room by then)."""
    from ..output import atomic, write_json

    def write_report() -> None:
        write_json(out / "report.json", report)

    writers = [("report.json", write_report)]
    if exp.outputs.figures and figure:
        name = f"{exp.name}-{strategy}.png"
        def figure() -> None:
            from ..plots import run_figure  # matplotlib only when a figure is asked for

            with atomic(out / name) as tmp:
                run_figure(exp, strategy, log, tmp)
        writers.append((name, figure))
    failed: dict[str, OSError] = {}
    with log_write or LogWriter(out, exp, strategy) as writer:
        writer.start(log)
        for name, write in writers:
            try:
                write()
            except OSError as exc:
                failed[name] = exc
        if (exc := writer.error(log)) is not None:
            failed["log.npz"] = exc
    if "report.json" in failed:  # on a full disk the log, written meanwhile, may have taken its room: once the
        try:                     # log is done (its temporary file gone if it failed too), report.json again
            write_report()
            del failed["report.json"]
        except OSError as exc:
            failed["report.json"] = exc
    order = ["report.json", "log.npz"] + [name for name, _ in writers[1:]]
    return [f"{name} ({failed[name].strerror or failed[name]})" for name in order if name in failed]
