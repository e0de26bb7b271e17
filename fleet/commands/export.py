"""``fleet export DIR --format mcap|mat|csv|parquet``: a run's log for other tools."""

from __future__ import annotations

import argparse
from pathlib import Path

FORMATS = ("mcap", "mat", "csv", "parquet")  # fleet.export.FORMATS, repeated to keep --help light


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="export a run's log as MCAP, MATLAB .mat, CSV or Parquet",
                       description="Write the log of a run folder (simulation or bus run: log.npz, report.json) "
                       "in a format other tools open: MCAP (Foxglove, PlotJuggler, rerun; a JSON schema per "
                       "channel), MATLAB .mat (variables as in log.npz, units in a struct), CSV or Parquet (one "
                       "row per tick). Values are SI units and radians, as in log.npz; layouts: "
                       "docs/dashboard-export-replay.md, 'Exporting logs'.")
    p.add_argument("directory", type=Path, help="output directory of fleet run")
    p.add_argument("--format", required=True, choices=FORMATS, help="file format")
    p.add_argument("--out", type=Path, metavar="FILE", help="output file (default DIR/log.<format>)")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no summary line")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from ..export import export

    path = export(args.directory, args.format, args.out, progress=not args.quiet)
    if not args.quiet:
        print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB)")
    return 0
