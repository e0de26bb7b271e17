"""Turn an experiment and a design into the arrays the compiled kernels run on."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from designs.augment import Layout  # noqa: F401 - the one layout (designs.augment), re-exported

from ..config.errors import ConfigError
from ..estimator import estimator_arrays
from ..experiment import Experiment
from ..laws import law_params_width
from ..limits import input_limits
from ..memo import Memo
from ..units import display_factor
from ..vehicle_truth import vehicle_truth
from .dispatch import kernel_codes
from .kernels import Controller, Plant
from .stacking import Extent
from .tick import Sensing


def _csr_fields(prefix: str, M: np.ndarray) -> dict[str, np.ndarray]:
    """``{prefix}_ptr``, ``{prefix}_idx``, ``{prefix}_val``: the CSR arrays of the 2-D M (zeros, -0.0 too,
    dropped; columns ascending in each row), what ``scipy.sparse.csr_matrix(M)`` holds, without its
    per-matrix overhead (a controller's matrices are small and built once per run)."""
    A = np.asarray(M, dtype=float)
    rows, cols = np.nonzero(A)  # row-major order: CSR's
    ptr = np.zeros(A.shape[0] + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=A.shape[0]), out=ptr[1:])
    return {f"{prefix}_ptr": ptr, f"{prefix}_idx": cols.astype(np.int64), f"{prefix}_val": A[rows, cols]}


def extent(exp: Experiment) -> Extent:
    """The sizes of the experiment's index spaces (:class:`fleet.sim.stacking.Extent`: states, augmented
    states, vehicles, outputs, reference channels), by which a stacked record shifts the next fleet's."""
    layout = exp.layout
    return Extent(x=int(layout.xoff[-1]), u=int(layout.uoff[-1]), aug=int(layout.aoff[-1]), vehicle=exp.N,
                  z=exp.N * layout.p, r=layout.p)


def sub_fleet(exp: Experiment, indices: list[int]) -> Experiment:
    """Experiment ``exp`` with only vehicles ``indices`` (and no tracking edges: plants do not couple)."""
    return replace(exp, vehicles=[exp.vehicles[i] for i in indices], edges=[])


def build_plant(exp: Experiment, linear_models: list) -> tuple[Plant, np.ndarray, np.ndarray, int]:
    """Plant arrays, encoder quantisation steps (n_total,), noise sigmas (n_total,) and delay ticks
    (the last three: :func:`build_sensing`)."""
    sensing = build_sensing(exp)
    return build_plant_arrays(exp, linear_models), sensing.qstep, sensing.sigma, sensing.delay


def build_sensing(exp: Experiment) -> Sensing:
    """The fleet's sensors (:class:`fleet.sim.tick.Sensing`): encoder steps of the vehicle types' angle
    states, ``plant.noise`` in SI units, the rates differenced under ``plant.rates: difference``
    (:attr:`vehicles.VehicleType.rate_of`) and the transport delay in control ticks."""
    layout = exp.layout
    n_total = int(layout.xoff[-1])
    qstep = np.zeros(n_total)
    sigma = np.zeros(n_total)
    rate_of = np.full(n_total, -1, dtype=np.int64)
    delays = set()
    for i, v in enumerate(exp.vehicles):
        vt, opts, a = v.vtype, v.plant, int(layout.xoff[i])
        if opts.encoder_counts:
            for k in vt.angle_states:
                qstep[a + k] = 2 * math.pi / opts.encoder_counts
        for name, value in opts.noise.items():
            k = [s.name for s in vt.states].index(name)
            sigma[a + k] = value / display_factor(vt.states[k].unit)[0]
        if opts.rates == "difference":
            for rate, angle in vt.rate_of.items():
                rate_of[a + rate] = a + angle
        delays.add(int(round(opts.delay * exp.run.control_rate)))
    if len(delays) > 1:
        raise ConfigError(f"{exp.path}: plant.delay: all vehicles must share one transport delay (per-vehicle delays "
                         "are not supported by the simulator yet)")
    return Sensing(qstep, sigma, rate_of, delays.pop())


def build_plant_arrays(exp: Experiment, linear_models: list) -> Plant:
    """The truth plant's arrays (:data:`fleet.sim.kernels.Plant`)."""
    layout = exp.layout
    N = exp.N
    nmax = max(v.vtype.n for v in exp.vehicles)
    mmax = max(v.vtype.m for v in exp.vehicles)
    pmax = max(len(v.vtype.parameters) for v in exp.vehicles)
    code = np.zeros(N, dtype=np.int64)
    P = np.zeros((N, pmax))
    Alin = np.zeros((N, nmax, nmax))
    Blin = np.zeros((N, nmax, mmax))
    n_total, m_total = int(layout.xoff[-1]), int(layout.uoff[-1])
    x0, u0 = np.empty(n_total), np.empty(m_total)  # truth trims, filled per vehicle below
    tau = np.zeros(m_total)
    fric = np.zeros((N, 5))
    fric[:, :2] = -1
    lo = np.full(m_total, -np.inf)
    hi = np.full(m_total, np.inf)
    codes = kernel_codes()
    for i, v in enumerate(exp.vehicles):
        vt, opts = v.vtype, v.plant
        a, c = int(layout.xoff[i]), int(layout.uoff[i])
        truth = vehicle_truth(vt, v.params, f"fleet[{i}].params")
        P[i, : len(vt.parameters)] = truth.values
        x0[a : a + vt.n], u0[c : c + vt.m] = truth.x0, truth.u0
        lm = linear_models[i]
        Alin[i, : vt.n, : vt.n] = lm.A
        Blin[i, : vt.n, : vt.m] = lm.B
        if opts.model == "linear":  # the design model, around the design trim
            code[i] = codes["linear"]
            x0[a : a + vt.n], u0[c : c + vt.m] = lm.x0, lm.u0
        else:
            code[i] = codes[vt.name]
        tau[c : c + vt.m] = opts.motor_lag
        if opts.saturation:
            lo[c : c + vt.m], hi[c : c + vt.m] = truth.lo, truth.hi
        if opts.friction:
            pos, vel = vt.friction_axis
            J = truth.inertia
            f = opts.friction
            fric[i] = [a + pos, a + vel, f.static / J, f.coulomb / J, f.viscous / J]
    return Plant(code=code, xoff=layout.xoff, uoff=layout.uoff, P=P, Alin=Alin, Blin=Blin, x0=x0, u0=u0, tau=tau,
                 fric=fric, lo=lo, hi=hi)


def build_controller(exp: Experiment, K: np.ndarray, Ce: np.ndarray, De: np.ndarray, plant: Plant,
                     linear_models: list, laws: "ControlLaws | None" = None) -> Controller:
    """Controller arrays for gain K (u = -K x_aug) and error map e = Ce x_aug + De r.

    The controller's trim (x0, u0) is the design model's: with ``design_params`` differing from the
    truth parameters the feedforward is the nominal one and the integrators absorb the rest. Its input
    limits are the narrowest of the vehicle's limits chain (:func:`fleet.limits.input_limits`: the
    design limits within the actuators' when the truth plant saturates, within ``backend.safety``'s
    input envelope when given); it clamps its commands there and freezes the integrators of a vehicle
    whose command it clamped (anti-windup), so no narrower limit downstream winds them up.
    """
    layout = exp.layout
    p = layout.p
    n_total = int(layout.xoff[-1])
    n_aug = int(layout.aoff[-1])
    if K.shape != (int(layout.uoff[-1]), n_aug) or not np.all(np.isfinite(K)):
        raise ValueError(f"gain K must be a finite {int(layout.uoff[-1])}x{n_aug} matrix, got {K.shape}")
    aug_of_x = np.empty(n_total, dtype=np.int64)
    aug_of_xi = np.empty(exp.N * p, dtype=np.int64)
    zidx = np.empty(exp.N * p, dtype=np.int64)
    owner_u = np.empty(int(layout.uoff[-1]), dtype=np.int64)
    owner_z = np.repeat(np.arange(exp.N), p).astype(np.int64)
    for i, v in enumerate(exp.vehicles):
        a, s = int(layout.xoff[i]), int(layout.aoff[i])
        aug_of_x[a : a + v.vtype.n] = s + np.arange(v.vtype.n)
        aug_of_xi[i * p : (i + 1) * p] = s + v.vtype.n + np.arange(p)
        zidx[i * p : (i + 1) * p] = a + np.asarray(v.vtype.output_states)
        owner_u[layout.uoff[i] : layout.uoff[i + 1]] = i
    x0 = np.concatenate([lm.x0 for lm in linear_models])
    u0 = np.concatenate([lm.u0 for lm in linear_models])
    laws = laws or ControlLaws.matrix_only(exp, int(layout.uoff[-1]))
    u_step = np.concatenate([np.full(v.vtype.m, float(v.plant.input_resolution)) for v in exp.vehicles])
    lo, hi = controller_input_limits(exp)
    estimators = estimator_arrays(exp, linear_models, layout.xoff, layout.uoff)
    return Controller(**_csr_fields("k", K), **_csr_fields("ce", Ce), **_csr_fields("de", De), zidx=zidx,
                      aug_of_x=aug_of_x, aug_of_xi=aug_of_xi, owner_u=owner_u, owner_z=owner_z, x0=x0, u0=u0,
                      lo=lo, hi=hi, **_csr_fields("f", laws.F), law=laws.law, law_par=laws.params,
                      law_state=laws.state.copy(), u_step=u_step, **estimators.fields())


#: the controller's input limits per limits chain (:func:`controller_input_limits`)
_limits: Memo[tuple[np.ndarray, np.ndarray]] = Memo(64)


def controller_input_limits(exp: Experiment) -> tuple[np.ndarray, np.ndarray]:
    """:func:`fleet.limits.input_limits` of ``exp`` (copies), computed once per limits chain: the runs of
    one scenario (its strategies), and the scenarios that leave the chain alone, share it. The key is
    everything the chain is made of (per vehicle its type, truth and design parameters and saturation;
    ``backend.safety``), so a scenario that draws other parameters gets its own limits."""
    key = (repr(exp.backend.safety),) + tuple(
        (v.vtype, bool(v.plant.saturation), tuple(sorted(v.params.items())),
         tuple(sorted(v.design_params.items()))) for v in exp.vehicles)
    lo, hi = _limits.get(key, lambda: input_limits(exp))
    return lo.copy(), hi.copy()


@dataclass
class ControlLaws:
    """What the controller does besides u = u0 - K x_aug: command feedforward F (u += F c) and
    per-vehicle law kernels (codes of :func:`fleet.laws.law_codes`, 0 = none) with their parameters and
    initial state."""

    F: np.ndarray       # (m_total, N p)
    law: np.ndarray     # (N,) int64
    params: np.ndarray  # (N, fleet.laws.law_params_width())
    state: np.ndarray   # (N,)

    @classmethod
    def matrix_only(cls, exp: Experiment, m_total: int) -> "ControlLaws":
        p = exp.vehicles[0].vtype.p
        return cls(np.zeros((m_total, exp.N * p)), np.zeros(exp.N, dtype=np.int64),
                   np.zeros((exp.N, law_params_width())), np.zeros(exp.N))
