"""A batched sweep's cost per run beside its compiled simulation: set-up, report metrics, row, table.

Workload: the shipped Monte Carlo sweep ``experiments/sweeps/liu2006_heavier_rigs.yaml`` over
``experiments/liu2006_elevation_step.yaml`` (N = 3 tandem3dof, 20 s at 1 kHz, nonlinear plant;
truth masses, motor constants and a transport delay drawn per scenario; 3 strategies per
scenario), split into tasks of ``--batch`` scenarios as ``fleet sweep`` splits them for two
workers, each task one :func:`fleet.sweep.evaluate.evaluate` call in this process (the serial
engine), its rows appended to a :class:`fleet.sweep.table.ResultTable` and consolidated at the end.

The real code path is timed from outside: the functions :func:`fleet.sweep.evaluate.evaluate` calls
are wrapped by timers, and so is the compiled tick loop (``simulate_ticks`` of
:func:`fleet.sim.dispatch.plant_kernels`), the baseline every other part is a ratio of:

* set-up: scenario document (``apply``), ``resolve_experiment``, design models (``prepared``),
  gains (``gains``, cached per design), the design's modes; and the batched simulation minus its
  compiled loop (per-run arrays, stacking, noise, log slicing: :mod:`fleet.sweep.batch`);
* report metrics: :func:`fleet.report.run_metrics`;
* row: :func:`fleet.sweep.evaluate.row` (input use, effort, the flat row);
* table: ``ResultTable.append`` per task and ``consolidate`` at the end (parquet and csv);
* rest: what evaluate does between them.

Each part is timed in wall seconds and in CPU seconds (getrusage of this process). Target: every
part but the compiled simulation <= 0.3x the simulation. Usage:
``python benchmarks/bench_sweep_overhead.py [--samples 40] [--batch 5] [--repeat 2] [--profile]``
(``--profile``: one more pass under cProfile, the hottest functions of the set-up and of the
metrics by own time).
"""

from __future__ import annotations

import vehicles.blas  # noqa: F401  (first, as fleet sweep and its workers have it: one BLAS thread)

import argparse
import cProfile
import io
import os
import pstats
import resource
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fleet.sim.dispatch import plant_kernels  # noqa: E402
from fleet.sweep import evaluate as ev  # noqa: E402
from fleet.sweep.evaluate import Unit, clear_design_cache, evaluate  # noqa: E402
from fleet.sweep.run import plan  # noqa: E402
from fleet.sweep.table import ResultTable  # noqa: E402

EXPERIMENT = ROOT / "experiments" / "liu2006_elevation_step.yaml"
SWEEP = ROOT / "experiments" / "sweeps" / "liu2006_heavier_rigs.yaml"
TARGET = 0.3
#: evaluate's callees, by part (``_simulate`` minus the compiled loop is the batch's set-up)
#: (``strategy_report``: the report evaluate wrote before the rows shared fleet.report.run_metrics; kept so
#: that this file also measures that code, for a before/after in one session)
PARTS = {"apply": "set-up", "resolve_experiment": "set-up", "prepared": "set-up", "gains": "set-up",
         "design_modes": "set-up", "_simulate": "set-up", "run_metrics": "report metrics",
         "strategy_report": "report metrics", "row": "row"}
ORDER = ("compiled simulation", "set-up", "report metrics", "row", "table", "rest")


def cpu() -> float:
    a = resource.getrusage(resource.RUSAGE_SELF)
    return a.ru_utime + a.ru_stime


class Clock:
    """Wall and CPU seconds per named part, accumulated over wrapped calls."""

    def __init__(self):
        self.wall: dict[str, float] = {}
        self.cpu: dict[str, float] = {}

    def add(self, name: str, wall: float, used: float) -> None:
        self.wall[name] = self.wall.get(name, 0.0) + wall
        self.cpu[name] = self.cpu.get(name, 0.0) + used

    def timed(self, name: str, fn):
        def wrapper(*args, **kwargs):
            t0, c0 = time.perf_counter(), cpu()
            try:
                return fn(*args, **kwargs)
            finally:
                self.add(name, time.perf_counter() - t0, cpu() - c0)
        return wrapper


@contextmanager
def instrumented(clock: Clock):
    """evaluate's callees and the compiled tick loop wrapped by ``clock`` (restored afterwards)."""
    kernels = plant_kernels()
    saved = {name: getattr(ev, name) for name in PARTS if hasattr(ev, name)}
    saved_kernel = kernels.simulate_ticks
    try:
        for name, fn in saved.items():
            setattr(ev, name, clock.timed(name, fn))
        kernels.simulate_ticks = clock.timed("compiled simulation", saved_kernel)
        yield
    finally:
        for name, fn in saved.items():
            setattr(ev, name, fn)
        kernels.simulate_ticks = saved_kernel


def workload(samples: int, batch: int):
    """(base document, tasks: lists of units) of the heavier-rigs sweep with ``samples`` scenarios."""
    from fleet.sweep.scenarios import build_scenarios
    from fleet.sweep.spec import load_sweep

    exp, spec, base, _, strategies = plan(EXPERIMENT, SWEEP)
    spec = load_sweep(SWEEP).model_copy(update={"samples": samples})
    scenarios = build_scenarios(spec, exp, base, SWEEP)
    units = [[Unit(s.id, name, s.assignments, s.inputs) for name in strategies] for s in scenarios]
    tasks = [[u for group in units[k:k + batch] for u in group] for k in range(0, len(units), batch)]
    return base, tasks


def sweep_once(base: dict, tasks: list, out: Path, clock: Clock) -> int:
    """The sweep's tasks one after the other, rows into a result table; returns the number of runs."""
    clear_design_cache()  # every pass starts as a fresh worker: no designs, no memos (fleet.memo)
    table = ResultTable(out)
    runs = 0
    with instrumented(clock):
        for units in tasks:
            t0, c0 = time.perf_counter(), cpu()
            rows = evaluate(base, str(EXPERIMENT), units)
            clock.add("evaluate", time.perf_counter() - t0, cpu() - c0)
            failed = [r["message"] for r in rows if r["status"] != "completed"]
            if failed:
                raise RuntimeError(f"{len(failed)} runs failed, e.g. {failed[0]}")
            runs += len(rows)
            clock.timed("table", table.append)(rows)
        clock.timed("table", table.consolidate)()
    return runs


def parts(clock: Clock, which: dict) -> dict[str, float]:
    """Seconds per part of :data:`ORDER` from the wrapped callees' seconds ``which``."""
    out = dict.fromkeys(ORDER, 0.0)
    for name, part in PARTS.items():
        out[part] += which.get(name, 0.0)
    kernel = which.get("compiled simulation", 0.0)
    out["compiled simulation"] = kernel
    out["set-up"] -= kernel  # _simulate holds the compiled loop
    out["table"] = which.get("table", 0.0)
    out["rest"] = which.get("evaluate", 0.0) - sum(which.get(name, 0.0) for name in PARTS)
    return {**which, **out}


def profile(base: dict, tasks: list, out: Path, top: int = 25) -> None:
    """The hottest functions (own time) of one more pass, the compiled loop left out."""
    clear_design_cache()
    prof = cProfile.Profile()
    prof.enable()
    sweep_once(base, tasks, out, Clock())
    prof.disable()
    text = io.StringIO()
    stats = pstats.Stats(prof, stream=text)
    stats.sort_stats("tottime").print_stats(top + 5)
    print("\ncProfile of one pass (own time; cProfile slows Python, not the compiled loop):")
    print("\n".join(line for line in text.getvalue().splitlines()
                    if line.strip() and "{built-in method builtins.exec}" not in line)[-(top + 8) * 200:])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=40, help="scenarios of the sweep (default 40, as shipped; 3 runs each)")
    ap.add_argument("--batch", type=int, default=5, help="scenarios per task (default 5: fleet sweep's split for 2 workers)")
    ap.add_argument("--repeat", type=int, default=2, help="timed passes; the one of least CPU is shown (default 2)")
    ap.add_argument("--profile", action="store_true", help="one more pass under cProfile")
    args = ap.parse_args()
    base, tasks = workload(args.samples, args.batch)
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        sweep_once(base, tasks[:1], Path(tmp) / "warm", Clock())  # kernels loaded, imports done
        passes = []
        for k in range(args.repeat):
            clock = Clock()
            runs = sweep_once(base, tasks, Path(tmp) / f"pass{k}", clock)
            passes.append(clock)
        best = min(passes, key=lambda c: sum(parts(c, c.cpu)[k] for k in ORDER))
        if not best.cpu.get("compiled simulation"):
            raise RuntimeError("no compiled simulation was timed: has the batch stopped calling plant_kernels().simulate_ticks?")
        print(f"workload: {SWEEP.name} over {EXPERIMENT.name}: {args.samples} scenarios x 3 strategies = {runs} runs "
              f"(20 s at 1 kHz, N = 3), tasks of {args.batch} scenarios, {args.repeat} passes (least CPU shown); "
              f"host {os.cpu_count()} cores, load average {load0:.1f} -> {os.getloadavg()[0]:.1f}")
        wall, used = parts(best, best.wall), parts(best, best.cpu)
        print(f"   {'ms per run':<22}{'wall':>9}{'cpu':>9}{'cpu / simulation':>18}")
        for name in ORDER:
            print(f"   {name:<22}{1e3 * wall[name] / runs:9.2f}{1e3 * used[name] / runs:9.2f}"
                  f"{used[name] / used['compiled simulation']:17.3f}x")
        setup = {name: used.get(name, 0.0) for name in PARTS if PARTS[name] == "set-up" and name in used}
        setup["batch (_simulate - compiled)"] = setup.pop("_simulate") - used["compiled simulation"]
        print("   set-up, cpu ms per run: " + ", ".join(f"{k} {1e3 * v / runs:.2f}" for k, v in setup.items()))
        other = {k: sum(d[k] for k in ORDER if k != "compiled simulation") for k, d in (("wall", wall), ("cpu", used))}
        sim = {"wall": wall["compiled simulation"], "cpu": used["compiled simulation"]}
        ratio = other["cpu"] / sim["cpu"]
        print(f"   everything but the compiled simulation: {1e3 * other['cpu'] / runs:.2f} cpu ms per run = "
              f"{ratio:.3f}x the simulation (wall {other['wall'] / sim['wall']:.3f}x); target <= {TARGET}x: "
              f"{'met' if ratio <= TARGET else 'NOT met'}")
        total = {k: sum(d[k] for k in ORDER) for k, d in (("wall", wall), ("cpu", used))}
        print(f"   whole sweep: {total['wall']:.2f} s wall, {total['cpu']:.2f} s cpu, {runs / total['wall']:.1f} runs/s")
        if args.profile:
            profile(base, tasks, Path(tmp) / "profile")


if __name__ == "__main__":
    main()
