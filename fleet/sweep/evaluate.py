"""Design, simulate (batched) and report a list of runs; one flat result row per run.

This is what a sweep task or a tuning trial executes. Reports come from
:func:`fleet.pipeline.strategy_report` (the code ``fleet run`` uses); the row flattens them.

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
saturated                   share of logged ticks with some input at its limit (0 .. 1)
input_use                   max |u - centre| / half-range of the inputs' limits (1 = at a limit)
effort_peak, effort_rms     max and rms of |u - hover trim| over ticks, vehicles, inputs (input units, V)
noise_rms                   rms of u minus its centred 0.1 s moving average (V; :mod:`fleet.sweep.effort`)
overshoot|settling|rise     ``.<output>.<vehicle>``: step metrics of report.json (%, s from the step, s)
damping_min, slowest_tau    dominant closed-loop modes of the design model (:mod:`designs.modes`), -, s
cost                        the design's LQ cost trace(P X0)
==========================  ============================================================================
"""

from __future__ import annotations

import json
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from designs.errors import CostOrderingError
from designs.modes import dominant_modes

from ..closed_loop import design_system
from ..experiment import OWN, Experiment, ExperimentError, resolve_experiment
from ..pipeline import Prepared, gains, prepare, strategy_report
from .batch import Run, simulate_many
from .effort import effort_columns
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
DESIGN_CACHE = 32
_designs: OrderedDict[str, Prepared] = OrderedDict()


def prepared(exp: Experiment, doc: dict) -> Prepared:
    """The design models (and, once designed, the gains) of scenario ``exp`` (its document ``doc``),
    shared with every earlier scenario of this process whose design inputs are the same: experiment
    file, vehicle types and design parameters, topology, the design section and the control rate."""
    key = json.dumps([str(exp.path)] + [[v.vtype.name, v.design_params] for v in exp.vehicles]
                     + [doc.get("topology"), doc.get("design"), exp.run.control_rate], sort_keys=True)
    if key in _designs:
        _designs.move_to_end(key)
    else:
        _designs[key] = prepare(exp)
        while len(_designs) > DESIGN_CACHE:
            _designs.popitem(last=False)
    return _designs[key]


def clear_design_cache() -> None:
    """Forget the shared designs (benchmarks time a design from scratch)."""
    _designs.clear()


def evaluate(base: dict, path: str, units: list[Unit], dominant_floor: float = 0.0) -> list[dict]:
    """Result rows of the units, in order. Never raises for a bad scenario: it becomes a row."""
    rows: list[dict | None] = [None] * len(units)
    pending = []
    for j, unit in enumerate(units):
        try:
            doc = apply(base, unit.assignments)
            exp = resolve_experiment(doc, Path(path))
            prep = prepared(exp, doc)
            K, laws = gains(exp, prep, unit.strategy)
        except (ExperimentError, ValueError, CostOrderingError) as exc:
            rows[j] = {**_head(unit), "status": "invalid", "message": str(exc)}
            continue
        pending.append((j, exp, prep, Run(exp, K, prep.aug.Ce, prep.aug.De, prep.models, laws)))
    for (j, exp, prep, run), log in zip(pending, _simulate([p[3] for p in pending])):
        unit = units[j]
        if isinstance(log, Exception):
            rows[j] = {**_head(unit), "status": "invalid", "message": str(log)}
            continue
        log.meta.setdefault("strategy", unit.strategy)
        report = strategy_report(exp, prep, unit.strategy, run.K, run.laws, log)
        rows[j] = row(unit, exp, prep, report, log, dominant_floor)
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


def row(unit: Unit, exp: Experiment, prep: Prepared, report: dict, log, dominant_floor: float = 0.0) -> dict:
    """The flat result row of one run's report (see the module docstring)."""
    done = report["status"] == "completed"
    out = {**_head(unit), "status": report["status"], "message": report["message"],
           "aborted_at": NAN if done or not log.t.size else float(log.t[-1])}
    leaders = {e.follower for e in exp.edges if e.leader is None}
    for name in exp.channels:
        errs = report["errors"][name]
        for v, e in zip(exp.vehicles, errs):
            out[f"l2.{name}.{v.id}"] = e if done else NAN
        out[f"total.{name}"] = report["totals"][name] if done else NAN
        out[f"followers.{name}"] = float(sum(e for i, e in enumerate(errs) if i not in leaders)) if done else NAN
    for v, rep_v in zip(exp.vehicles, report["vehicles"]):
        for sig, peak in rep_v["peak_input"].items():
            out[f"peak.{v.id}.{sig}"] = NAN if peak["value"] is None else peak["value"]
    out["saturated"], out["input_use"] = input_use(exp, log)
    out.update(effort_columns(exp, log))
    for v, rep_v in zip(exp.vehicles, report["vehicles"]):
        for name, o in rep_v["outputs"].items():
            step = o["step_response"] or {}
            for metric, key in (("overshoot", "overshoot_percent"), ("settling", "settling_time"), ("rise", "rise_time")):
                value = step.get(key)
                out[f"{metric}.{name}.{v.id}"] = NAN if value is None or not done else float(value)
    design = prep.designs.get(unit.strategy) if unit.strategy != OWN else None
    if design is not None:  # the closed loop of the design model (the nominal one for a robust design)
        system = design_system(exp, prep, unit.strategy)
        zeta, tau = dominant_modes(np.linalg.eigvals(system.A - system.B @ design.K), system.sample_period,
                                   dominant_floor)
    else:
        zeta, tau = NAN, NAN
    out.update(damping_min=zeta, slowest_tau=tau, cost=design.cost if design else NAN)
    return out


def input_use(exp: Experiment, log) -> tuple[float, float]:
    """(share of logged ticks at which some input sits at its saturation limit, the largest
    |u - centre| / half-range over inputs and ticks: 1 = at a limit). NaN without limits."""
    width = log.u.shape[2] if log.u.ndim == 3 else 0
    lo, hi = np.full((exp.N, width), np.nan), np.full((exp.N, width), np.nan)  # NaN: no limit (never counts)
    for i, v in enumerate(exp.vehicles):
        if v.plant.saturation:
            limits = v.vtype.input_limits(v.vtype.make_params([v.params], [f"fleet[{i}].params"]))
            lo[i, : v.vtype.m], hi[i, : v.vtype.m] = limits[0][0], limits[1][0]
    if not log.t.size or np.isnan(hi).all():
        return NAN, NAN
    tol = 1e-9 * (1.0 + np.abs(hi) + np.abs(lo))
    u = log.u  # (T, N, width), NaN-padded: NaN compares False and is skipped by nanmax
    hit = ((u >= hi - tol) | (u <= lo + tol)).any(axis=(1, 2))
    share = np.nanmax(np.abs(u - (hi + lo) / 2) / ((hi - lo) / 2))
    return float(hit.mean()), float(share)
