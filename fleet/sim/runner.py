"""Deterministic fixed-step fleet simulation.

RK4 at ``run.integration_step``, the controller at ``run.control_rate`` with zero-order
hold, input saturation with clamping anti-windup, seeded measurement noise (one stream per
vehicle: :class:`fleet.sim.tick.NoiseStream`), encoder quantisation, rates measured or
differenced from the measured angles, and a measurement transport delay rounded to whole
control ticks (the tick's pieces: :mod:`fleet.sim.tick`). Vehicles that start at rest
(``initial: rest``) first take off to trim (:mod:`fleet.sim.ascent`); tick 0 follows once all are
airborne, and the take-off is kept apart from the run's log (``RunLog.ascent``). The time loop runs in compiled
chunks of ticks (``simulate_ticks``); between chunks Python draws the noise, updates the
progress bar and checks for divergence; the results do not depend on the chunk size. A Ctrl-C (KeyboardInterrupt) ends the run after the last whole chunk:
the log up to there is returned with status ``interrupted at t = ... s``.
"""

from __future__ import annotations

import numpy as np

from ..experiment import Experiment
from ..reference import reference_signal
from ..runlog import RunLog
from .ascent import AscentFailed, fly_ascents
from .build import build_controller, build_plant_arrays, build_sensing
from ..progress import bar, compile_note
from .dispatch import kernels_cold, plant_kernels
from .tick import FleetNoise

CHUNK_TICKS = 1000
STATUS = {0: "completed", 1: "aborted: non-finite state", 2: "aborted: runaway state"}


class SimulationDiverged(RuntimeError):
    """The run stopped on a non-finite or runaway state; ``log`` holds what was recorded."""

    def __init__(self, message: str, log: RunLog):
        super().__init__(message)
        self.log = log


def simulate(exp: Experiment, K: np.ndarray, Ce: np.ndarray, De: np.ndarray, linear_models: list,
             progress: bool = True, laws=None, label: str | None = None) -> RunLog:
    """Run the experiment's scenario with gain K (u = -K x_aug) and optional extra control laws
    (:class:`fleet.sim.build.ControlLaws`); ``label`` names the progress bar (default: the
    experiment's name); raises SimulationDiverged."""
    plant = build_plant_arrays(exp, linear_models)
    sensing = build_sensing(exp)
    ctrl = build_controller(exp, K, Ce, De, plant, linear_models, laws)
    layout = exp.layout
    N, p = exp.N, layout.p
    Ts = exp.control_period
    ticks = exp.run.ticks
    every = int(exp.outputs.log_every)
    rows = (ticks - 1) // every + 1
    t_ticks = np.arange(ticks) * Ts
    R = reference_signal(exp.reference, exp.channels, [s.unit for s in exp.vehicles[0].vtype.outputs], t_ticks, Ts)

    n_total = int(layout.xoff[-1])
    m_total = int(layout.uoff[-1])
    S = np.concatenate([plant.x0 + np.concatenate([v.initial for v in exp.vehicles]), plant.u0])
    xi = np.zeros(N * p)
    sensor = sensing.sensor(S, Ts)
    noise = FleetNoise(exp.plant_seed, sensing.sigma, layout.xoff)
    ascent = None
    if any(v.at_rest for v in exp.vehicles):  # initial: rest: the take-off first, the clock starts once airborne
        try:
            ascent = fly_ascents(exp, linear_models, plant, S, sensor, noise)
        except AscentFailed as exc:
            log = empty_log(exp, f"aborted: take-off: {exc}", f"the take-off from rest failed ({exc}) before the "
                            "experiment's clock started; a rig would land by its controlled descent", exc.log)
            raise SimulationDiverged(log.message, log) from None

    log_t = np.full(rows, np.nan)
    log_r = np.full((rows, p), np.nan)
    log_x = np.full((rows, n_total), np.nan)
    log_u = np.full((rows, m_total), np.nan)
    log_z = np.full((rows, N * p), np.nan)
    log_c = np.full((rows, N * p), np.nan)
    log_xi = np.full((rows, N * p), np.nan)

    status, bad_tick, done, interrupted = 0, ticks, 0, False
    simulate_ticks = plant_kernels().simulate_ticks
    compile_note(progress and kernels_cold())
    try:  # around the bar too: a Ctrl-C while it writes its last line still keeps the log
        with bar(total=round(exp.run.duration, 6), unit="sim s", desc=label or exp.name, disable=not progress,
                 delay=2.0, leave=False, bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}]"
                 ) as shown:
            for k0 in range(0, ticks, CHUNK_TICKS):
                k1 = min(ticks, k0 + CHUNK_TICKS)
                status, bad_tick = simulate_ticks(
                    plant, ctrl, sensor, S, xi, k0, k1, R[k0:k1], noise.take(k1 - k0), Ts,
                    exp.run.integration_step, exp.run.substeps, exp.run.divergence_limit, every,
                    log_t, log_r, log_x, log_u, log_z, log_c, log_xi)
                done = k1
                shown.update(min((k1 - k0) * Ts, shown.total - shown.n))
                if status:
                    break
    except KeyboardInterrupt:  # Ctrl-C: keep the whole chunks flown so far (rows of ticks < done)
        interrupted = True
    if interrupted and not status:
        kept = (done - 1) // every + 1 if done else 0
    else:
        kept = rows if status == 0 else bad_tick // every + 1
    log = RunLog(
        t=log_t[:kept], r=log_r[:kept],
        z=log_z[:kept].reshape(kept, N, p), c=log_c[:kept].reshape(kept, N, p),
        x=_per_vehicle(log_x[:kept], layout.xoff), u=_per_vehicle(log_u[:kept], layout.uoff),
        xi=log_xi[:kept].reshape(kept, N, p), status=STATUS[status], ascent=ascent,
    )
    if ascent is not None:  # in the meta too (as a bus run's), so that a report rebuilt from log.npz keeps it
        log.meta["ascent"] = {v.id: {"ascent_s": float(s), "airborne": True}
                              for v, s in zip(exp.vehicles, ascent.seconds) if v.at_rest}
    if interrupted and not status:
        log.status = f"interrupted at t = {done * Ts:.3f} s"
        log.message = (f"SIGINT (Ctrl-C) at tick {done} of {ticks}: the run was stopped and the log up to "
                       "that tick is kept")
        return log
    if status:
        log.message = divergence_message(status, bad_tick, Ts, exp.run.divergence_limit)
        raise SimulationDiverged(log.message, log)
    return log


def empty_log(exp: Experiment, status: str, message: str, ascent=None) -> RunLog:
    """The log of a run that flew no tick of the experiment (arrays of 0 rows, SI shapes as any log)."""
    N, p = exp.N, exp.layout.p
    n, m = max(v.vtype.n for v in exp.vehicles), max(v.vtype.m for v in exp.vehicles)
    return RunLog(t=np.zeros(0), r=np.zeros((0, p)), z=np.zeros((0, N, p)), c=np.zeros((0, N, p)),
                  x=np.zeros((0, N, n)), u=np.zeros((0, N, m)), xi=np.zeros((0, N, p)), status=status,
                  message=message, ascent=ascent)


def divergence_message(status: int, tick: int, Ts: float, limit: float) -> str:
    """What a run stopped by ``simulate_ticks``'s status (1 non-finite, 2 runaway) at ``tick`` says."""
    return (f"{STATUS[status]} at t = {tick * Ts:.3f} s (tick {tick}); the run was stopped and the log up to that "
            f"tick is kept. Check the gains, the input limits and run.divergence_limit ({limit:g}).")


def _per_vehicle(flat: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(T, total) -> (T, N, width) NaN-padded per-vehicle blocks."""
    sizes = np.diff(offsets)
    out = np.full((flat.shape[0], sizes.shape[0], int(sizes.max())), np.nan)
    for i, (a, b) in enumerate(zip(offsets[:-1], offsets[1:])):
        out[:, i, : b - a] = flat[:, a:b]
    return out
