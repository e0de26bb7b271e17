"""Cost of the simulation harness around the compiled tick loop: set-up, stacking and log assembly.

Workload: the shipped elevation-step experiment (N = 3 tandem3dof, nonlinear plant, 1 kHz), scenarios
that differ in the truth mass of the second helicopter and the measurement noise (one design, shared),
strategies cycling serial, decentralized, centralized. Measured in this run, on the same runs:

1. ``fleet run``'s path: :func:`fleet.sim.runner.simulate` once per scenario;
2. the batched path: one :func:`fleet.sweep.batch.simulate_many` call over all scenarios;
3. the set-up alone: :func:`fleet.sim.harness.prepare` of every scenario and the stacking of their
   records (:func:`fleet.sim.stacking.stack`), no tick flown.

For each: wall and CPU time, the CPU time inside the compiled ``simulate_ticks`` (this thread's, around
every call), and the rest (building the arrays, sampling the reference, the take-off, stacking, noise,
splitting the logs): the harness's overhead in CPU time (the figure to trust on a loaded machine), per
scenario and as a ratio of the simulation's CPU time. CPU from ``time.thread_time`` (the harness runs in
this thread).
Usage: ``python3 benchmarks/bench_harness.py [--scenarios 12] [--duration 20] [--repeat 3]``.
"""

from __future__ import annotations

import argparse
import copy
import sys
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fleet.experiment import resolve_experiment  # noqa: E402
from fleet.pipeline import gains, prepare  # noqa: E402
from fleet.sim import dispatch  # noqa: E402
from fleet.sim import harness  # noqa: E402
from fleet.sim.stacking import stack  # noqa: E402
from fleet.sim.runner import simulate  # noqa: E402
from fleet.sweep.batch import Run, simulate_many  # noqa: E402

EXPERIMENT = ROOT / "experiments" / "liu2006_elevation_step.yaml"
STRATEGIES = ("serial", "decentralized", "centralized")


def runs(n: int, duration: float) -> list[Run]:
    doc = yaml.safe_load(EXPERIMENT.read_text())
    doc["run"]["duration"] = duration
    exp0 = resolve_experiment(copy.deepcopy(doc), EXPERIMENT)
    prep = prepare(exp0)  # one design model: only the truth plant changes
    out = []
    for k in range(n):
        d = copy.deepcopy(doc)
        d["fleet"][1]["params"] = {"set": "tandem3dof-liu2006", "m_h": 1.44 * (1 + 0.02 * k)}
        d["plant"]["noise"] = {"elevation": 0.01 * (k % 3)}
        exp = resolve_experiment(d, EXPERIMENT)
        strategy = STRATEGIES[k % len(STRATEGIES)]
        K, laws = gains(exp0, prep, strategy)
        out.append(Run(exp, K, prep.aug.Ce, prep.aug.De, prep.models, laws))
    return out


class KernelClock:
    """CPU seconds of this thread inside the compiled ``simulate_ticks`` (wrapped on the generated module)."""

    def __init__(self):
        self.module = dispatch.plant_kernels()
        self.inner = self.module.simulate_ticks
        self.seconds = 0.0
        self.module.simulate_ticks = self

    def __call__(self, *args):
        t0 = time.thread_time()
        try:
            return self.inner(*args)
        finally:
            self.seconds += time.thread_time() - t0


def measure(label: str, fly, clock: KernelClock, n: int, repeat: int) -> None:
    best = None
    for _ in range(repeat):
        clock.seconds = 0.0
        c0, t0 = time.thread_time(), time.perf_counter()
        fly()
        wall, used = time.perf_counter() - t0, time.thread_time() - c0
        sample = (used - clock.seconds, clock.seconds, wall, used)
        best = sample if best is None or sample[0] < best[0] else best
    over, kernel, wall, used = best
    ratio = f"{over / kernel:.3f}" if kernel else "-"
    print(f"| {label} | {wall:.3f} | {used:.3f} | {kernel:.3f} | {1e3 * over / n:.2f} | {ratio} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenarios", type=int, default=12, help="scenarios (default 12)")
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds per scenario (default 20)")
    ap.add_argument("--repeat", type=int, default=3, help="repetitions; the one with the least overhead is shown")
    args = ap.parse_args()
    todo = runs(args.scenarios, args.duration)
    simulate_many(todo[:1])  # compile / load the kernels
    clock = KernelClock()
    print(f"{args.scenarios} scenarios x {args.duration:g} s (N = 3, 1 kHz), best of {args.repeat}")
    print("| path | wall s | CPU s | CPU in simulate_ticks s | harness CPU ms per scenario | harness / simulation |")
    print("|---|---|---|---|---|---|")
    measure("simulate, one call per scenario",
            lambda: [simulate(r.exp, r.K, r.Ce, r.De, r.models, progress=False, laws=r.laws) for r in todo],
            clock, args.scenarios, args.repeat)
    measure("simulate_many, one call", lambda: simulate_many(todo), clock, args.scenarios, args.repeat)
    measure("prepare + stack only (no tick)", lambda: set_up(todo), clock, args.scenarios, args.repeat)


def set_up(todo: list[Run]) -> None:
    parts = [harness.prepare(r) for r in todo]
    extents = [p.extent for p in parts]
    for name in ("plant", "ctrl", "sensor"):
        stack([getattr(p, name) for p in parts], extents)


if __name__ == "__main__":
    main()
