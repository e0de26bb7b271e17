"""Design, simulate (batched) and report a list of runs; one flat result row per run.

This is what a sweep task or a tuning trial executes. A row holds the metrics of report.json,
computed by the same code (:func:`fleet.report.run_metrics`, vectorised over vehicles and
outputs), without writing the report itself. Runs of one scenario (its strategies) share the
resolved experiment, and runs of one design share its gains and closed-loop modes.

Row columns (units as in report.json; NaN where a value does not exist):

==========================  ============================================================================
column                      meaning
==========================  ============================================================================
scenario, strategy          scenario id (``s00017``) and strategy
<parameter name>            each swept value as drawn (the factor for ``relative: true``)
status                      ``completed``, ``aborted: non-finite state``, ``aborted: runaway state``, ``invalid``
message                     why a run was aborted ("... at t = 3.141 s ...") or invalid (design error ...)
aborted_at                  s, time of the last recorded tick of an aborted run
l2.<output>.<vehicle>       L2 tracking error of the vehicle (report.json ``errors``), completed runs only
total.<output>              sum over vehicles; followers.<output>: sum over vehicles not tracking r
peak.<vehicle>.<input>      max |u| (absolute input, its unit)
saturated                   share of logged ticks with some input at its limit (0 .. 1; :mod:`fleet.sweep.effort`)
input_use                   max |u - centre| / half-range of the inputs' limits (1 = at a limit)
effort_peak, effort_rms     max and rms of |u - hover trim| over ticks, vehicles, inputs (input units, V)
noise_rms                   rms of u minus its centred 0.1 s moving average (V)
overshoot|settling|rise     ``.<output>.<vehicle>``: step metrics of report.json (%, s from the step, s)
damping_min, slowest_tau    dominant closed-loop modes of the design model (:mod:`designs.modes`), -, s
cost                        the design's LQ cost trace(P X0)
==========================  ============================================================================
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from designs.errors import CostOrderingError
from designs.modes import dominant_modes

from ..closed_loop import design_system
from ..experiment import OWN, Experiment, ExperimentError, resolve_experiment
from ..memo import Memo, clear_all
from ..pipeline import Prepared, gains, prepare
from ..report import RunMetrics, run_metrics
from .batch import Run, simulate_many
from .effort import TruthInputs, effort_columns, input_use
from .scenarios import apply

NAN = float("nan")


@dataclass
class Unit:
    """One run: a scenario (assignments into the base document) flown with one strategy."""

    scenario: str
    strategy: str
    assignments: list[tuple[tuple, Any]] = field(default_factory=list)
    inputs: dict[str, float] = field(default_factory=dict)


#: design models and gains kept per process (least recently used dropped first): a sweep's tasks
#: that only change the truth plant (a Monte Carlo robustness sweep) design once per worker
_designs: Memo[Prepared] = Memo(32)


def prepared(exp: Experiment, doc: dict) -> Prepared:
    """The design models (and, once designed, the gains) of scenario ``exp`` (its document ``doc``),
    shared with every earlier scenario of this process whose design inputs are the same: experiment
    file, vehicle types and design parameters, topology, the design section and the control rate."""
    key = json.dumps([str(exp.path)] + [[v.vtype.name, v.design_params] for v in exp.vehicles]
                     + [doc.get("topology"), doc.get("design"), exp.run.control_rate], sort_keys=True)
    return _designs.get(key, lambda: prepare(exp))


def clear_design_cache() -> None:
    """Forget the shared designs and every other per-process memo (:func:`fleet.memo.clear_all`: vehicle
    truths, limits chains, sampled references): what a fresh worker starts with (benchmarks time that)."""
    clear_all()


def evaluate(base: dict, path: str, units: list[Unit], dominant_floor: float = 0.0) -> list[dict]:
    """Result rows of the units, in order. Never raises for a bad scenario: it becomes a row."""
    rows: list[dict | None] = [None] * len(units)
    pending = []
    scenarios: dict[str, tuple] = {}  # the units of one scenario (its strategies) share its experiment
    modes: dict[tuple, tuple[float, float, float]] = {}
    for j, unit in enumerate(units):
        key = repr(unit.assignments)
        try:
            if key not in scenarios:
                doc = apply(base, unit.assignments)
                exp = resolve_experiment(doc, Path(path), owned=True)  # apply's doc is this scenario's own
                scenarios[key] = (exp, prepared(exp, doc), TruthInputs.of(exp))
            exp, prep, truth = scenarios[key]
            K, laws = gains(exp, prep, unit.strategy)
        except (ExperimentError, ValueError, CostOrderingError) as exc:
            rows[j] = {**_head(unit), "status": "invalid", "message": str(exc)}
            continue
        pending.append((j, exp, prep, truth, Run(exp, K, prep.aug.Ce, prep.aug.De, prep.models, laws)))
    for (j, exp, prep, truth, _), log in zip(pending, _simulate([p[-1] for p in pending])):
        unit = units[j]
        if isinstance(log, Exception):
            rows[j] = {**_head(unit), "status": "invalid", "message": str(log)}
            continue
        design = (id(prep), unit.strategy)
        if design not in modes:
            modes[design] = design_modes(exp, prep, unit.strategy, dominant_floor)
        rows[j] = row(unit, exp, run_metrics(exp, log), log, modes[design], truth)
    return rows  # type: ignore[return-value]


def _simulate(runs: list[Run]) -> list:
    try:
        return simulate_many(runs)
    except ValueError:  # a run the simulator refuses: find it, run the others
        out = []
        for r in runs:
            try:
                out += simulate_many([r])
            except ValueError as exc:
                out.append(exc)
        return out


def _head(unit: Unit) -> dict:
    return {"scenario": unit.scenario, "strategy": unit.strategy, **unit.inputs}


def design_modes(exp: Experiment, prep: Prepared, strategy: str, dominant_floor: float = 0.0) -> tuple[float, float, float]:
    """(``damping_min``, ``slowest_tau`` s, ``cost``) of the strategy's design: the dominant modes of the
    design model's closed loop (the nominal one for a robust design) and trace(P X0); NaN for ``own``."""
    design = prep.designs.get(strategy) if strategy != OWN else None
    if design is None:
        return NAN, NAN, NAN
    system = design_system(exp, prep, strategy)
    zeta, tau = dominant_modes(np.linalg.eigvals(system.A - system.B @ design.K), system.sample_period,
                               dominant_floor)
    return zeta, tau, design.cost


def row(unit: Unit, exp: Experiment, metrics: RunMetrics, log, modes: tuple[float, float, float],
        truth: TruthInputs | None = None) -> dict:
    """The flat result row of one run (see the module docstring): ``metrics`` of its log
    (:func:`fleet.report.run_metrics`), ``modes`` of its design (:func:`design_modes`), ``truth``:
    the scenario's :class:`fleet.sweep.effort.TruthInputs` when the caller has them."""
    truth = truth or TruthInputs.of(exp)
    done = log.status == "completed"
    out = {**_head(unit), "status": log.status, "message": log.message,
           "aborted_at": NAN if done or not log.t.size else float(log.t[-1])}
    leaders = {e.follower for e in exp.edges if e.leader is None}
    for k, name in enumerate(exp.channels):
        errs = metrics.l2[:, k].tolist()
        for v, e in zip(exp.vehicles, errs):
            out[f"l2.{name}.{v.id}"] = e if done else NAN
        out[f"total.{name}"] = float(sum(errs)) if done else NAN
        out[f"followers.{name}"] = float(sum(e for i, e in enumerate(errs) if i not in leaders)) if done else NAN
    peaks = metrics.peak_input.tolist()
    for v, peak in zip(exp.vehicles, peaks):
        for j, sig in enumerate(v.vtype.inputs):
            out[f"peak.{v.id}.{sig.name}"] = peak[j]
    out["saturated"], out["input_use"] = input_use(exp, log, metrics.inputs, truth)
    out.update(effort_columns(exp, log, metrics.inputs, truth))
    steps = {metric: getattr(metrics.steps, key).tolist() for metric, key in
             (("overshoot", "overshoot_percent"), ("settling", "settling_time"), ("rise", "rise_time"))}
    for i, v in enumerate(exp.vehicles):
        for k, name in enumerate(exp.channels):
            step = done and metrics.not_a_step[k] is None  # not a step reference: no step metrics
            for metric, values in steps.items():
                out[f"{metric}.{name}.{v.id}"] = values[i][k] if step else NAN
    zeta, tau, cost = modes
    out.update(damping_min=zeta, slowest_tau=tau, cost=cost)
    return out
