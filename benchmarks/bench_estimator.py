"""Observer-based controllers against feeding back the measured (finite-difference grade) rates.

Flies ``experiments/liu2006_trajectory_observer.yaml`` (rates as noisy as first-order differences of
4096-count encoders at the control rate) twice per strategy, in the in-process simulation: with every vehicle's
steady-state Kalman filter (the file as shipped) and with the filters removed (the controller feeds
back the measured state, as helilab did before); a third run with the filters removed and the rate
noise of ``liu2006_trajectory.yaml`` (0.05 deg/s: near-perfect rate sensors) is the baseline the
filter should come close to; a fourth flies the filters removed with ``plant.rates: difference`` and no
rate noise: the rates are the backward differences of the 4096-count encoder angles at 1 kHz, as a
real encoder-only rig measures them. Prints per strategy, summed over the vehicles:

* L2 tracking error of elevation and travel (deg*s^0.5, as in report.json);
* peak input |u| over the run (V; the actuators saturate at +-5 V);
* input noise RMS: rms of u minus its centred 0.1 s moving average over every tick and input (V):
  the part of the command faster than about 10 Hz, well above the loops' bandwidth, which only
  shakes the motors;

and the ratio filter / measured rates of each. Usage: ``python3 benchmarks/bench_estimator.py [--duration S]``.
"""

from __future__ import annotations

import argparse
import copy
import sys
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fleet.experiment import resolve_experiment  # noqa: E402
from fleet.pipeline import prepare, run_strategy  # noqa: E402
from fleet.sweep.effort import input_noise_rms  # noqa: E402

FILE = ROOT / "experiments" / "liu2006_trajectory_observer.yaml"


def fly(doc: dict, strategy: str) -> dict:
    exp = resolve_experiment(doc, FILE)
    log, report = run_strategy(exp, prepare(exp), strategy, progress=False)
    return {"status": report["status"], "L2 elevation": report["totals"]["elevation"],
            "L2 travel": report["totals"]["travel"], "peak |u|": float(np.nanmax(np.abs(log.u))),
            "input noise rms": input_noise_rms(log.u, int(round(0.1 * exp.run.control_rate)))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=None, help="s (default: the file's duration)")
    ap.add_argument("--strategies", nargs="+", default=["serial", "decentralized", "centralized"])
    args = ap.parse_args()
    observer = yaml.safe_load(FILE.read_text())
    if args.duration:
        observer["run"]["duration"] = args.duration
    measured = copy.deepcopy(observer)
    for v in measured["fleet"]:
        v.pop("estimator")
    clean = copy.deepcopy(measured)
    clean["plant"]["noise"] = {"elevation_rate": 0.05, "pitch_rate": 0.05, "travel_rate": 0.05}
    differenced = copy.deepcopy(measured)
    differenced["plant"]["noise"] = {}
    differenced["plant"]["rates"] = "difference"
    print(f"{'strategy':14s} {'metric':16s} {'measured rates':>15s} {'Kalman filter':>14s} {'ratio':>9s} "
          f"{'clean rates':>12s} {'differenced':>12s}")
    for strategy in args.strategies:
        a, b, c, d = (fly(doc, strategy) for doc in (measured, observer, clean, differenced))
        print(f"{strategy:14s} {'status':16s} {a['status']:>15s} {b['status']:>14s} {'':9s} {c['status']:>12s} "
              f"{d['status']:>12s}")
        for key in ("L2 elevation", "L2 travel", "peak |u|", "input noise rms"):
            print(f"{'':14s} {key:16s} {a[key]:15.4g} {b[key]:14.4g} {b[key] / a[key]:9.3g} {c[key]:12.4g} "
                  f"{d[key]:12.4g}")


if __name__ == "__main__":
    main()
