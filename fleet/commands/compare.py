"""``fleet compare``: run every strategy of an experiment on the same scenario, side by side."""

from __future__ import annotations

import argparse

from ..interrupts import Flown, Interrupts
from .common import add_experiment_args, add_strict_arg, error_table, fail, fly, out_dir, say
from .run import INTERRUPTED, announce_writing, write_outputs, write_unflown


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "compare", help="run every strategy of an experiment and compare their tracking errors",
        description="Design and run every strategy in design.strategies on the same scenario (same seed). "
        "Writes DIR/compare.json ({strategy: report}), DIR/design-<strategy>.json, one overlay figure per "
        "performance output, per-strategy logs and figures under DIR/<strategy>/, and prints a table like "
        "Liu & Nowotny's Table 10 with the change of each total against serial. Every strategy flies on the "
        "experiment's backend (bus runs write their processes' files to DIR/<strategy>/bus).",
    )
    add_experiment_args(p)
    add_strict_arg(p)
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
    from ..sanity import check
    from ..backend import get_backend
    from ..output import write_json, write_resolved_experiment

    exp = load_experiment(args.experiment)
    check(exp, args.strict, "compare")
    kind = get_backend(exp.backend.type)
    out = out_dir(args.out)
    write_resolved_experiment(out / "experiment.yaml", exp)
    names = [s.name for s in exp.strategies]
    backends = {name: kind.open(exp, args, out / name) for name in names}  # before the design; no folder yet
    with Interrupts() as guard:  # Ctrl-C: what was flown is written whole, nothing more is flown
        try:
            code = compare(args, exp, names, kind, backends, out, guard)
        except KeyboardInterrupt:  # while preparing or designing: the first strategy's report says so
            report = write_unflown(exp, names[0], out_dir(out / names[0]), guard, "while preparing the comparison "
                                   "(linearisation, designs)")
            write_json(out / "compare.json", {names[0]: report})
            code = INTERRUPTED
    return INTERRUPTED if guard.count and code == 0 else code


def compare(args: argparse.Namespace, exp, names: list[str], kind, backends: dict, out, guard: Interrupts) -> int:
    """Design and fly every strategy, write the comparison; the exit code."""
    from ..output import atomic, write_json
    from ..pipeline import design_strategies, prepare
    from ..plots import compare_figure, excited_channels

    prep = prepare(exp)
    designed = design_strategies(exp, prep, names, progress=not args.quiet)
    for name, design in designed.items():
        write_json(out / f"design-{name}.json", design.to_json())
    reports, logs, failed = {}, {}, []
    for name in names:
        guard.flying()  # the next Ctrl-C ends this strategy's run (unless one came while writing the last)
        if guard.count:
            break
        flown = fly(exp, prep, name, kind, Flown(backends[name], guard), progress=not args.quiet)
        if flown == INTERRUPTED and not reports:  # before the backend's first tick
            report = write_unflown(exp, name, out_dir(out / name), guard, f"before the {kind.name} run started")
            write_json(out / "compare.json", {name: report})
            return INTERRUPTED
        if isinstance(flown, int):  # the backend could not fly it (the message is printed): no comparison
            return flown
        log, report = flown
        announce_writing(guard, out / name, exp, name, log)
        unwritten = write_outputs(out_dir(out / name), exp, name, log, report)
        if unwritten:
            failed.append(f"{name}: cannot write {', '.join(unwritten)}")
        reports[name], logs[name] = report, log
        if not log.completed:
            failed.append(f"{name}: {log.status}: {log.message}")
        if log.status.startswith("interrupted"):  # Ctrl-C: the strategies flown so far are written, no more
            break
    guard.announce(f"writing compare.json{' and the comparison figures' if exp.outputs.figures else ''} in {out}",
                   any(r["status"].startswith("interrupted") for r in reports.values()))
    write_json(out / "compare.json", reports)
    if exp.outputs.figures:
        for k in excited_channels(exp, list(logs.values())):  # an output that never moves gets no figure
            channel = exp.channels[k]
            with atomic(out / f"compare-{channel}.png") as tmp:
                compare_figure(exp, logs, k, tmp)
    say(args, f"{exp.name}: {exp.description.strip()}\n" if exp.description else "")
    say(args, error_table(exp, reports))
    from ..closed_loop import closed_loop_text

    for name, rep in reports.items():
        if "closed_loop" in rep:
            say(args, f"{name}: " + closed_loop_text(rep["closed_loop"]))
    if designed:
        say(args, cost_summary(exp, designed))
    say(args, f"wrote {out}/compare.json, design-*.json, compare-*.png and one folder per strategy")
    if failed:
        fail(f"{exp.path}: " + "; ".join(failed))
        return INTERRUPTED if any(r["status"].startswith("interrupted") for r in reports.values()) else 1
    return 0
