"""The simulation harness: one or several prepared runs flown together in compiled chunks of ticks.

:func:`prepare` turns a run (an experiment flown with a gain) into the kernels' records (plant,
controller, sensor), its noise streams, its sampled reference and its state at tick 0, the take-off
from rest flown first where a vehicle starts at rest (:mod:`fleet.sim.ascent`). :func:`fly` stacks
the prepared runs into one fleet (:func:`fleet.sim.stacking.stack`: concatenated plants and sensors,
block-diagonal gains, each run's reference columns side by side), runs the compiled time loop
(``simulate_ticks``) chunk by chunk, drawing each run's noise and updating the progress bar between
chunks, and cuts the stacked log into one :class:`fleet.runlog.RunLog` per run. A run therefore
executes the same floating-point operations alone or stacked with others.
:func:`fleet.sim.runner.simulate` flies one run (``fleet run``), :func:`fleet.sweep.batch.simulate_many`
a batch (``fleet sweep``, ``fleet tune``).

The kernels stop at the first tick whose state turns non-finite or leaves ``run.divergence_limit``
(SI, deviation from the controller's trim); the run(s) that caused it keep their log up to that tick;
the others of a stack come back as None (to fly again without them). A Ctrl-C
(KeyboardInterrupt) ends an interruptible flight after the last whole chunk: the logs up to there are
returned with status ``interrupted at t = ... s``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..experiment import Experiment
from ..progress import bar, compile_note
from ..reference import sampled
from ..runlog import AscentLog, RunLog
from .ascent import AscentFailed, fly_ascents
from .build import ControlLaws, build_controller, build_plant_arrays, build_sensing, extent
from .dispatch import kernels_cold, plant_kernels
from .kernels import Controller, Plant, Sensor
from .stacking import Extent, stack
from .tick import FleetNoise

#: control ticks per compiled call (the results do not depend on it)
CHUNK_TICKS = 1000
STATUS = {0: "completed", 1: "aborted: non-finite state", 2: "aborted: runaway state"}
#: the statuses of a run the kernels stopped
DIVERGED = (STATUS[1], STATUS[2])


class SimulationDiverged(RuntimeError):
    """The run stopped on a non-finite or runaway state, or its take-off from rest failed; ``log``
    holds what was recorded."""

    def __init__(self, message: str, log: RunLog):
        super().__init__(message)
        self.log = log


@dataclass
class Run:
    """One run to simulate: an experiment (one scenario) flown with gain K (u = u0 - K x_aug), error
    map e = Ce x_aug + De r, its design models and optional extra control laws."""

    exp: Experiment
    K: np.ndarray
    Ce: np.ndarray
    De: np.ndarray
    models: list
    laws: ControlLaws | None = None


@dataclass
class Prepared:
    """A run ready to fly: its records and state at tick 0 (after the take-off, if any)."""

    run: Run
    plant: Plant
    ctrl: Controller
    sensor: Sensor
    noise: FleetNoise
    R: np.ndarray  # (ticks, p) reference, SI deviation
    S: np.ndarray  # (n_total + m_total,) plant state [x, ua] at tick 0
    delay: int  # transport delay, control ticks
    extent: Extent
    ascent: AscentLog | None = None


def prepare(run: Run) -> Prepared:
    """The run's records, reference, noise and initial state; vehicles at rest take off first.
    Raises :class:`SimulationDiverged` (with a log of 0 ticks) when the take-off fails."""
    exp = run.exp
    plant = build_plant_arrays(exp, run.models)
    sensing = build_sensing(exp)
    ctrl = build_controller(exp, run.K, run.Ce, run.De, plant, run.models, run.laws)
    S = np.concatenate([plant.x0 + np.concatenate([v.initial for v in exp.vehicles]), plant.u0])
    sensor = sensing.sensor(S, exp.control_period)
    noise = FleetNoise(exp.plant_seed, sensing.sigma, exp.layout.xoff)
    ascent = None
    if any(v.at_rest for v in exp.vehicles):  # initial: rest: the take-off first, the clock starts once airborne
        try:
            ascent = fly_ascents(exp, run.models, plant, S, sensor, noise)
        except AscentFailed as exc:
            log = empty_log(exp, f"aborted: take-off: {exc}", f"the take-off from rest failed ({exc}) before the "
                            "experiment's clock started; a rig would land by its controlled descent", exc.log)
            raise SimulationDiverged(log.message, log) from None
    return Prepared(run, plant, ctrl, sensor, noise, sampled(exp), S, sensing.delay, extent(exp), ascent)


def stack_key(exp: Experiment, delay: int) -> tuple:
    """Runs with equal keys can fly in one stack (same ticks, steps, divergence limit, log stride, delay)."""
    r = exp.run
    return (exp.control_period, r.ticks, r.integration_step, r.substeps, r.divergence_limit,
            int(exp.outputs.log_every), delay)


def fly(parts: list[Prepared], progress: bool = False, label: str | None = None,
        interruptible: bool = False) -> list[RunLog | None]:
    """Fly the prepared runs (of one :func:`stack_key`) stacked; one log per run, in order, or None for
    a run that was fine when another run of the stack diverged (fly it again without that one).

    ``progress``: a progress bar named ``label`` (default: the first run's experiment); ``interruptible``:
    a Ctrl-C ends the flight after the last whole chunk with every log up to there, instead of raising.
    Each part is flown once: its mutable records (law state, estimates, sensor ring, noise) advance.
    """
    exp0 = parts[0].run.exp
    if len({stack_key(p.run.exp, p.delay) for p in parts}) != 1:
        raise ValueError("fly: the runs of a stack must share their time grid and delay (stack_key)")
    extents = [p.extent for p in parts]
    plant = stack([p.plant for p in parts], extents)
    ctrl = stack([p.ctrl for p in parts], extents)
    sensor = stack([p.sensor for p in parts], extents)
    R = stacked_reference([p.R for p in parts])
    S = np.concatenate([p.S[: p.extent.x] for p in parts] + [p.S[p.extent.x :] for p in parts])  # [x..., ua...]
    run = exp0.run
    Ts, ticks, every = exp0.control_period, run.ticks, int(exp0.outputs.log_every)
    rows = (ticks - 1) // every + 1
    nz = ctrl.zidx.shape[0]
    xi = np.zeros(nz)
    # every row a run keeps is written by the kernel (rows up to its last tick), so no NaN fill
    logs = {name: np.empty((rows, width)) for name, width in
            (("t", 1), ("r", R.shape[1]), ("x", plant.x0.shape[0]), ("u", plant.u0.shape[0]), ("z", nz), ("c", nz),
             ("xi", nz))}
    # each chunk's noise, every run's columns; zeros that the silent streams (every sigma 0) never overwrite
    noise_buf = np.zeros((min(ticks, CHUNK_TICKS), plant.x0.shape[0]))
    noise_at = np.cumsum([0] + [p.extent.x for p in parts[:-1]])
    status, bad_tick, done, interrupted = 0, ticks, 0, False
    simulate_ticks = plant_kernels().simulate_ticks
    compile_note(progress and kernels_cold())
    try:  # around the bar too: a Ctrl-C while it writes its last line still keeps the logs
        with bar(total=round(run.duration, 6), unit="sim s", desc=label or exp0.name, disable=not progress,
                 delay=2.0, leave=False, bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}]"
                 ) as shown:
            for k0 in range(0, ticks, CHUNK_TICKS):
                k1 = min(ticks, k0 + CHUNK_TICKS)
                noise = noise_buf[: k1 - k0]
                for p, a in zip(parts, noise_at):
                    p.noise.take_into(noise[:, a : a + p.extent.x], zeroed=True)
                status, bad_tick = simulate_ticks(
                    plant, ctrl, sensor, S, xi, k0, k1, R[k0:k1], noise, Ts, run.integration_step, run.substeps,
                    run.divergence_limit, every, logs["t"][:, 0], logs["r"], logs["x"], logs["u"], logs["z"],
                    logs["c"], logs["xi"])
                done = k1
                shown.update(min((k1 - k0) * Ts, shown.total - shown.n))
                if status:
                    break
    except KeyboardInterrupt:  # Ctrl-C: keep the whole chunks flown so far (rows of ticks < done)
        if not interruptible:
            raise
        interrupted = True
    out: list[RunLog | None] = []
    at = Extent()
    for p in parts:
        own = status if not status or len(parts) == 1 else _own_status(S, ctrl.x0, at.x, p.extent.x,
                                                                         run.divergence_limit)
        if status and not own:
            out.append(None)
        else:
            if own:
                kept = bad_tick // every + 1
            elif interrupted:
                kept = (done - 1) // every + 1 if done else 0
            else:
                kept = rows
            out.append(_run_log(p, logs, kept, at, STATUS[own]))
            if own:
                out[-1].message = divergence_message(own, bad_tick, Ts, run.divergence_limit)
            elif interrupted:
                out[-1].status = f"interrupted at t = {done * Ts:.3f} s"
                out[-1].message = (f"SIGINT (Ctrl-C) at tick {done} of {ticks}: the run was stopped and the log up "
                                   "to that tick is kept")
        at = at.plus(p.extent)
    return out


def stacked_reference(references: list[np.ndarray]) -> np.ndarray:
    """The runs' references side by side (ticks, sum p). When they are all equal (a sweep's scenarios and
    strategies share one reference), the first tiled: about a third of the cost of concatenating
    the narrow (ticks, p) blocks, the same array."""
    first = references[0]
    if len(references) > 1 and all(r.shape == first.shape and np.array_equal(r, first) for r in references[1:]):
        return np.tile(first, (1, len(references)))
    return np.concatenate(references, axis=1)


def _own_status(S: np.ndarray, x0: np.ndarray, a: int, n: int, limit: float) -> int:
    """The kernels' status (0 fine, 1 non-finite, 2 runaway) of the states a:a+n of a stopped stack,
    checked in the kernels' order (the first bad state decides)."""
    x = S[a : a + n]
    bad = np.nonzero(~np.isfinite(x) | (np.abs(x - x0[a : a + n]) > limit))[0]
    return 0 if bad.size == 0 else (1 if not np.isfinite(x[bad[0]]) else 2)


def _run_log(p: Prepared, logs: dict[str, np.ndarray], kept: int, at: Extent, status: str) -> RunLog:
    """Run p's log: its first ``kept`` rows and its columns of the stacked log, as views (no copy; of a
    single run they are contiguous; the metrics make their own one contiguous copy of what they read);
    x and u are only copied when their vehicles' widths differ (NaN padding)."""
    exp, e = p.run.exp, p.extent
    N, pp, lay = exp.N, exp.layout.p, exp.layout

    def block(name: str, lo: int, width: int) -> np.ndarray:
        return logs[name][:kept, lo : lo + width]

    z, c, xi = (block(name, at.z, e.z).reshape(kept, N, pp) for name in ("z", "c", "xi"))
    log = RunLog(t=logs["t"][:kept, 0], r=block("r", at.r, e.r), z=z, c=c, xi=xi,
                 x=vehicle_blocks(block("x", at.x, e.x), lay.xoff), u=vehicle_blocks(block("u", at.u, e.u), lay.uoff),
                 status=status,
                 ascent=p.ascent)
    if p.ascent is not None:  # in the meta too (as a bus run's), so that a report rebuilt from log.npz keeps it
        log.meta["ascent"] = {v.id: {"ascent_s": float(s), "airborne": True}
                              for v, s in zip(exp.vehicles, p.ascent.seconds) if v.at_rest}
    return log


def vehicle_blocks(flat: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(T, total) -> (T, N, width) per-vehicle blocks: a reshape (a view) when every vehicle has the same
    width, else NaN-padded to the widest."""
    sizes = np.diff(offsets)
    if np.all(sizes == sizes[0]):
        return flat.reshape(flat.shape[0], sizes.shape[0], int(sizes[0]))
    out = np.full((flat.shape[0], sizes.shape[0], int(sizes.max())), np.nan)
    for i, (a, b) in enumerate(zip(offsets[:-1], offsets[1:])):
        out[:, i, : b - a] = flat[:, a:b]
    return out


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
