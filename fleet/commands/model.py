"""``fleet model``: print a vehicle type's trim and linearisation."""

from __future__ import annotations

import argparse
import json

import vehicles

from ..config.errors import UsageError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "model",
        help="print a vehicle's trim and linearisation (A, B, H)",
        description="Print the trim (x0, u0) and the analytic linearisation dx' = A dx + B du, dz = H dx "
        "of one vehicle instance. SI units, radians.",
    )
    p.add_argument("vehicle", help=f"vehicle type: {', '.join(vehicles.type_names())}")
    p.add_argument("--params", metavar="FILE_OR_SET", help="parameter set (shipped name or YAML file)")
    p.add_argument("--set", dest="overrides", metavar="KEY=VALUE", action="append", default=[],
                   help="override one parameter (repeatable), e.g. --set m_h=1.6")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    p.set_defaults(handler=run)


def parse_overrides(items: list[str]) -> dict[str, float]:
    import yaml

    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise UsageError(f"--set {item!r}: expected KEY=VALUE")
        try:
            out[key.strip()] = float(yaml.safe_load(value))
        except (TypeError, ValueError, yaml.YAMLError):
            raise UsageError(f"--set {item!r}: value must be a number") from None
    return out


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from ..experiment import load_param_set

    vtype = vehicles.get_type(args.vehicle)
    base = load_param_set(args.params or vtype.default_param_set, vtype)  # a file: the bounded YAML reader
    params = vehicles.instance_params(vtype, [base], [parse_overrides(args.overrides)], ["params"])
    model = vtype.linearise(params)[0]
    if args.json:
        print(json.dumps(model.to_dict()))
        return 0
    print(f"{vtype.name}: {vtype.description}")
    print("\nparameters")
    for spec in vtype.parameters:
        print(f"  {spec.name:<10} {model.params[spec.name]:>12.6g} {spec.unit:<8} {spec.description}")
    print("\ntrim")
    for sig, value in zip(vtype.states, model.x0):
        print(f"  x0 {sig.name:<16} {value:>12.6g} {sig.unit}")
    for sig, value in zip(vtype.inputs, model.u0):
        print(f"  u0 {sig.name:<16} {value:>12.6g} {sig.unit}")
    _matrix("A", model.A, [s.name for s in vtype.states], [s.name for s in vtype.states])
    _matrix("B", model.B, [s.name for s in vtype.states], [s.name for s in vtype.inputs])
    _matrix("H", model.H, [s.name for s in vtype.outputs], [s.name for s in vtype.states])
    eig = np.linalg.eigvals(model.A)
    print("\nopen-loop eigenvalues: " + ", ".join(f"{e.real:.4g}{e.imag:+.4g}j" if e.imag else f"{e.real:.4g}" for e in eig))
    return 0


def _matrix(title: str, M, rows: list[str], cols: list[str]) -> None:
    width = max(10, max(len(c) for c in cols) + 1)
    print(f"\n{title}" + " " * (17 - len(title)) + "".join(f"{c:>{width}}" for c in cols))
    for name, row in zip(rows, M):
        print(f"  {name:<15}" + "".join(f"{v:>{width}.4g}" for v in row))
