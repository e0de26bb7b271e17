"""``fleet identify``: fit physical parameters of one vehicle to a recorded run (see :mod:`fleet.identify.fit`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..identify import LAG


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "identify", help="fit a vehicle's physical parameters to a recorded run -> parameter-set YAML + figure",
        description="Prediction-error least squares of the vehicle's own nonlinear model on a run written by "
        "`fleet run` (LOG_DIR/log.npz and experiment.yaml; fly e.g. experiments/identify_tandem3dof.yaml). The "
        "record is cut into windows of --horizon seconds, each predicted from its measured start state on the "
        "recorded inputs; the last --holdout fraction only validates (fit % per state). Start values: the "
        "vehicle's design_params in the run. Writes a parameter set usable as `params: FILE` in an experiment, "
        "with the estimates, 95 % intervals and fit percentages, and a PNG of measured vs predicted states. "
        "A parameter the record does not determine is refused, by name.",
    )
    p.add_argument("log_dir", type=Path, metavar="LOG_DIR", help="output directory of `fleet run`")
    p.add_argument("--vehicle", required=True, metavar="ID", help="vehicle id in the run (e.g. heli2)")
    p.add_argument("--params", required=True, nargs="+", metavar="NAME",
                   help=f"parameters to fit: the vehicle type's parameter names, and/or {LAG} (s)")
    p.add_argument("--out", type=Path, metavar="FILE", help="parameter-set YAML (default LOG_DIR/ID-identified.yaml); "
                   "the figure goes next to it as FILE.png")
    p.add_argument("--holdout", type=float, default=0.3, help="held-out tail fraction for validation (default 0.3)")
    p.add_argument("--horizon", type=float, default=0.5, help="prediction window in seconds (default 0.5)")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no table")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from ..progress import bar

    from ..identify.fit import IdentificationError, identify, load_record
    from ..identify.report import prediction_figure, write_parameter_set

    try:
        rec = load_record(args.log_dir, args.vehicle)
        with bar(desc=f"identify {args.vehicle}", unit=" model runs", disable=args.quiet, leave=False) as shown:
            result = identify(rec, args.params, holdout=args.holdout, horizon=args.horizon,
                              on_eval=lambda: shown.update(1))
    except IdentificationError as exc:
        print(f"fleet identify: {exc}", file=sys.stderr)
        return 2
    out = args.out or args.log_dir / f"{args.vehicle}-identified.yaml"
    write_parameter_set(out, result)
    figure = prediction_figure(rec, result, out.with_suffix(".png"))
    if not args.quiet:
        print(f"{'parameter':<12}{'start':>12}{'estimate':>14}{'95 % interval (+-)':>20}  unit")
        for e in result.estimates:
            print(f"{e.name:<12}{e.start:>12.6g}{e.value:>14.7g}{1.96 * e.sd:>20.3g}  {e.unit}")
        print("fit on the held-out tail (%): " + ", ".join(f"{k} {v:.1f}" for k, v in result.fit_percent.items()))
        if rec.simulated:
            print("note: a simulated run logs the TRUE states (no encoder quantisation or noise), so this fit is "
                  "noise-free; a rig's log holds what its sensors read (tests/test_identify.py fits such states)")
        print(f"wrote {out} and {figure}")
    return 0
