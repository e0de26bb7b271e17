"""``fleet dashboard``: the lab's live view of the bus in a browser, with an emergency stop."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..config.errors import UsageError
from .bus import add_connect, add_lowlatency, add_security


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("dashboard", help="live web dashboard of the rigs on the bus, with an emergency stop",
                       description="Serve a web page that shows, live, every rig of the bus: outputs against the "
                       "command they track, inputs against their limits, safety state, link health (latency "
                       "p50/p99, misses, lost commands over the last seconds), run progress, and the list of "
                       "rigs. The STOP button (or the Space key) publishes ABORT on the fleet's control key: "
                       "every vehicle lands. Stop needs the token printed at start-up (or the password of "
                       "--password-file). With DIR, browse a finished run's log with the same views instead.")
    p.add_argument("directory", type=Path, nargs="?", help="a finished run folder to browse (no bus)")
    add_connect(p)
    p.add_argument("--fleet", default="*", help="only this fleet (default: every fleet on the bus)")
    p.add_argument("--listen", default="127.0.0.1:8050", metavar="HOST:PORT",
                   help="where the web server listens (default 127.0.0.1:8050; other hosts only if told)")
    p.add_argument("--password-file", type=Path, metavar="FILE",
                   help="file holding the lab password that stop needs (default: a random token, printed)")
    p.add_argument("--rate", type=float, default=30.0, help="updates per second sent to the page (default 30)")
    add_security(p)
    add_lowlatency(p)
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from ..dashboard.server import serve
    from .bus import DEFAULT_ENDPOINT, security_of

    host, _, port = args.listen.rpartition(":")
    if not host or not port.isdigit():
        raise UsageError(f"--listen {args.listen!r}: expected HOST:PORT, e.g. 127.0.0.1:8050")
    if not 1 <= args.rate <= 120:
        raise UsageError(f"--rate {args.rate:g}: expected 1 to 120 updates per second")
    serve(host.strip("[]"), int(port), directory=args.directory, connect=args.connect or [DEFAULT_ENDPOINT],
          fleet=args.fleet, security=None if args.directory else security_of(args), lowlatency=args.lowlatency,
          password_file=args.password_file, rate=args.rate)
    return 0
