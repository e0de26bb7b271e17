"""Simulation speed: simulated seconds per wall second of helilab's compiled runner against
python-control's ``input_output_response`` on the same closed loop, measured in one run.

Scenario: N tandem3dof helicopters (Liu & Nowotny Table 1) in a serial chain, serial LQ gains,
nonlinear plant, 10 deg elevation step at t = 1 s, 1 kHz control (helilab: RK4 at 1 ms with
zero-order hold; python-control: adaptive RK45 with the controller in continuous time, outputs
at 1 kHz). Usage: ``python3 benchmarks/bench_sim.py [--quick]``.
"""

from __future__ import annotations

import argparse
import copy
import time
from pathlib import Path

import control
import numpy as np
import yaml

from fleet.experiment import resolve_experiment
from fleet.pipeline import design_strategies, prepare
from fleet.reference import reference_signal
from fleet.sim.runner import simulate

ROOT = Path(__file__).resolve().parents[1]


def experiment(N: int, duration: float):
    doc = yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text())
    doc = copy.deepcopy(doc)
    doc["fleet"] = [{"id": f"heli{i + 1}", "type": "tandem3dof"} for i in range(N)]
    doc["design"]["strategies"] = ["serial"]
    doc["run"] = {"duration": duration, "control_rate": 1000, "integration_step": 0.001}
    return resolve_experiment(doc, ROOT / "experiments" / "bench.yaml")


def helilab_speed(exp, prep, K) -> tuple[float, np.ndarray]:
    simulate(exp, K, prep.aug.Ce, prep.aug.De, prep.models, progress=False)  # compile / warm up
    t0 = time.perf_counter()
    log = simulate(exp, K, prep.aug.Ce, prep.aug.De, prep.models, progress=False)
    return exp.run.duration / (time.perf_counter() - t0), log.z


def python_control_speed(exp, prep, K) -> tuple[float, np.ndarray]:
    vtype = exp.vehicles[0].vtype
    params = exp.param_array(list(range(exp.N)))
    N, n, m, p = exp.N, vtype.n, vtype.m, vtype.p
    x0 = np.concatenate([lm.x0 for lm in prep.models])
    u0 = np.concatenate([lm.u0 for lm in prep.models])
    Ce, De = prep.aug.Ce, prep.aug.De
    xa_index = np.concatenate([np.r_[s.start:s.start + n] for s in prep.aug.state_slices])
    xi_index = np.concatenate([np.r_[s.start + n:s.stop] for s in prep.aug.state_slices])

    def aug_state(x):
        xa = np.empty(N * (n + p))
        xa[xa_index] = x[: N * n] - x0
        xa[xi_index] = x[N * n:]
        return xa

    def update(t, x, r, params_):
        xa = aug_state(x)
        u = u0 - K @ xa
        dx = vtype.f(x[: N * n].reshape(N, n), u.reshape(N, m), params).ravel()
        e = Ce @ xa + De @ np.atleast_1d(r)
        return np.concatenate([dx, e])

    sys = control.nlsys(update, None, inputs=p, outputs=N * n + N * p, states=N * n + N * p)
    t = np.arange(int(round(exp.run.duration * 1000)) + 1) / 1000.0
    r = reference_signal(exp.reference, exp.channels, [s.unit for s in vtype.outputs], t, 1e-3).T
    t0 = time.perf_counter()
    resp = control.input_output_response(sys, t, r, np.zeros(N * n + N * p), t_eval=t)
    wall = time.perf_counter() - t0
    z = resp.states[: N * n].reshape(N, n, -1)[:, list(vtype.output_states)].transpose(2, 0, 1)
    return exp.run.duration / wall, z


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="shorter python-control runs for N = 100")
    args = ap.parse_args()
    rows = []
    for N, duration, baseline_duration in ((3, 30.0, 30.0), (100, 30.0, 2.0 if args.quick else 5.0)):
        exp = experiment(N, duration)
        prep = prepare(exp)
        K = design_strategies(exp, prep, ["serial"])["serial"].K
        ours, z_ours = helilab_speed(exp, prep, K)
        base_exp = experiment(N, baseline_duration)
        base_prep = prepare(base_exp)
        theirs, z_theirs = python_control_speed(base_exp, base_prep, K)
        k = z_theirs.shape[0]
        diff = float(np.max(np.abs(z_ours[:k] - z_theirs))) * 180 / np.pi
        rows.append((N, duration, ours, baseline_duration, theirs, ours / theirs, diff))
    print("| N | helilab sim s | helilab x real time | python-control sim s | python-control x real time "
          "| ratio | max output difference (deg) |")
    print("|---|---|---|---|---|---|---|")
    for N, d, ours, bd, theirs, ratio, diff in rows:
        print(f"| {N} | {d:g} | {ours:.0f} | {bd:g} | {theirs:.1f} | {ratio:.1f} | {diff:.3g} |")


if __name__ == "__main__":
    main()
