"""Batched simulation: M runs (scenario x strategy) of one experiment in one compiled call.

The M runs are stacked into one big fleet of sum(N_j) vehicles for the existing kernels of
:mod:`fleet.sim.kernels`: plant arrays are concatenated, the gains K, error maps Ce, De and
feedforwards F are block-diagonal (each run keeps its own design, its own reference columns
r_j in the stacked reference [r_1, ..., r_M], its own trims, limits, noise streams
(:class:`fleet.sim.tick.FleetNoise` of its seed), encoder steps and differenced rates), and the
stack runs the simulator's own tick (``simulate_ticks`` on a stacked :class:`fleet.sim.tick.Sensing`).
Every run therefore executes the same floating-point operations as :func:`fleet.sim.runner.simulate` on its own, and its log and
report are bit for bit those of ``fleet run`` (tests/test_sweep_batch.py proves it).

The kernels stop the whole stack at the first non-finite or runaway state; the run(s) that
caused it keep their log up to that tick (exactly what their single run records) and the
others are simulated again from t = 0 without them, so one divergent scenario is a result
("aborted at t = ..."), never lost work for the rest beyond that restart.

Runs can share a stack only if their time grids and transport delays agree
(:func:`stack_key`); :func:`simulate_many` groups them itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..experiment import Experiment
from ..reference import reference_signal
from ..runlog import RunLog
from ..sim.build import ControlLaws, build_controller, build_plant_arrays, build_sensing
from ..sim.dispatch import plant_kernels
from ..sim.kernels import Controller, Plant
from ..sim.runner import CHUNK_TICKS, STATUS, _per_vehicle, divergence_message
from ..sim.tick import FleetNoise, Sensing


@dataclass
class Run:
    """One run to simulate: an experiment (one scenario) flown with gain K (u = u0 - K x_aug)."""

    exp: Experiment
    K: np.ndarray
    Ce: np.ndarray
    De: np.ndarray
    models: list
    laws: ControlLaws | None = None


@dataclass
class _Prepared:
    """A run's own arrays, as the single-run simulator builds them."""

    run: Run
    plant: Plant
    ctrl: Controller
    sensing: Sensing
    R: np.ndarray  # (ticks, p) reference, SI deviation
    S0: np.ndarray  # initial plant state [x, ua]


def stack_key(exp: Experiment, delay: int) -> tuple:
    """Runs with equal keys can share one stacked simulation (same ticks, steps, limits, delay)."""
    r = exp.run
    return (exp.control_period, r.ticks, r.integration_step, r.substeps, r.divergence_limit,
            int(exp.outputs.log_every), delay)


def _prepare(run: Run) -> _Prepared:
    exp = run.exp
    plant = build_plant_arrays(exp, run.models)
    ctrl = build_controller(exp, run.K, run.Ce, run.De, plant, run.models, run.laws)
    Ts = exp.control_period
    ticks = exp.run.ticks
    R = reference_signal(exp.reference, exp.channels, [s.unit for s in exp.vehicles[0].vtype.outputs],
                         np.arange(ticks) * Ts, Ts)
    S0 = np.concatenate([plant.x0 + np.concatenate([v.initial for v in exp.vehicles]), plant.u0])
    return _Prepared(run, plant, ctrl, build_sensing(exp), R, S0)


def simulate_many(runs: list[Run]) -> list[RunLog]:
    """Simulate every run (stacked where their time grids agree); one RunLog per run, in order.

    Divergent runs come back with ``status`` aborted and ``message`` "... at t = ... s", as
    :class:`fleet.sim.runner.SimulationDiverged` would carry them; nothing is raised for them.
    """
    logs: list[RunLog | None] = [None] * len(runs)
    for j, r in enumerate(runs):  # a take-off from rest first (initial: rest): the simulator's own, run by run
        if any(v.at_rest for v in r.exp.vehicles):
            logs[j] = _simulate_alone(r)
    stacked = [j for j, log in enumerate(logs) if log is None]
    prepared = {j: _prepare(runs[j]) for j in stacked}
    groups: dict[tuple, list[int]] = {}
    for j, p in prepared.items():
        groups.setdefault(stack_key(p.run.exp, p.sensing.delay), []).append(j)
    for members in groups.values():
        pending = list(members)
        while pending:  # bounded: every pass finishes all runs or removes at least one divergent run
            finished = _simulate_stack([prepared[j] for j in pending])
            done = [j for j, log in zip(pending, finished) if log is not None]
            for j, log in zip(pending, finished):
                if log is not None:
                    logs[j] = log
            pending = [j for j in pending if j not in done]
    return logs  # type: ignore[return-value]


def _simulate_alone(run: Run) -> RunLog:
    """One run through :func:`fleet.sim.runner.simulate` (its take-off included); a divergent one's log."""
    from ..sim.runner import SimulationDiverged, simulate

    try:
        return simulate(run.exp, run.K, run.Ce, run.De, run.models, progress=False, laws=run.laws)
    except SimulationDiverged as exc:
        return exc.log


def _stack(parts: list[_Prepared]) -> tuple[Plant, Controller, Sensing, np.ndarray, np.ndarray, np.ndarray]:
    """Concatenated plant and sensors, block-diagonal controller, stacked reference R and state S of the
    runs (offsets shifted per run), and each run's offset in the stacked states."""
    plants = [p.plant for p in parts]
    ctrls = [p.ctrl for p in parts]
    layouts = [p.run.exp.layout for p in parts]
    nx = [int(lay.xoff[-1]) for lay in layouts]
    nu = [int(lay.uoff[-1]) for lay in layouts]
    nv = [p.run.exp.N for p in parts]
    nz = [c.zidx.shape[0] for c in ctrls]
    naug = [int(lay.aoff[-1]) for lay in layouts]
    pr = [lay.p for lay in layouts]
    ox, ou, ov, oz, oa, orf = (np.concatenate([[0], np.cumsum(v)[:-1]]).astype(np.int64)
                               for v in (nx, nu, nv, nz, naug, pr))

    def offsets(name: str, shift: list) -> np.ndarray:
        return np.concatenate([[0]] + [getattr(pl, name)[1:] + s for pl, s in zip(plants, shift)]).astype(np.int64)

    def padded(name: str, of: list | None = None) -> np.ndarray:
        arrays = [getattr(pl, name) for pl in (of or plants)]
        shape = tuple(max(a.shape[k] for a in arrays) for k in range(1, arrays[0].ndim))
        out = np.zeros((sum(a.shape[0] for a in arrays),) + shape)
        row = 0
        for a in arrays:
            out[(slice(row, row + a.shape[0]),) + tuple(slice(0, s) for s in a.shape[1:])] = a
            row += a.shape[0]
        return out

    fric = np.concatenate([pl.fric for pl in plants])
    row = 0
    for pl, s in zip(plants, ox):
        for i in range(pl.fric.shape[0]):
            if pl.fric[i, 0] >= 0:
                fric[row + i, :2] += s
        row += pl.fric.shape[0]
    plant = Plant(np.concatenate([pl.code for pl in plants]), offsets("xoff", ox), offsets("uoff", ou),
                  padded("P"), padded("Alin"), padded("Blin"),
                  np.concatenate([pl.x0 for pl in plants]), np.concatenate([pl.u0 for pl in plants]),
                  np.concatenate([pl.tau for pl in plants]), fric,
                  np.concatenate([pl.lo for pl in plants]), np.concatenate([pl.hi for pl in plants]))

    def csr(prefix: str, col_shift: np.ndarray):
        ptr, idx, val = [np.zeros(1, dtype=np.int64)], [], []
        nnz = 0
        for c, cs in zip(ctrls, col_shift):
            p_, i_, v_ = (getattr(c, f"{prefix}_{k}") for k in ("ptr", "idx", "val"))
            ptr.append(p_[1:] + nnz)
            idx.append(i_ + cs)
            val.append(v_)
            nnz += int(p_[-1])
        return (np.concatenate(ptr).astype(np.int64), np.concatenate(idx).astype(np.int64),
                np.concatenate(val).astype(float))

    def cat(name: str, shift: np.ndarray | None = None) -> np.ndarray:
        return np.concatenate([getattr(c, name) + (0 if shift is None else shift[j]) for j, c in enumerate(ctrls)])

    ctrl = Controller(*csr("k", oa), *csr("ce", oa), *csr("de", orf),
                      cat("zidx", ox), cat("aug_of_x", oa), cat("aug_of_xi", oa), cat("owner_u", ov),
                      cat("owner_z", ov), cat("x0"), cat("u0"), cat("lo"), cat("hi"), *csr("f", oz),
                      cat("law"), cat("law_par"), cat("law_state").copy(), cat("u_step"),
                      est_on=cat("est_on"), est_xoff=offsets("xoff", ox), est_uoff=offsets("uoff", ou),
                      est_Ad=padded("est_Ad", ctrls), est_Bd=padded("est_Bd", ctrls), est_M=padded("est_M", ctrls),
                      est_meas=padded("est_meas", ctrls).astype(np.int64), est_ny=cat("est_ny"),
                      est_x=cat("est_x").copy())
    R = np.concatenate([p.R for p in parts], axis=1)
    S = np.concatenate([p.S0[: nx[j]] for j, p in enumerate(parts)] + [p.S0[nx[j]:] for j, p in enumerate(parts)])
    sensing = Sensing(np.concatenate([p.sensing.qstep for p in parts]), np.concatenate([p.sensing.sigma for p in parts]),
                      np.concatenate([np.where(p.sensing.rate_of >= 0, p.sensing.rate_of + ox[j], -1)
                                      for j, p in enumerate(parts)]).astype(np.int64), parts[0].sensing.delay)
    return plant, ctrl, sensing, R, S, ox


def _simulate_stack(parts: list[_Prepared]) -> list[RunLog | None]:
    """Simulate the stacked runs; returns every run's log, or None for runs to simulate again
    (those that were fine when another run of the stack diverged)."""
    exp0 = parts[0].run.exp
    plant, ctrl, sensing, R, S, ox = _stack(parts)
    Ts = exp0.control_period
    ticks = R.shape[0]
    every = int(exp0.outputs.log_every)
    rows = (ticks - 1) // every + 1
    n_total, m_total, nz = S.shape[0] - plant.u0.shape[0], plant.u0.shape[0], ctrl.zidx.shape[0]
    xi = np.zeros(nz)
    sensor = sensing.sensor(S, Ts)
    noises = [FleetNoise(p.run.exp.plant_seed, p.sensing.sigma, p.run.exp.layout.xoff) for p in parts]
    # every row a run keeps is written by the kernel (rows up to its last tick), so no NaN fill
    logs = {name: np.empty((rows, width)) for name, width in
            (("t", 1), ("r", R.shape[1]), ("x", n_total), ("u", m_total), ("z", nz), ("c", nz), ("xi", nz))}
    status, bad_tick = 0, ticks
    for k0 in range(0, ticks, CHUNK_TICKS):
        k1 = min(ticks, k0 + CHUNK_TICKS)
        noise = np.concatenate([n.take(k1 - k0) for n in noises], axis=1)
        status, bad_tick = plant_kernels().simulate_ticks(
            plant, ctrl, sensor, S, xi, k0, k1, R[k0:k1], noise, Ts,
            exp0.run.integration_step, exp0.run.substeps, exp0.run.divergence_limit, every,
            logs["t"][:, 0], logs["r"], logs["x"], logs["u"], logs["z"], logs["c"], logs["xi"])
        if status:
            break
    limit = exp0.run.divergence_limit
    out: list[RunLog | None] = []
    zoff = uoff = roff = 0
    for j, p in enumerate(parts):
        lay = p.run.exp.layout
        a, b = int(ox[j]), int(ox[j]) + int(lay.xoff[-1])
        own = 0
        if status:
            dev = S[a:b] - ctrl.x0[a:b]
            bad = np.nonzero(~np.isfinite(S[a:b]) | (np.abs(dev) > limit))[0]
            own = 0 if bad.size == 0 else (1 if not np.isfinite(S[a + bad[0]]) else 2)
        N, pp, m = p.run.exp.N, lay.p, int(lay.uoff[-1])
        if status and not own:
            out.append(None)
        else:
            kept = rows if own == 0 else bad_tick // every + 1
            def block(name: str, lo: int, width: int, kept: int = kept) -> np.ndarray:
                return logs[name][:kept, lo:lo + width]

            zs = [block(name, zoff, N * pp).reshape(kept, N, pp) for name in ("z", "c", "xi")]
            # z, c and u as contiguous copies (the reports read them several times); x and xi stay views
            # of the stacked log when every vehicle has the same width (no padding to add)
            log = RunLog(t=logs["t"][:kept, 0].copy(), r=block("r", roff, pp).copy(),
                         z=np.ascontiguousarray(zs[0]), c=np.ascontiguousarray(zs[1]), xi=zs[2],
                         x=_vehicle_blocks(block("x", a, b - a), lay.xoff, copy=False),
                         u=_vehicle_blocks(block("u", uoff, m), lay.uoff, copy=True), status=STATUS[own])
            if own:
                log.message = divergence_message(own, bad_tick, Ts, limit)
            out.append(log)
        zoff += N * pp
        uoff += m
        roff += pp
    return out


def _vehicle_blocks(flat: np.ndarray, offsets: np.ndarray, copy: bool) -> np.ndarray:
    """(T, total) -> (T, N, width) per-vehicle blocks, as :func:`fleet.sim.runner._per_vehicle` gives them:
    a reshape (a view unless ``copy``) when every vehicle has the same width, else NaN-padded."""
    sizes = np.diff(offsets)
    if np.all(sizes == sizes[0]):
        blocks = flat.reshape(flat.shape[0], sizes.shape[0], int(sizes[0]))
        return np.ascontiguousarray(blocks) if copy else blocks
    return _per_vehicle(flat, offsets)
