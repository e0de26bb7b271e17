"""Which links between helicopters earn their place: sparsity-promoting sweep (designs.sparsity).

Designs the fleet of an experiment (default experiments/liu2006_travel_step.yaml: its model and
weights, strategy decentralized's Q/R/X0) over increasing penalties on the off-diagonal blocks of K
(Lin, Fardad & Jovanovic 2013), polishes each pattern, and writes OUT/sparsity.json and
OUT/sparsity-links.png (cost relative to centralized against the number of links).
Usage: python3 scripts/sparsity_links.py [EXPERIMENT] --out DIR
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from tqdm import tqdm  # noqa: E402

from designs.sparsity import sparsity_sweep  # noqa: E402
from fleet.experiment import load_experiment  # noqa: E402
from fleet.pipeline import prepare  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
GAMMAS = [0.0, 1e-3, 3e-3, 0.01, 0.02, 0.05, 0.1, 0.11, 0.12, 0.13, 0.14, 0.15, 0.2, 0.3, 1.0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("experiment", nargs="?", type=Path, default=ROOT / "experiments" / "liu2006_travel_step.yaml")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    exp = load_experiment(args.experiment)
    prep = prepare(exp)
    aug = prep.aug if exp.sample_period is None else prep.aug.discretise(exp.sample_period)
    spec = next((s for s in exp.strategies if s.name == "decentralized"), exp.strategies[0])
    with tqdm(total=len(GAMMAS), desc="gamma sweep", leave=False) as bar:
        sweep = sparsity_sweep(aug, spec.Q, spec.R, spec.X0, gammas=GAMMAS, on_point=lambda p: bar.update(1))
    args.out.mkdir(parents=True, exist_ok=True)
    doc = sweep.to_json()
    (args.out / "sparsity.json").write_text(json.dumps(doc, indent=2) + "\n")
    best = {}
    for p in doc["points"]:
        if p["n_links"] not in best or p["cost"] < best[p["n_links"]]["cost"]:
            best[p["n_links"]] = p
    n = sorted(best)
    ratio = [best[k]["cost_over_centralized"] for k in n]
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    ax.plot(n, ratio, "o-", color="tab:blue", label="polished sparse gain")
    ax.axhline(doc["J_decentralized"] / doc["J_centralized"], color="tab:orange", ls="--",
               label="decentralized (no links)")
    ax.axhline(1.0, color="k", ls=":", label="centralized (every link)")
    for k in n:
        ax.annotate("\n".join(best[k]["links"]) or "none", (k, best[k]["cost_over_centralized"]), fontsize=6,
                    xytext=(4, 4), textcoords="offset points")
    ax.set_xlabel(f"number of links (of {doc['possible_links']} possible: vehicle j's states -> vehicle i's inputs)")
    ax.set_ylabel("J / J_centralized")
    ax.set_title(f"{exp.name}: cost against communication links\n(Lin, Fardad & Jovanovic ADMM, polished)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out / "sparsity-links.png", dpi=110)
    print("| links | which | J / J_centralized | gamma_rel |")
    print("|---|---|---|---|")
    for k in n:
        print(f"| {k} | {', '.join(best[k]['links']) or '-'} | {best[k]['cost_over_centralized']:.4f} | "
              f"{best[k]['gamma_rel']:g} |")
    print(f"wrote {args.out}/sparsity.json and sparsity-links.png")


if __name__ == "__main__":
    main()
