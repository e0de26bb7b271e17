"""Timing of the gain designs on serial chains of N tandem3dof helicopters.

Prints a markdown table: centralized design time with SLICOT (slycot.sb02md) and with
scipy (solve_continuous_are), their ratio, and the decentralized (structured Newton-CG)
design time for X0 = identity and X0 = "step" (Newton iterations of each, and the ratio
step / identity of their CPU times, the target being <= 2), with the identity design's cost
relative to the centralized optimum. Times are wall-clock seconds of a complete
``designs.design`` call (validation, solve, stability check), the best of ``--repeat`` runs
for N <= 30 and of ``--repeat-large`` runs for larger N (the minimum is the measurement least
disturbed by other load); CPU seconds (``resource.getrusage``, this process) of the same
best run are given for the decentralized designs, since wall time on a shared host also
counts the other processes.

    python3 benchmarks/bench_designs.py [--sizes 3 10 30 100] [--decentralized-max 30]
"""

from __future__ import annotations

import argparse
import os
import resource
import time

import numpy as np

import designs
import vehicles

Q_HELI = np.array([5.0, 1.0, 5.0, 1.0, 1.0, 1.0, 4.0, 3.0])
R_HELI = np.eye(2)


def fleet(n: int) -> designs.AugmentedSystem:
    tandem = vehicles.get_type("tandem3dof")
    models = tandem.linearise(vehicles.default_params(tandem, n), ids=[f"heli{i + 1}" for i in range(n)])
    return designs.build_augmented(models, designs.Topology.serial_chain(n))


def cpu_seconds() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def timed(aug: designs.AugmentedSystem, strategy: str, repeat: int, **options) -> tuple[float, designs.Design]:
    return timed_cpu(aug, strategy, repeat, **options)[::2]


def timed_cpu(aug: designs.AugmentedSystem, strategy: str, repeat: int,
              **options) -> tuple[float, float, designs.Design]:
    """(wall s, CPU s, design) of the best (least wall time) of ``repeat`` runs."""
    best, best_cpu, result = np.inf, np.inf, None
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), cpu_seconds()
        result = designs.design(aug, strategy, Q_HELI, R_HELI, **options)
        wall, cpu = time.perf_counter() - t0, cpu_seconds() - c0
        if wall < best:
            best, best_cpu = wall, cpu
    return best, best_cpu, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[3, 10, 30, 100])
    parser.add_argument("--decentralized-max", type=int, default=30, help="largest N for the decentralized design")
    parser.add_argument("--repeat", type=int, default=3, help="runs per measurement for N <= 30 (best is kept)")
    parser.add_argument("--repeat-large", type=int, default=2, help="runs per measurement for N > 30")
    args = parser.parse_args()

    timed(fleet(3), "centralized", 1)  # warm-up: model compilation, slycot/LAPACK initialisation
    rows = []
    for n in args.sizes:
        aug = fleet(n)
        repeat = args.repeat if n <= 30 else args.repeat_large
        t_sly, cen = timed(aug, "centralized", repeat, riccati="slycot")
        t_sci, cen_sci = timed(aug, "centralized", repeat, riccati="scipy")
        agree = np.linalg.norm(cen.K - cen_sci.K) / np.linalg.norm(cen_sci.K)
        row = [n, aug.n, f"{t_sly:.3f}", f"{t_sci:.3f}", f"{t_sci / t_sly:.1f}x", f"{agree:.1e}"]
        if n <= args.decentralized_max:
            t_dec, c_dec, dec = timed_cpu(aug, "decentralized", repeat)
            ser = designs.design(aug, "serial", Q_HELI, R_HELI)
            t_step, c_step, step = timed_cpu(aug, "decentralized", repeat, X0="step")
            row += [f"{t_dec:.3f} ({c_dec:.3f})", str(dec.iterations), f"{dec.gradient_norm / dec.cost:.1e}",
                    f"{t_step:.3f} ({c_step:.3f})", str(step.iterations), f"{c_step / c_dec:.2f}x",
                    f"{dec.cost / cen.cost:.4f}", f"{ser.cost / cen.cost:.4f}"]
        else:
            row += ["-"] * 8
        rows.append(row)
        print(f"N = {n} done", flush=True)

    header = ["N", "n_aug", "centralized slycot (s)", "centralized scipy (s)", "scipy/slycot", "K rel. diff",
              "decentralized wall (CPU) s", "Newton its", "grad/J", "X0=step wall (CPU) s", "step its",
              "step/identity CPU", "J_dec/J_cen", "J_ser/J_cen"]
    print()
    print("| " + " | ".join(header) + " |")
    print("|" + "|".join("---" for _ in header) + "|")
    for row in rows:
        print("| " + " | ".join(str(c) for c in row) + " |")
    print()
    print(f"X0 = identity unless stated, Q_i = diag({', '.join(f'{q:g}' for q in Q_HELI)}), R_i = I; serial chain; "
          f"continuous time; X0 = step is V V' + {designs.weights.STEP_REGULARISATION:g} trace(V V')/n_aug I. "
          f"Centralized solver: {cen.solver}. Decentralized: {dec.solver if rows else ''}.")
    print(f"cores: {os.cpu_count()}, load average after the run: {', '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
