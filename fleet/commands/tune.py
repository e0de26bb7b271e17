"""``fleet tune``: search diagonal Q and R with Optuna under closed-loop constraints."""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from ..config.errors import UsageError
from ..sweep import ENGINES
from .common import fail, out_dir, say
from .sweep import add_scheduler, security_of


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "tune", help="search the diagonal Q and R weights (Optuna) under damping/settling/input constraints",
        description="Tune the diagonal LQ weights of an experiment's strategies with Optuna (log-scale search, one "
        "set of weights per vehicle type). Objective: the followers' summed L2 error (or every vehicle's), summed "
        "over the strategies of a group, averaged over the plants of --robust. Constraints: every run completes, "
        "the design model's dominant closed-loop damping ratio >= --min-damping, every step response settles inside "
        "the run, optional overshoot and settling bounds, no input at its limit. Writes DIR/best.yaml (an experiment "
        "that `fleet run` flies directly), DIR/tune.json (best weights and metrics, start and best objective), "
        "DIR/convergence.png and DIR/study.db (the Optuna study: the same command resumes it).",
    )
    p.add_argument("experiment", type=Path, help="experiment YAML file")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory (created; resumes a study)")
    p.add_argument("--objective", choices=["followers_l2", "total_l2"], default="followers_l2",
                   help="followers_l2: followers' summed L2 tracking error (default); total_l2: every vehicle's")
    p.add_argument("--trials", type=int, default=200, help="finished trials per group, counting resumed ones (200)")
    p.add_argument("--sampler", choices=["tpe", "cmaes"], default="tpe", help="Optuna sampler (default tpe)")
    p.add_argument("--seed", type=int, default=0, help="sampler seed (default 0)")
    how = p.add_mutually_exclusive_group()
    how.add_argument("--per-strategy", dest="sharing", action="store_const", const="per", default="per",
                     help="every strategy gets its own weights (default)")
    how.add_argument("--shared", dest="sharing", action="store_const", const="shared",
                     help="one set of weights for all tuned strategies")
    p.add_argument("--group", action="append", metavar="S1,S2", default=[],
                   help="strategies sharing one set of weights, e.g. serial,decentralized (repeatable); the others "
                   "are tuned one by one")
    p.add_argument("--strategy", action="append", metavar="NAME", default=[],
                   help="tune only this strategy (repeatable; default: every strategy of the experiment)")
    p.add_argument("--robust", type=Path, metavar="SWEEP.yaml",
                   help="average the objective over this sweep file's plants (constraints hold for each)")
    p.add_argument("--min-damping", type=float, default=0.3, help="dominant closed-loop damping ratio >= (0.3)")
    p.add_argument("--dominant-rate", type=float, default=0.0, metavar="1/s",
                   help="modes slower than this decay rate always count as dominant (default: only the modes "
                   "within 10x of the slowest)")
    p.add_argument("--max-settling", type=float, metavar="S", help="2%% settling time after the step <= S seconds")
    p.add_argument("--allow-unsettled", action="store_true", help="do not require settling inside the run")
    p.add_argument("--max-overshoot", type=float, metavar="PCT", help="step overshoot <= PCT %%")
    p.add_argument("--allow-saturation", action="store_true", help="inputs may reach their limits")
    p.add_argument("--max-input", type=float, default=1.0, metavar="FRACTION",
                   help="peak input within this fraction of its half-range around the centre of its limits "
                   "(0.8: at most 4 V of +-5 V); default 1 (only: never at a limit)")
    p.add_argument("--q-range", type=float, nargs=2, default=(1e-3, 1e4), metavar=("LO", "HI"),
                   help="bounds of every diagonal Q entry (default 1e-3 1e4)")
    p.add_argument("--r-range", type=float, nargs=2, default=(1e-2, 1e2), metavar=("LO", "HI"),
                   help="bounds of every diagonal R entry (default 1e-2 1e2)")
    p.add_argument("--X0", choices=["identity", "step"],
                   help="X0 of the tuned strategies' LQ cost trace(P X0) (default: the experiment's). It shapes the "
                   "decentralized gain only: with 'step' that design may leave modes a step does not excite poorly damped")
    p.add_argument("--scalar-r", action="store_true",
                   help="R = r I: one weight for all inputs of a vehicle (twin motors; keeps symmetric loops symmetric)")
    p.add_argument("--engine", choices=ENGINES, default="serial",
                   help="serial: one trial after the other in this process (default; the same trials as an "
                   "earlier serial study with the same --seed); local: trials in parallel on a Dask LocalCluster; "
                   "dask: on an existing cluster (--scheduler). In parallel the sampler sees the running trials, "
                   "so the sequence of trials differs from the serial one")
    add_scheduler(p)
    p.add_argument("--workers", type=int, metavar="N", help="local engine: worker processes (default: one per core)")
    p.add_argument("--batch", type=int, default=1, metavar="M",
                   help="trials per task: their runs are simulated together (default 1)")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    p.set_defaults(handler=run)


def groups_of(args: argparse.Namespace, names: list[str]):
    from ..sweep.tune import Group

    chosen = args.strategy or names
    unknown = [s for s in chosen if s not in names]
    if unknown:
        raise UsageError(f"--strategy {unknown[0]}: not in the experiment's design.strategies ({', '.join(names)})")
    if args.sharing == "shared":
        return [Group(list(chosen))]
    groups, taken = [], set()
    for text in args.group:
        members = [s.strip() for s in text.split(",") if s.strip()]
        bad = [s for s in members if s not in chosen or s in taken]
        if bad or not members:
            raise UsageError(f"--group {text}: {bad[0] if bad else 'empty'} is not a tuned strategy or is "
                             f"already in a group")
        taken.update(members)
        groups.append(Group(members))
    return groups + [Group([s]) for s in chosen if s not in taken]


def run(args: argparse.Namespace) -> int:
    from ..experiment import OWN, load_experiment
    from ..sweep.figures import convergence_figure
    from ..sweep.scenarios import build_scenarios
    from ..sweep.spec import load_sweep
    from ..sweep.tune import PENALTY, Constraints, Space, Tuner, run_study, scored, with_weights
    from ..sweep.write import write_json, write_yaml

    exp = load_experiment(args.experiment)
    names = [s.name for s in exp.strategies]
    if names == [OWN]:
        return fail(f"{exp.path}: the fleet flies its own controllers; there are no LQ weights to tune")
    if args.trials < 1:
        return fail("--trials must be at least 1")
    if args.batch < 1:
        raise UsageError("--batch must be at least 1")
    if args.engine == "dask" and not args.scheduler:
        raise UsageError("--engine dask needs --scheduler tls://HOST:PORT")
    if args.scheduler:
        args.engine = "dask"
    security = security_of(args) if args.scheduler else None
    groups = groups_of(args, names)
    out = out_dir(args.out)
    constraints = Constraints(args.min_damping, args.dominant_rate, args.max_settling, not args.allow_unsettled,
                              args.max_overshoot, args.allow_saturation, args.max_input)
    tuner = Tuner(exp, Space.of(exp, args.q_range, args.r_range, args.scalar_r), constraints, args.objective, args.X0)
    if args.robust:
        tuner.scenarios = build_scenarios(load_sweep(args.robust), exp, tuner.base, args.robust)
    storage = f"sqlite:///{(out / 'study.db').resolve()}"
    doc, summary, studies = tuner.base, {}, {}
    t0 = time.perf_counter()
    for group in groups:
        study = run_study(tuner, group, args.trials, storage, args.sampler, args.seed, progress=not args.quiet,
                          engine=args.engine, scheduler=args.scheduler, workers=args.workers, batch=args.batch,
                          security=security)
        studies[group.name] = study
        best, start = scored(tuner, group, study, out / "study.db")  # what this process did not score, scored again
        weights = tuner.space.weights(best.params)
        doc = with_weights(doc, group.strategies, weights, args.X0)
        summary[group.name] = {
            "strategies": group.strategies, "trials": len(study.trials),
            "feasible_trials": sum(1 for t in study.trials if t.value is not None and t.value < PENALTY),
            "best_value": best.value, "best_feasible": best.value < PENALTY, "best_trial": best.number,
            "start_value": start.value, "start_feasible": start.value < PENALTY,
            "weights": {t: {"Q": w[0], "R": w[1]} for t, w in weights.items()},
            "best": best.details, "start": start.details,
        }
    seconds = time.perf_counter() - t0
    command = "fleet tune " + " ".join(sys.argv[2:]) if sys.argv[1:2] == ["tune"] else "fleet tune (API)"
    doc["description"] = (doc.get("description", "").strip() + f"\nWeights from: {command}").strip()
    write_yaml(out / "best.yaml", doc)
    write_json(out / "tune.json", {
        "experiment": str(exp.path), "objective": args.objective, "sampler": args.sampler, "seed": args.seed,
        "engine": args.engine, "batch": args.batch,
        "X0": args.X0,
        "constraints": vars(constraints), "robust": str(args.robust) if args.robust else None,
        "scenarios": len(tuner.scenarios) or 1, "seconds_this_session": seconds, "penalty": PENALTY,
        "conventions": "Q on [states, integrals of the tracking errors], R on inputs, SI units (rad, rad/s, rad s, V); "
                       "u = u0 - K x_aug; objective in the report's L2 units (deg*s^0.5 or m*s^0.5)",
        "groups": summary})
    convergence_figure(studies, PENALTY, out / "convergence.png")
    for name, s in summary.items():
        say(args, _line(name, s))
    say(args, f"wrote {out}/best.yaml (fly it: fleet compare {out}/best.yaml --out DIR), tune.json, convergence.png, "
              f"study.db ({seconds:.1f} s)")
    infeasible = [n for n, s in summary.items() if not s["best_feasible"]]
    return fail(f"no feasible weights found for {', '.join(infeasible)}; more --trials or looser constraints")\
        if infeasible else 0


def _line(name: str, s: dict) -> str:
    d = (s["best"] or {}).get("strategies", {})
    parts = []
    for strategy, m in d.items():
        settle = m["settling_max"]
        parts.append(f"{strategy}: objective {m['objective']:.4g}, damping {m['damping_min']:.3f}, settling "
                     + ("none" if settle is None else "never" if math.isnan(settle) else f"{settle:.2f} s")
                     + (f", overshoot {m['overshoot_max']:.1f} %" if m["overshoot_max"] is not None else "")
                     + (f", input use {m['input_use']:.0%}" if math.isfinite(m.get("input_use", math.nan)) else ""))
    start = s["start_value"]
    return (f"{name}: best {s['best_value']:.5g} (trial {s['best_trial']}, {s['feasible_trials']}/{s['trials']} "
            f"feasible; start {start:.5g}{'' if s['start_feasible'] else ' infeasible'})\n  " + "\n  ".join(parts))
