"""Cost of the compiled tick's phases: CPU ms per 20 000 control ticks of an N-vehicle fleet.

Scenario: the shipped elevation step (N = 3 tandem3dof, nonlinear plant, serial gains), 20 000 ticks
at 1 kHz with RK4 at 1 ms. Each phase is timed in a compiled loop of its own that calls the generated
kernel (:func:`fleet.sim.dispatch.plant_kernels`) 20 000 times on the run's arrays:

* ``plant_advance`` (actuators + RK4 integration), for the nonlinear plant and for the linear
  design model (``plant.model: linear``) with motor lag;
* ``control_step`` (the control law);
* ``simulate_ticks`` (the whole tick: sense -> control -> log -> integrate -> shift).

The sum of the phases against ``simulate_ticks`` shows what the composition adds; ms per vehicle-tick
normalises by N. CPU time from ``resource.getrusage(RUSAGE_SELF)`` (stable on a loaded host), best of
``--repeats``. Usage: ``python benchmarks/bench_sim_kernel.py [--ticks 20000] [--repeats 5]``.
"""

from __future__ import annotations

import argparse
import copy
import resource
from pathlib import Path

import numba
import numpy as np
import yaml

from fleet.experiment import resolve_experiment
from fleet.pipeline import gains, prepare
from fleet.reference import reference_signal
from fleet.sim.build import build_controller, build_plant_arrays, build_sensing
from fleet.sim.dispatch import plant_kernels
from fleet.sim.kernels import control_workspace, plant_workspace
from fleet.sim.tick import FleetNoise

ROOT = Path(__file__).resolve().parents[1]
K = plant_kernels()
_advance, _control = K.plant_advance, K.control_step


@numba.njit
def advance_loop(plant, S, u, dt, substeps, work, ticks):
    for _ in range(ticks):
        _advance(plant, S, u, dt, substeps, work)


@numba.njit
def control_loop(ctrl, Y, r, xi, Ts, u, z, c, sat, work, ticks):
    for _ in range(ticks):
        _control(ctrl, Y, r, xi, Ts, u, z, c, sat, work)


def cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def best_ms(fn, repeats: int) -> float:
    fn()  # compile / warm up
    times = []
    for _ in range(repeats):
        t0 = cpu()
        fn()
        times.append(cpu() - t0)
    return 1e3 * min(times)


def setup(model: str, lag: float, ticks: int):
    doc = copy.deepcopy(yaml.safe_load((ROOT / "experiments" / "liu2006_elevation_step.yaml").read_text()))
    doc["plant"]["model"] = model
    doc["plant"]["motor_lag"] = lag
    doc["run"]["duration"] = ticks / 1000.0
    exp = resolve_experiment(doc, ROOT / "experiments" / "bench.yaml")
    prep = prepare(exp)
    Kg, laws = gains(exp, prep, "serial")
    plant = build_plant_arrays(exp, prep.models)
    ctrl = build_controller(exp, Kg, prep.aug.Ce, prep.aug.De, plant, prep.models, laws)
    return exp, plant, ctrl


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ticks", type=int, default=20000, help="control ticks per measurement (default 20000)")
    ap.add_argument("--repeats", type=int, default=5, help="measurements per figure, best kept (default 5)")
    args = ap.parse_args()
    T = args.ticks
    exp, plant, ctrl = setup("nonlinear", 0.0, T)
    _, lplant, _ = setup("linear", 0.03, T)
    N, dt, sub, Ts = exp.N, exp.run.integration_step, exp.run.substeps, exp.control_period
    S0 = np.concatenate([plant.x0 + np.concatenate([v.initial for v in exp.vehicles]), plant.u0])
    u = ctrl.u0.copy()
    n_total, nz = ctrl.aug_of_x.shape[0], ctrl.zidx.shape[0]

    def advance(p):
        S = np.concatenate([p.x0, p.u0])
        return lambda: advance_loop(p, S, u, dt, sub, plant_workspace(S, u), T)

    Y, r, xi = S0[:n_total].copy(), np.zeros(exp.layout.p), np.zeros(nz)
    scratch = (np.empty(u.shape[0]), np.empty(nz), np.empty(nz), np.zeros(N, dtype=np.bool_), control_workspace(ctrl))

    def control():
        control_loop(ctrl, Y, r, xi, Ts, scratch[0], scratch[1], scratch[2], scratch[3], scratch[4], T)

    sensing = build_sensing(exp)
    R = reference_signal(exp.reference, exp.channels, [s.unit for s in exp.vehicles[0].vtype.outputs],
                         np.arange(T) * Ts, Ts)
    noise = FleetNoise(exp.plant_seed, sensing.sigma, exp.layout.xoff).take(T)
    rows = (T - 1) // int(exp.outputs.log_every) + 1
    logs = [np.empty(rows), np.empty((rows, R.shape[1])), np.empty((rows, n_total)), np.empty((rows, u.shape[0])),
            np.empty((rows, nz)), np.empty((rows, nz)), np.empty((rows, nz))]

    def whole():
        S = S0.copy()
        c = ctrl._replace(law_state=ctrl.law_state.copy(), est_x=ctrl.est_x.copy())
        K.simulate_ticks(plant, c, sensing.sensor(S, Ts), S, np.zeros(nz), 0, T, R, noise, Ts, dt, sub,
                         exp.run.divergence_limit, int(exp.outputs.log_every), *logs)

    table = {
        "plant_advance (nonlinear)": best_ms(advance(plant), args.repeats),
        "plant_advance (linear + motor lag)": best_ms(advance(lplant), args.repeats),
        "control_step": best_ms(control, args.repeats),
        "simulate_ticks (whole tick)": best_ms(whole, args.repeats),
    }
    print(f"N = {N}, {T} ticks, {sub} RK4 substep(s) per tick; CPU ms (best of {args.repeats}), "
          f"us per vehicle-tick")
    for name, ms in table.items():
        print(f"  {name:36s} {ms:8.2f} ms   {1e3 * ms / (T * N):7.3f} us")
    parts = table["plant_advance (nonlinear)"] + table["control_step"]
    print(f"  whole tick / (plant_advance + control_step) = {table['simulate_ticks (whole tick)'] / parts:.2f}")


if __name__ == "__main__":
    main()
