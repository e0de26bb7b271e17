"""Batched simulation: M runs (scenario x strategy) of one experiment flown as one stacked fleet.

The runs fly through the simulator's own harness (:mod:`fleet.sim.harness`): each run is prepared
as ``fleet run`` prepares it (its take-off from rest included), the runs that share a time grid and
transport delay (:func:`fleet.sim.harness.stack_key`) are stacked into one big fleet of sum(N_j)
vehicles (plant arrays concatenated, the gains K, error maps Ce, De and feedforwards F block-diagonal,
each run with its own reference columns, trims, limits, noise streams, encoder steps and differenced
rates: :func:`fleet.sim.stacking.stack`) and flown by the same compiled chunks. Every run therefore
executes the same floating-point operations as :func:`fleet.sim.runner.simulate` on its own, and its
log and report are bit for bit those of ``fleet run`` (tests/test_sweep_batch.py proves it).

The kernels stop the whole stack at the first non-finite or runaway state; the run(s) that
caused it keep their log up to that tick (exactly what their single run records) and the
others are prepared and flown again from t = 0 without them, so one divergent scenario is a result
("aborted at t = ..."), never lost work for the rest beyond that restart.
"""

from __future__ import annotations

from ..runlog import RunLog
from ..sim.harness import Prepared, Run, SimulationDiverged, fly, prepare, stack_key

__all__ = ["Run", "simulate_many"]


def simulate_many(runs: list[Run]) -> list[RunLog]:
    """Simulate every run (stacked where their time grids agree); one RunLog per run, in order.

    Divergent runs (and failed take-offs) come back with ``status`` aborted and ``message`` "... at
    t = ... s", as :class:`fleet.sim.harness.SimulationDiverged` would carry them; nothing is raised for
    them. A Ctrl-C is not caught (a sweep's task is then lost, not recorded as interrupted).
    """
    logs: list[RunLog | None] = [None] * len(runs)
    groups: dict[tuple, list[int]] = {}
    prepared: dict[int, Prepared] = {}
    for j, run in enumerate(runs):
        part = _prepared(run)
        if isinstance(part, RunLog):
            logs[j] = part
            continue
        prepared[j] = part
        groups.setdefault(stack_key(run.exp, part.delay), []).append(j)
    for members in groups.values():
        pending = members
        while pending:  # bounded: every pass finishes all runs or removes at least one divergent run
            finished = fly([prepared.pop(j, None) or _prepared(runs[j]) for j in pending])
            for j, log in zip(pending, finished):
                logs[j] = log
            pending = [j for j, log in zip(pending, finished) if log is None]
    return logs  # type: ignore[return-value]


def _prepared(run: Run) -> Prepared | RunLog:
    """The run prepared to fly, or the log of its failed take-off."""
    try:
        return prepare(run)
    except SimulationDiverged as exc:
        return exc.log
