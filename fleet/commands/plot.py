"""``fleet plot DIR``: redraw a run or comparison folder's figure after the fact, with the code that
drew the run's own figures (:mod:`fleet.plots`).

A run folder (``fleet run``, or one strategy folder of ``fleet compare``) gives its run figure; a
``fleet compare`` folder gives the overlay of every strategy, one figure per excited output (with
``--what`` other than outputs: each strategy's run figure). ``--what`` picks panels (outputs,
errors, inputs, states), ``--window T0 T1`` zooms on seconds T0..T1 of the experiment's clock.
The folder is read with :func:`fleet.runfolder.read_run` (bounded, named errors)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..config.errors import UsageError
from .common import say


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plot", help="redraw the figures of a run or compare folder (panels, time window)",
                       description=__doc__.split("\n\n")[1] if __doc__ else None)
    p.add_argument("directory", type=Path, help="output directory of fleet run or fleet compare")
    p.add_argument("--what", choices=["outputs", "inputs", "errors", "states"], action="append",
                   help="panels to draw (repeatable; default: all)")
    p.add_argument("--window", nargs=2, type=float, metavar=("T0", "T1"), help="time window in s")
    p.add_argument("--out", type=Path, metavar="FILE", help="PNG to write (default: DIR/plot[-OUTPUT|-STRATEGY].png)")
    p.add_argument("--quiet", action="store_true", help="do not print what was written")
    p.set_defaults(handler=run)


def _log(folder: Path, exp):
    """(strategy, RunLog) of one run folder, read with the bounded run-folder reader and checked
    against the experiment it is drawn with (a log of another fleet is refused by name)."""
    from ..runfolder import read_run
    from ..runlog import RunLog

    run = read_run(folder)
    a = run.arrays
    T, N, p = a["t"].shape[0], exp.N, len(exp.channels)
    want = {"t": (T,), "r": (T, p), "z": (T, N, p), "c": (T, N, p), "xi": (T, N, p)}
    wrong = [f"{k} {a[k].shape} (want {shape})" for k, shape in want.items() if a[k].shape != shape]
    wrong += [f"{k} {a[k].shape} (want ({T}, {N}, ...))" for k in ("x", "u") if a[k].shape[:2] != (T, N)]
    if wrong:
        raise UsageError(f"{folder / 'log.npz'}: does not match {exp.path} ({exp.N} vehicles, outputs "
                         f"{', '.join(exp.channels)}): " + "; ".join(wrong))
    return run.meta.get("strategy", folder.name), RunLog(t=a["t"], r=a["r"], z=a["z"], c=a["c"], x=a["x"], u=a["u"],
                                                         xi=a["xi"], status=run.meta.get("status", "completed"),
                                                         message=run.meta.get("message", ""))


def _folders(directory: Path) -> tuple[Path, list[Path]]:
    """(experiment.yaml, run folders): one for a run folder, every strategy's for a compare folder."""
    if (directory / "log.npz").is_file():
        here = directory / "experiment.yaml"
        return (here if here.is_file() else directory.parent / "experiment.yaml"), [directory]
    from .report import strategy_folders

    folders = [f for f in strategy_folders(directory) if (f / "log.npz").is_file()] if directory.is_dir() else []
    if not folders:
        raise UsageError(f"{directory}: no log.npz here or in its strategy folders (is this an output directory of "
                         "fleet run or fleet compare? after a crash, 'fleet report DIR' rebuilds it)")
    return directory / "experiment.yaml", folders


def run(args: argparse.Namespace) -> int:
    from ..experiment import load_experiment
    from ..plots import compare_figure, excited_channels, run_figure

    if args.window and not args.window[0] < args.window[1]:
        raise UsageError(f"--window {args.window[0]:g} {args.window[1]:g}: T0 must be below T1 (seconds)")
    experiment, folders = _folders(args.directory)
    if not experiment.is_file():
        raise UsageError(f"{args.directory}: no experiment.yaml next to the log")
    exp = load_experiment(experiment)
    logs = dict(_log(f, exp) for f in folders)
    window = tuple(args.window) if args.window else None
    written = []
    if len(logs) == 1 or (args.what and args.what != ["outputs"]):
        for strategy, log in logs.items():
            name = "plot.png" if len(logs) == 1 else f"plot-{strategy}.png"
            path = args.out if args.out and len(logs) == 1 else args.directory / name
            written.append(run_figure(exp, strategy, log, path, args.what, window))
    else:
        channels = excited_channels(exp, list(logs.values()))
        for k in channels:
            single = args.out is not None and len(channels) == 1
            path = args.out if single else args.directory / f"plot-{exp.channels[k]}.png"
            written.append(compare_figure(exp, logs, k, path, window))
    say(args, "wrote " + ", ".join(str(p) for p in written))
    return 0
