"""``fleet compare``: run every strategy of an experiment on the same scenario, side by side."""

from __future__ import annotations

import argparse

from .common import add_experiment_args, error_table, fail, out_dir, say


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "compare", help="run every strategy of an experiment and compare their tracking errors",
        description="Design and run every strategy in design.strategies on the same scenario (same seed). "
        "Writes DIR/compare.json ({strategy: report}), DIR/design-<strategy>.json, one overlay figure per "
        "performance output, per-strategy logs and figures under DIR/<strategy>/, and prints a table like "
        "Liu & Nowotny's Table 10 with the change of each total against serial.",
    )
    add_experiment_args(p)
    p.set_defaults(handler=run)


def cost_summary(exp, designed: dict) -> str:
    """One line per strategy: LQ cost trace(P X0) and which costs were checked for ordering."""
    from ..pipeline import comparable_strategies

    ordered = comparable_strategies(exp, list(designed))
    lines = ["design cost trace(P X0):"]
    for name, d in designed.items():
        note = "" if name in ordered else "  (own weights: not comparable)"
        lines.append(f"  {name:<14}{d.cost:>14.6g}{note}")
    if len(ordered) > 1:
        lines.append("  ordering J_centralized <= J_decentralized <= J_serial checked for: " + ", ".join(ordered))
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> int:
    from ..experiment import load_experiment
    from ..output import write_json, write_log, write_resolved_experiment
    from ..pipeline import design_strategies, prepare, run_strategy
    from ..plots import compare_figure, run_figure

    exp = load_experiment(args.experiment)
    out = out_dir(args.out)
    write_resolved_experiment(out / "experiment.yaml", exp)
    prep = prepare(exp)
    names = [s.name for s in exp.strategies]
    designed = design_strategies(exp, prep, names, progress=not args.quiet)
    for name, design in designed.items():
        write_json(out / f"design-{name}.json", design.to_json())
    reports, logs, failed = {}, {}, []
    for name in names:
        log, report = run_strategy(exp, prep, name, progress=not args.quiet)
        sub = out_dir(out / name)
        write_log(sub / "log.npz", exp, name, log)
        write_json(sub / "report.json", report)
        if exp.outputs.figures:
            run_figure(exp, name, log, sub / f"{exp.name}-{name}.png")
        reports[name], logs[name] = report, log
        if not log.completed:
            failed.append(f"{name}: {log.message}")
    write_json(out / "compare.json", reports)
    if exp.outputs.figures:
        for k, channel in enumerate(exp.channels):
            compare_figure(exp, logs, k, out / f"compare-{channel}.png")
    say(args, f"{exp.name}: {exp.description.strip()}\n" if exp.description else "")
    say(args, error_table(exp, reports))
    from ..closed_loop import closed_loop_text

    for name, rep in reports.items():
        if "closed_loop" in rep:
            say(args, f"{name}: " + closed_loop_text(rep["closed_loop"]))
    if designed:
        say(args, cost_summary(exp, designed))
    say(args, f"wrote {out}/compare.json, design-*.json, compare-*.png and one folder per strategy")
    return fail("; ".join(failed)) if failed else 0
