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
                       "every vehicle lands. The page's data and the stop need the token printed at start-up (or the "
                       "password of --password-file); the stop has its own port (--stop-port), so that no page "
                       "traffic delays it. Only pages of the dashboard's own origin are served (--allow-origin). "
                       "With DIR, browse a finished run's log with the same views instead.")
    p.add_argument("directory", type=Path, nargs="?", help="a finished run folder to browse (no bus)")
    add_connect(p)
    p.add_argument("--fleet", default="*", help="only this fleet (default: every fleet on the bus)")
    p.add_argument("--listen", default="127.0.0.1:8050", metavar="HOST:PORT",
                   help="where the web server listens (default 127.0.0.1:8050; other hosts only if told)")
    p.add_argument("--password-file", type=Path, metavar="FILE",
                   help="file holding the lab password that stop needs (default: a random token, printed)")
    p.add_argument("--rate", type=float, default=30.0, help="updates per second sent to the page (default 30)")
    p.add_argument("--stop-port", type=int, metavar="PORT",
                   help="port of the stop endpoint, on the --listen host (default: the page's port + 1)")
    p.add_argument("--allow-origin", action="append", default=[], metavar="ORIGIN",
                   help="also accept pages of this origin, e.g. https://lab.example:8443 behind a TLS proxy "
                   "(repeatable; default: the dashboard's own origin only)")
    p.add_argument("--max-clients", type=int, default=8, metavar="N", help="pages connected at once (default 8)")
    add_security(p)
    add_lowlatency(p)
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from ..dashboard.guard import check_origin
    from ..dashboard.server import serve
    from .bus import DEFAULT_ENDPOINT, security_of

    host, _, port = args.listen.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise UsageError(f"--listen {args.listen!r}: expected HOST:PORT, e.g. 127.0.0.1:8050")
    if not 1 <= args.rate <= 120:
        raise UsageError(f"--rate {args.rate:g}: expected 1 to 120 updates per second")
    if args.stop_port is not None and not 0 < args.stop_port < 65536:
        raise UsageError(f"--stop-port {args.stop_port}: expected a port, 1 to 65535")
    if not 1 <= args.max_clients <= 64:
        raise UsageError(f"--max-clients {args.max_clients}: expected 1 to 64 pages")
    serve(host.strip("[]"), int(port), directory=args.directory, connect=args.connect or [DEFAULT_ENDPOINT],
          fleet=args.fleet, security=None if args.directory else security_of(args), lowlatency=args.lowlatency,
          password_file=args.password_file, rate=args.rate, stop_port=args.stop_port,
          allow_origins=[check_origin(o) for o in args.allow_origin], max_clients=args.max_clients)
    return 0
