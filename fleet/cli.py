"""The ``fleet`` command line: one subcommand per module under :mod:`fleet.commands`."""

from __future__ import annotations

import argparse
import os
import sys
from importlib import import_module

from .commands import common
from .commands.run import INTERRUPTED

BROKEN_PIPE = 141  # exit code when stdout's reader went away (128 + SIGPIPE), as shells report it

#: subcommand modules, each exposing ``register(subparsers)``; the order is the order in --help
COMMANDS = ("model", "design", "run", "compare", "report", "sweep", "tune", "bus", "identify", "export",
            "replay", "dashboard", "schema")


def installed_version() -> str:
    """helilab's version from the installed distribution's metadata ("unknown" when run from a bare checkout)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("helilab")
    except PackageNotFoundError:
        return "unknown"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fleet",
        description="helilab: fly fleets of laboratory helicopters in coordinated tracking. "
        "Inspect vehicle models, design serial/decentralized/centralized LQ trackers, "
        "run experiments from YAML files and compare strategies.",
    )
    parser.add_argument("--version", action="version", version=f"helilab {installed_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        import_module(f"fleet.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from vehicles import ModelError

    try:
        parser = build_parser()  # lists the vehicle types: imports HELILAB_PLUGINS modules
    except ModelError as exc:
        print(f"fleet: error: {exc}", file=sys.stderr)
        return 2
    args = parser.parse_args(argv)
    common.PREFIX = f"fleet {args.command}"  # one prefix for every error (fleet.commands.common.fail)
    try:
        code = int(args.handler(args) or 0)
        sys.stdout.flush()  # inside the try: a reader that went away (| head) shows here, not at exit
        return code
    except BrokenPipeError:  # the reader of stdout closed it: stop quietly, as cat and grep do
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # the interpreter's final flush must not fail again
        return BROKEN_PIPE
    except KeyboardInterrupt:  # Ctrl-C outside a run's tick loop (design, writing): one line, no traceback
        print(f"fleet {args.command}: interrupted", file=sys.stderr)
        return INTERRUPTED
    except (ModelError, ValueError, OSError) as exc:
        print(f"fleet {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
