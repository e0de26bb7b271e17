"""Compile work of a repeated run: "a second run of the same experiment compiles nothing".

Runs the same short experiments in fresh interpreter processes, twice (the first fills numba's
and helilab's kernel caches), and prints for the second process: the number of numba compiles,
the seconds spent in them, the seconds of importing the vehicle models and evaluating their batch
Jacobians (``linearise`` of every type, the first call in the process; numba is already imported)
and the seconds of ``prepare`` + ``run_strategy``. With
``--baseline DIR`` (another checkout, e.g. ``git archive <commit> | tar -x -C DIR``) the same
figures of that code are measured in the same run and the ratios printed.

Usage: ``python3 benchmarks/bench_compile.py [--baseline DIR] [--duration 1.0]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ("liu2006_elevation_step", "dzul2003_adaptive_altitude", "pallett_height_step")

CHILD = r"""
import json, sys, time
from pathlib import Path
from numba.core import event

compile_s = [0.0]
count = [0]

class Counter(event.Listener):
    def on_start(self, ev):
        pass
    def on_end(self, ev):
        count[0] += 1

with event.install_listener("numba:compile", Counter()), \
        event.install_timer("numba:compile", lambda d: compile_s.__setitem__(0, compile_s[0] + d)):
    t0 = time.perf_counter()
    import vehicles
    from vehicles.params import load_param_set, instance_params
    for name in ("tandem3dof", "vstand_yaw", "vstand_rotor"):
        vt = vehicles.get_type(name)
        p = instance_params(vt, [load_param_set(vt.default_param_set, vt)] * 2)
        vt.linearise(p)
    t_jac = time.perf_counter() - t0
    from fleet.experiment import load_experiment
    from fleet.pipeline import prepare, run_strategy
    t0 = time.perf_counter()
    for name in sys.argv[2].split(","):
        exp = load_experiment(Path(sys.argv[1]) / "experiments" / f"{name}.yaml")
        exp.run.duration = float(sys.argv[3])
        prep = prepare(exp)
        run_strategy(exp, prep, exp.strategies[0].name, progress=False)
    t_run = time.perf_counter() - t0
print(json.dumps({"compiles": count[0], "compile_s": compile_s[0], "jacobians_s": t_jac, "runs_s": t_run}))
"""


def measure(root: Path, duration: float) -> dict:
    """Figures of the second of two fresh processes running the experiments from checkout ``root``."""
    env = {**os.environ, "PYTHONPATH": str(root)}
    result = None
    for _ in range(2):
        out = subprocess.run([sys.executable, "-c", CHILD, str(root), ",".join(EXPERIMENTS), str(duration)],
                             env=env, cwd=root, capture_output=True, text=True, timeout=600, check=True)
        result = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", type=Path, help="another checkout to measure in the same run")
    parser.add_argument("--duration", type=float, default=1.0, help="simulated seconds per experiment")
    args = parser.parse_args()
    rows = {"this checkout": measure(ROOT, args.duration)}
    if args.baseline:
        rows["baseline"] = measure(args.baseline.resolve(), args.duration)
    print(f"second process, experiments {', '.join(EXPERIMENTS)} ({args.duration:g} s each)")
    print(f"{'':<16}{'compiles':>9}{'compile s':>11}{'jacobians s':>13}{'prepare+run s':>15}")
    for label, r in rows.items():
        print(f"{label:<16}{r['compiles']:>9d}{r['compile_s']:>11.3f}{r['jacobians_s']:>13.3f}{r['runs_s']:>15.3f}")
    if args.baseline:
        new, old = rows["this checkout"], rows["baseline"]
        print(f"ratio baseline / this: jacobians {old['jacobians_s'] / new['jacobians_s']:.1f}x, "
              f"prepare+run {old['runs_s'] / new['runs_s']:.1f}x")


if __name__ == "__main__":
    main()
