"""The ``fleet`` command line: one subcommand per module under :mod:`fleet.commands`.

Exit codes: 0 done; 1 a run that failed (aborted, a backend that could not fly it, outputs that could
not be written); 2 a user's mistake (:class:`vehicles.errors.UserError`: a file, an option or a name
that cannot be used, or a file that cannot be opened), printed in one line; 130 interrupted; 141 stdout's
reader went away. Any other exception is a bug in helilab: its traceback is shown with a line saying so.
"""

from __future__ import annotations

import argparse
import os
import sys
import traceback
from importlib import import_module

from vehicles.errors import UserError

from .commands import common
from .commands.run import INTERRUPTED

BROKEN_PIPE = 141  # exit code when stdout's reader went away (128 + SIGPIPE), as shells report it
USER_ERROR = 2  # exit code of a user's mistake (as argparse's own usage errors)
BUG = 1
#: project URL labels (pyproject [project.urls]) under which bugs are reported, first found wins
REPORT_LABELS = ("issues", "bug tracker", "bugs", "source", "repository", "homepage")

#: subcommand modules, each exposing ``register(subparsers)``; the order is the order in --help
COMMANDS = ("model", "design", "run", "compare", "report", "plot", "sweep", "tune", "bus", "identify", "export",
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


def report_address() -> str:
    """Where to report a bug: the installed distribution's issue tracker (Project-URL), else its maintainers."""
    from importlib.metadata import PackageNotFoundError, metadata

    try:
        urls = metadata("helilab").get_all("Project-URL") or []
    except PackageNotFoundError:
        urls = []
    found = dict(reversed([part.strip() for part in url.split(",", 1)]) for url in urls if "," in url)
    by_label = {label.lower(): url for url, label in found.items()}
    for label in REPORT_LABELS:
        if label in by_label:
            return by_label[label]
    return "the helilab maintainers (the issue tracker of the repository you installed it from)"


def user_error(prefix: str, exc: BaseException) -> int:
    """One line ``PREFIX: error: message`` for a user's mistake; returns :data:`USER_ERROR`."""
    if isinstance(exc, OSError) and exc.filename is not None:  # a file the user named: which one and why
        text = f"{exc.filename}: {exc.strerror or exc}"
    else:
        text = str(exc)
    print(f"{prefix}: error: {text}", file=sys.stderr)
    return USER_ERROR


def bug(prefix: str) -> int:
    """The traceback of the exception being handled and a line saying it is a bug; returns :data:`BUG`."""
    traceback.print_exc()
    print(f"{prefix}: this is a bug in helilab {installed_version()}, not a mistake in your input; please report "
          f"it, with the command line and the traceback above, to {report_address()}", file=sys.stderr)
    return BUG


def is_user_error(exc: BaseException) -> bool:
    """A typed user error, or a file the user named that cannot be opened (an OSError naming its file)."""
    return isinstance(exc, UserError) or (isinstance(exc, OSError) and exc.filename is not None)


def main(argv: list[str] | None = None) -> int:
    try:
        parser = build_parser()  # lists the vehicle types: imports HELILAB_PLUGINS modules
    except Exception as exc:
        return user_error("fleet", exc) if is_user_error(exc) else bug("fleet")
    args = parser.parse_args(argv)
    prefix = common.PREFIX = f"fleet {args.command}"  # one prefix for every error (fleet.commands.common.fail)
    try:
        code = int(args.handler(args) or 0)
        sys.stdout.flush()  # inside the try: a reader that went away (| head) shows here, not at exit
        return code
    except BrokenPipeError:  # the reader of stdout closed it: stop quietly, as cat and grep do
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # the interpreter's final flush must not fail again
        return BROKEN_PIPE
    except KeyboardInterrupt:  # Ctrl-C outside a run's tick loop (design, writing): one line, no traceback
        print(f"{prefix}: interrupted", file=sys.stderr)
        return INTERRUPTED
    except Exception as exc:
        return user_error(prefix, exc) if is_user_error(exc) else bug(prefix)


if __name__ == "__main__":
    sys.exit(main())
