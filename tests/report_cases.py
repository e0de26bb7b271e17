"""Shipped experiments flown briefly, for the report's and the sweep rows' regression fixture
(tests/fixtures/report_metrics.json, compared by tests/test_report_metrics.py).

``python3 -m tests.report_cases`` rewrites the fixture from the code checked out: it was written
from the per-vehicle report code before the metrics were vectorised, so regenerate it only for a
deliberate change of a metric's definition.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = Path(__file__).with_name("fixtures") / "report_metrics.json"

#: (case, experiment file, strategy, run.duration s): steps, a travel step, waypoints (step and range
#: bases), multisine and PRBS (not a step reference), a mixed fleet (deg and m, NaN-padded inputs),
#: the vehicles' own laws (adaptive, state feedback at 50 Hz) and Kalman estimators
CASES = (
    ("elevation_step", "liu2006_elevation_step.yaml", "decentralized", 8.0),
    ("travel_step", "liu2006_travel_step.yaml", "serial", 8.0),
    ("trajectory", "liu2006_trajectory.yaml", "centralized", 40.0),
    ("multisine_prbs", "identify_tandem3dof.yaml", "serial", 5.0),
    ("mixed_fleet", "mixed_fleet_elevation.yaml", "serial", 12.0),
    ("adaptive_own", "dzul2003_adaptive_altitude.yaml", "own", 10.0),
    ("state_feedback_own", "pallett_height_step.yaml", "own", 10.0),
    ("yaw_setpoints", "vstand_yaw_setpoints.yaml", "decentralized", 20.0),
    ("observer", "liu2006_trajectory_observer.yaml", "serial", 4.0),
)


def flown(experiment: str, strategy: str, duration: float):
    """(experiment, its log) of one short run of a shipped experiment."""
    from fleet.experiment import load_experiment
    from fleet.pipeline import prepare, run_strategy

    exp = load_experiment(ROOT / "experiments" / experiment)
    exp.run.duration = duration
    log, _ = run_strategy(exp, prepare(exp), strategy, progress=False)
    return exp, log


def variants(log) -> dict[str, object]:
    """The log as flown, and crafted from it: no tick, one tick, an aborted run whose last row is
    NaN (a non-finite state), and a run cut before the reference moves."""
    nan_tail = dataclasses.replace(log, status="aborted: non-finite state", message="crafted")
    for name in ("z", "u", "c", "x"):
        a = getattr(log, name).copy()
        a[-1] = np.nan
        setattr(nan_tail, name, a)
    cut = lambda k: dataclasses.replace(log, **{n: getattr(log, n)[:k] for n in ("t", "r", "z", "c", "x", "u", "xi")})  # noqa: E731
    return {"flown": log, "no_tick": cut(0), "one_tick": cut(1), "nan_tail": nan_tail, "before_step": cut(500)}


def reports() -> dict[str, dict]:
    """``case/variant`` -> the report's tracking content (:func:`fleet.report.tracking_report`)."""
    from fleet.report import tracking_report

    out = {}
    for case, experiment, strategy, duration in CASES:
        exp, log = flown(experiment, strategy, duration)
        for name, crafted in variants(log).items():
            if name == "flown" or case in ("elevation_step", "mixed_fleet"):
                out[f"{case}/{name}"] = tracking_report(exp, strategy, crafted)
    return out


def sweep_rows() -> list[dict]:
    """The rows of a small batched sweep of the elevation step (truth masses, a delay, three strategies)."""
    from fleet.experiment import load_experiment
    from fleet.sweep.evaluate import Unit, evaluate
    from fleet.sweep.scenarios import base_document

    path = ROOT / "experiments" / "liu2006_elevation_step.yaml"
    base = base_document(load_experiment(path))
    base["run"]["duration"] = 6.0
    units = []
    for k, (m_h, delay) in enumerate(((1.44, 0.0), (1.55, 0.0), (1.60, 0.005))):
        for strategy in ("serial", "decentralized", "centralized"):
            units.append(Unit(f"s{k:05d}", strategy, [(("fleet", 1, "params", "m_h"), m_h),
                                                      (("plant", "delay"), delay)], {"m_h": m_h}))
    return evaluate(base, str(path), units)


def main() -> None:
    FIXTURE.parent.mkdir(exist_ok=True)
    text = json.dumps({"reports": reports(), "rows": sweep_rows()}, indent=1, sort_keys=True, allow_nan=True)
    FIXTURE.write_text(text + "\n")
    print(f"{FIXTURE}: {len(text)} characters")


if __name__ == "__main__":
    main()
