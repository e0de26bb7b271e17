"""``fleet replay DIR``: republish a recorded run on the bus, at its recorded times."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..config.errors import UsageError
from .bus import add_connect, add_lowlatency, add_security


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="republish a recorded run on the bus (for the dashboard, demos, tests)",
                       description="Publish a run folder's log (log.npz) on the bus as its rigs and agents did: "
                       "per vehicle state, z, cmd and status at the recorded times (scaled by --speed), with a "
                       "liveliness token and metadata per vehicle (driver 'replay') and the run configuration, all "
                       "in the replay key space helilab/@replay/<fleet>/..., which no rig, agent or supervisor "
                       "reads: a subscriber there is shown a run without rigs. Refuses a fleet name in use (live "
                       "rigs or a run in progress), and 'fleet run' refuses a fleet with a replay on it.")
    p.add_argument("directory", type=Path, help="output directory of fleet run")
    p.add_argument("--speed", type=float, default=1.0, help="playback speed (default 1.0: recorded times)")
    p.add_argument("--fleet", help="fleet name to publish on (default: the experiment's name)")
    p.add_argument("--loop", action="store_true", help="start again at the end, until Ctrl-C")
    add_connect(p)
    add_security(p)
    add_lowlatency(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from ..bus.replay import ReplayError, replay
    from .bus import DEFAULT_ENDPOINT, security_of
    from .common import fail

    if not args.speed > 0:
        raise UsageError(f"--speed must be > 0, got {args.speed}")
    try:
        replay(args.directory, connect=args.connect or [DEFAULT_ENDPOINT], speed=args.speed, fleet=args.fleet,
               security=security_of(args), lowlatency=args.lowlatency, loop=args.loop, progress=not args.quiet)
    except ReplayError as exc:
        return fail(f"fleet replay {args.directory}: {exc}")
    return 0
