"""``fleet design``: compute the LQ gains of an experiment's strategies and write them as JSON."""

from __future__ import annotations

import argparse

from .common import add_experiment_args, add_strategy_arg, chosen_strategies, out_dir, say


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "design", help="compute serial / decentralized / centralized LQ gains: DIR/design-<strategy>.json",
        description="Build the augmented serial-tracking system of the experiment's fleet and compute the "
        "gains of each strategy (u = -K x_aug on deviations from trim). Writes one DIR/design-<strategy>.json "
        "each and prints the cost of every strategy and its ratio to the centralized cost.",
    )
    add_experiment_args(p)
    add_strategy_arg(p, "strategy to design, one the experiment names (repeatable; default: all of "
                     "design.strategies)", repeatable=True)
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from ..experiment import load_experiment
    from ..output import write_json
    from ..pipeline import design_strategies, prepare

    exp = load_experiment(args.experiment)
    out = out_dir(args.out)
    names = chosen_strategies(exp, args.strategy) if args.strategy else None
    prep = prepare(exp)
    result = design_strategies(exp, prep, names, progress=not args.quiet)
    if not result:
        say(args, f"{exp.path}: every vehicle flies its own controller; there is no coordinated design")
        return 0
    for name, design in result.items():
        write_json(out / f"design-{name}.json", design.to_json())
    from ..pipeline import comparable_strategies

    central = prep.designs.get("centralized")
    # a cost is divided by the centralized one only when both use the same weights (Q, R, X0)
    same = set(comparable_strategies(exp, ["centralized", *[n for n in result if n != "centralized"]])) \
        if central is not None else set()
    say(args, f"{'strategy':<15}{'cost trace(P X0)':>18}{'/ centralized':>15}{'iterations':>12}{'seconds':>10}")
    for name, design in result.items():
        ratio = f"{design.cost / central.cost:.4f}" if name in same else "-"
        its = design.iterations if design.iterations is not None else "-"
        note = "  (own weights: not comparable)" if central is not None and name not in same else ""
        say(args, f"{name:<15}{design.cost:>18.6g}{ratio:>15}{its:>12}{design.seconds:>10.3f}{note}")
    say(args, f"wrote {', '.join(f'design-{n}.json' for n in result)} in {out}")
    return 0
