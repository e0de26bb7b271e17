"""Robust (multi-model) vs nominal decentralized gains flown on heavy rigs.

Flies experiments/liu2006_heavy_rigs.yaml (gains designed on the book model) and
experiments/liu2006_heavy_rigs_robust.yaml (gains designed on the model set m_h = 1.44..1.75 kg,
design.models) on the same truth fleets - the shipped heavy rigs and variants - and prints a
Markdown table of the L2 tracking-error totals (deg s^0.5, sum over the three vehicles) and the
design costs on the model set. Usage: python3 scripts/robust_heavy_rigs.py [--strategy decentralized]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from designs.robust import multi_model_cost
from fleet.experiment import load_experiment
from fleet.pipeline import design_strategies, prepare, run_strategy
from fleet.robust_models import model_systems

ROOT = Path(__file__).resolve().parents[1]
TRUTHS = {
    "shipped heavy rigs (m_h 1.60 / 1.65 / 1.70)": (1.60, 1.65, 1.70),
    "book rigs (m_h 1.44)": (1.44, 1.44, 1.44),
    "heavier rigs (m_h 1.75)": (1.75, 1.75, 1.75),
}


def fly(path: Path, strategy: str, masses) -> dict:
    exp = load_experiment(path)
    for v, m in zip(exp.vehicles, masses):
        v.params = {**v.params, "m_h": m}
    prep = prepare(exp)
    design_strategies(exp, prep, [strategy])
    return run_strategy(exp, prep, strategy, progress=False)[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--strategy", default="decentralized", choices=["serial", "decentralized", "centralized"])
    args = parser.parse_args()
    nominal_file = ROOT / "experiments" / "liu2006_heavy_rigs.yaml"
    robust_file = ROOT / "experiments" / "liu2006_heavy_rigs_robust.yaml"
    robust_exp = load_experiment(robust_file)
    rprep = prepare(robust_exp)
    systems = model_systems(robust_exp, rprep)
    spec = robust_exp.strategy(args.strategy)
    for label, path in (("nominal", nominal_file), ("robust", robust_file)):
        exp = load_experiment(path)
        prep = prepare(exp)
        K = design_strategies(exp, prep, [args.strategy])[args.strategy].K
        J, costs, _ = multi_model_cost(systems, K, spec.Q, spec.R, spec.X0)
        print(f"{label} {args.strategy} gain: average cost on the model set {J:.1f}, per model "
              + ", ".join(f"{c:.1f}" for c in costs))
    print()
    print("| truth fleet | gains | elevation E | travel E | e_1, e_12, e_23 elevation | status |")
    print("|---|---|---|---|---|---|")
    for name, masses in TRUTHS.items():
        for label, path in (("nominal", nominal_file), ("robust", robust_file)):
            rep = fly(path, args.strategy, masses)
            errs = ", ".join(f"{e:.2f}" for e in rep["errors"]["elevation"])
            print(f"| {name} | {label} {args.strategy} | {rep['totals']['elevation']:.2f} | "
                  f"{rep['totals']['travel']:.2f} | {errs} | {rep['status']} |", flush=True)


if __name__ == "__main__":
    main()
