"""``fleet sweep``: run an experiment over a grid or a Monte Carlo set of scenarios."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from ..sweep import ENGINES
from . import common
from .common import fail, say


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep", help="run an experiment over many scenarios (grid or seeded random), on Dask or in process",
        description="Run every scenario of SWEEP.yaml (parameters of chosen vehicles, plant options, references, "
        "weights; see docs/sweeps-tuning.md) with each strategy, batched, on a Dask LocalCluster (default), an existing "
        "Dask cluster or in this process. Writes DIR/results.parquet and DIR/results.csv (one row per scenario and "
        "strategy: inputs, status, L2 errors, totals, peak inputs, step metrics, damping), DIR/summary.json (per "
        "strategy mean, median, 95th percentile, share of aborted runs) and figures. A killed sweep keeps its "
        "finished rows: the same command resumes it.",
    )
    p.add_argument("experiment", type=Path, help="experiment YAML file")
    p.add_argument("--over", type=Path, required=True, metavar="SWEEP.yaml", help="sweep file: what varies")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory (created; resumes)")
    p.add_argument("--engine", choices=ENGINES, default="local",
                   help="local: a Dask LocalCluster on this machine (default); dask: an existing cluster "
                   "(--scheduler); serial: this process, no Dask")
    add_scheduler(p)
    p.add_argument("--workers", type=int, metavar="N", help="local engine: worker processes (default: one per core)")
    p.add_argument("--batch", type=int, metavar="M", help="scenarios per task (default: automatic, at most 8)")
    p.add_argument("--dominant-rate", type=float, default=0.0, metavar="1/s",
                   help="damping_min column: modes slower than this always count as dominant")
    p.add_argument("--no-figures", action="store_true", help="no PNG figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    p.set_defaults(handler=run)


def add_scheduler(p: argparse.ArgumentParser) -> None:
    """--scheduler and the TLS credentials of a shared Dask scheduler (fleet sweep, fleet tune)."""
    p.add_argument("--scheduler", metavar="tls://HOST:PORT", help="address of a running Dask scheduler (--engine dask)")
    p.add_argument("--tls-ca", type=Path, metavar="FILE", help="--engine dask: CA certificate (PEM) of a tls:// scheduler")
    p.add_argument("--tls-cert", type=Path, metavar="FILE", help="--engine dask: this client's certificate (PEM)")
    p.add_argument("--tls-key", type=Path, metavar="FILE", help="--engine dask: this client's private key (PEM)")


def security_of(args: argparse.Namespace):
    """The shared scheduler's credentials (None without --tls-*); a warning for an unauthenticated tcp:// one."""
    from ..config.errors import UsageError
    from ..sweep.engines import tls_security

    given = [args.tls_ca, args.tls_cert, args.tls_key]
    if any(given) and not all(given):
        raise UsageError("--tls-ca, --tls-cert and --tls-key go together")
    if all(given):
        return tls_security(args.tls_ca, args.tls_cert, args.tls_key)
    if args.scheduler and args.scheduler.startswith("tcp://"):
        print(f"{common.PREFIX}: warning: --scheduler {args.scheduler} is not authenticated: any process that reaches "
              "it runs code in its workers (use a tls:// scheduler with --tls-ca, --tls-cert, --tls-key; see "
              "docs/input-limits.md)", file=sys.stderr)
    return None


def run(args: argparse.Namespace) -> int:
    from ..sweep.run import run_sweep

    if args.engine == "dask" and not args.scheduler:
        return fail("--engine dask needs --scheduler tls://HOST:PORT")
    if args.scheduler and args.engine != "dask":
        args.engine = "dask"
    try:
        result = run_sweep(args.experiment, args.over, args.out, args.engine, args.scheduler, args.workers,
                           args.batch, progress=not args.quiet, figures=not args.no_figures,
                           dominant_rate=args.dominant_rate, security=security_of(args) if args.scheduler else None)
    except KeyboardInterrupt:
        print(f"interrupted: the finished scenarios are kept in {args.out}/parts; run the same command to resume")
        return 130
    if result.skipped:
        say(args, f"resumed: {result.skipped} scenarios were already finished")
    rate = result.ran / result.seconds if result.seconds > 0 else math.nan
    say(args, f"{result.ran} scenarios in {result.seconds:.1f} s ({rate:.2f} scenarios/s)")
    say(args, summary_table(result.summary))
    say(args, f"wrote {args.out}/results.parquet, results.csv, summary.json"
              + (", " + ", ".join(p.name for p in result.figures) if result.figures else ""))
    return 0


def summary_table(summary: dict) -> str:
    per = summary["strategies"]
    keys = sorted({k for s in per.values() for k in s if k.startswith(("followers.", "total."))})
    size = {k: max((s[k]["mean"] for s in per.values() if s.get(k)), default=0.0) for k in keys}
    keys = [k for k in keys if size[k] > 1e-6 * max(size.values(), default=0.0)]  # outputs the sweep excites
    lines = []
    for key in keys:
        lines.append(f"{key}  (mean / median / p95 over completed runs)")
        for name, s in per.items():
            st = s.get(key)
            cells = f"{st['mean']:10.4g} {st['median']:10.4g} {st['p95']:10.4g}" if st else f"{'-':>32}"
            lines.append(f"  {name:<14}{cells}   {s['completed']}/{s['runs']} completed"
                         + (f", {s['share_failed']:.0%} aborted or invalid" if s["share_failed"] else ""))
    return "\n".join(lines)
