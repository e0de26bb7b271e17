"""Robust structured LQ: one gain K for a set of plant models (multi-model design).

Given M augmented systems ``(A_k, B_k)`` of the same fleet (identified rigs, or samples of a
parameter spread; same topology, sizes and time domain) and weights ``w_k`` (default 1/M), with
``J_k(K) = trace(P_k X0_k)`` the LQ cost of :mod:`designs.structured` on model k:

* ``objective="average"``: minimise ``J_avg(K) = sum_k w_k J_k(K)``; its gradient and Hessian are
  the weighted sums of the single-model ones (each exact, :class:`designs.structured.StructuredLQ`);
* ``objective="worst_case"``: minimise ``max_k J_k(K)`` through its log-sum-exp smoothing
  ``J_t(K) = t log sum_k w_k exp(J_k / t)``, with gradient ``sum_k s_k grad J_k`` (``s`` the
  soft-max weights) and exact Hessian ``sum_k s_k H_k + (sum_k s_k g_k g_k' - g g') / t``; the
  temperature is lowered in stages ``t = (0.05, 0.01, 0.002) * J_avg(start)``, and at the end
  ``max_k J_k <= J_t <= max_k J_k + t log M`` (weights 1/M); log-sum-exp as the smooth
  approximation of the maximum: Boyd & Vandenberghe, Convex Optimization, sec. 3.1.5.

The method is the multi-model structured LQ of Moerder & Calise (gradient of the summed costs
over a set of plants for fixed-structure output feedback, "Convergence of a numerical algorithm
for calculating optimal output feedback gains", IEEE TAC 30(9), 1985, and its multi-model use in
Ly, Bryson & Cannon, "Design of low-order compensators using parameter optimization",
Automatica 21(3), 1985), minimised by the same Newton-CG as the single-model design
(:func:`designs.structured.minimise`).

Strategies (counterparts of :mod:`designs.lq`, all on the same model set and objective):

* ``serial``: vehicle i's own multi-model gain (full gain of vehicle i alone tracking r, over the
  M versions of vehicle i), started from the single-model LQR gain of the set that stabilises all
  M versions at the least average cost, repeated on the block
  diagonal and evaluated on the coupled systems;
* ``decentralized``: masked (block-diagonal default) multi-model gain started from robust serial,
  so ``J_dec <= J_ser``;
* ``centralized``: full multi-model gain started from robust decentralized, so ``J_cen <= J_dec``
  (a local optimum: the multi-model problem is not convex and has no Riccati solution).

Gain convention as everywhere: ``u = u0 - K x_a`` on deviations from the *nominal* trim.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Sequence

import numpy as np

from .augment import AugmentedSystem
from .errors import DesignError
from .modes import REPORT_FLOOR, dominant_modes
from .masks import block_diagonal, check_mask, full
from .riccati import lqr
from .structured import StructuredLQ, minimise
from .weights import initial_covariance, input_weight, state_weight

OBJECTIVES = ("average", "worst_case")
TEMPERATURES = (0.05, 0.01, 0.002)


class _MultiPoint:
    """The closed loops of one gain on every model, combined by the objective."""

    def __init__(self, prob: "MultiModelLQ", K: np.ndarray, temperature: float | None):
        self.prob, self.K = prob, K
        self.points = [p.point(K) for p in prob.problems]
        self.stable = all(pt.stable for pt in self.points)
        self.lyap = SimpleNamespace(eigenvalues=np.concatenate([pt.lyap.eigenvalues for pt in self.points]),
                                    n_blocks=max(pt.lyap.n_blocks for pt in self.points))
        if not self.stable:
            return
        self.costs = np.array([pt.cost for pt in self.points])
        self.P = self.points[0].P
        w = prob.weights
        if temperature is None:
            self.s = w
            self.cost = float(w @ self.costs)
        else:
            z = self.costs / temperature
            top = z.max()
            e = w * np.exp(z - top)
            self.s = e / e.sum()
            self.cost = float(temperature * (top + math.log(e.sum())))
        self.temperature = temperature
        self._grad = None

    def gradient(self) -> np.ndarray:
        if self._grad is None:
            self.grads = [pt.gradient() for pt in self.points]
            self._grad = sum(s * g for s, g in zip(self.s, self.grads))
        return self._grad


class MultiModelLQ:
    """Multi-model structured problem with the interface :func:`designs.structured.minimise` uses."""

    def __init__(self, problems: Sequence[StructuredLQ], weights: np.ndarray, temperature: float | None = None):
        self.problems = list(problems)
        self.weights = np.asarray(weights, dtype=float)
        self.mask = self.problems[0].mask
        self.temperature = temperature

    def point(self, K: np.ndarray) -> _MultiPoint:
        return _MultiPoint(self, K, self.temperature)

    def hessp(self, pt: _MultiPoint, D: np.ndarray) -> np.ndarray:
        g = pt.gradient()
        H = sum(s * p.hessp(q, D) for s, p, q in zip(pt.s, self.problems, pt.points))
        if pt.temperature is not None:  # curvature of the soft-max itself
            H = H + (sum(s * gk * np.sum(gk * D) for s, gk in zip(pt.s, pt.grads)) - g * np.sum(g * D)) \
                / pt.temperature
        return H * self.mask

    def preconditioner(self, pt: _MultiPoint):
        """The Gauss-Newton preconditioner of the single-model design for the weighted sums of R~ and L."""
        pt.gradient()
        combined = SimpleNamespace(gradient=lambda: None,
                                   L=sum(s * q.L for s, q in zip(pt.s, pt.points)),
                                   Rt=sum(s * q.Rt for s, q in zip(pt.s, pt.points)))
        return self.problems[0].preconditioner(combined)


@dataclass
class RobustDesign:
    """A gain for a model set: ``K`` (``u = u0 - K x_a``), the objective value and every model's cost."""

    strategy: str
    objective: str
    K: np.ndarray
    mask: np.ndarray
    cost: float
    costs: np.ndarray
    iterations: int
    gradient_norm: float
    solver: str
    seconds: float
    max_real_eigenvalue: np.ndarray  # per model: max Re (continuous) or max |z| (discrete)
    sample_period: float | None = None  # s of a discrete design, None for a continuous one
    eigenvalues: tuple[np.ndarray, ...] = ()  # per model: eigenvalues of A_k - B_k K (s- or z-plane)

    def model_modes(self) -> list[dict]:
        """Per model: the dominant damping ratio and slowest time constant (s) of its closed loop
        (:func:`designs.modes.dominant_modes` with :data:`designs.modes.REPORT_FLOOR`, as in run reports);
        None for an unstable model."""
        out = []
        for k, lam in enumerate(self.eigenvalues):
            zeta, tau = dominant_modes(lam, self.sample_period, REPORT_FLOOR)
            stable = bool(np.isfinite(zeta))
            out.append({"model": k, "dominant_damping": float(zeta) if stable else None,
                        "slowest_time_constant_s": float(tau) if stable else None, "stable": stable})
        return out

    def to_json(self) -> dict:
        return {"strategy": self.strategy, "objective": self.objective, "K": self.K.tolist(),
                "mask": self.mask.astype(int).tolist(), "cost": float(self.cost), "costs": self.costs.tolist(),
                "iterations": self.iterations, "gradient_norm": float(self.gradient_norm), "solver": self.solver,
                "seconds": float(self.seconds), "stability_margin": self.max_real_eigenvalue.tolist(),
                "sample_period": self.sample_period, "models": self.model_modes(),
                "eigenvalues": [[[float(z.real), float(z.imag)] for z in sorted(lam, key=lambda z: (z.real, z.imag))]
                                for lam in self.eigenvalues],
                "conventions": f"u = u0 - K x_a on deviations from the nominal trim; cost = objective over the "
                               "model set of trace(P_k X0_k); costs[k] = J_k(K); eigenvalues[k]: [Re, Im] of "
                               "A_k - B_k K (s-plane in 1/s, z-plane when sample_period is set); models[k]: their "
                               "dominant damping and slowest time constant in s (designs.modes, floor "
                               f"{REPORT_FLOOR:g} 1/s)"}


def _problems(systems: Sequence[AugmentedSystem], Q, R, X0, mask: np.ndarray) -> list[StructuredLQ]:
    out = []
    for system in systems:
        groups = [np.arange(s.start, s.stop) for s in system.state_slices]
        out.append(StructuredLQ(system.A, system.B, state_weight(system, Q), input_weight(system, R),
                                initial_covariance(system, X0), mask, system.sample_period is not None, groups))
    return out


def _check_set(systems: Sequence[AugmentedSystem]) -> None:
    if not systems:
        raise DesignError("robust design: the model set is empty")
    first = systems[0]
    for k, s in enumerate(systems[1:], start=1):
        if s.A.shape != first.A.shape or s.B.shape != first.B.shape or s.sample_period != first.sample_period \
                or s.names != first.names:
            raise DesignError(f"robust design: model {k} does not match model 0 (vehicles, sizes and time domain "
                              "must be the same across the set)")


def multi_model_cost(systems: Sequence[AugmentedSystem], K: np.ndarray, Q, R, X0="identity",
                     weights=None, objective: str = "average", temperature: float | None = None,
                     mask: np.ndarray | None = None) -> tuple[float, np.ndarray, np.ndarray]:
    """(objective value, per-model costs, masked gradient) of gain K; the objective is inf (and the cost of
    every model K destabilises) when K does not stabilise the whole set."""
    _check_set(systems)
    mask = full(systems[0]) if mask is None else mask
    weights = np.full(len(systems), 1.0 / len(systems)) if weights is None else np.asarray(weights, float)
    prob = MultiModelLQ(_problems(systems, Q, R, X0, mask), weights,
                        temperature if objective == "worst_case" else None)
    pt = prob.point(K)
    if not pt.stable:
        costs = np.array([q.cost if q.stable else math.inf for q in pt.points])
        return math.inf, costs, np.full(K.shape, np.nan)
    return pt.cost, pt.costs, pt.gradient()


def robust_design(systems: Sequence[AugmentedSystem], strategy: str, Q, R, X0="identity", *,
                  objective: str = "average", weights=None, mask=None, start: np.ndarray | None = None,
                  tol: float = 1e-6, max_iter: int = 200) -> RobustDesign:
    """One gain for every model in ``systems`` (multi-model structured LQ, see the module docstring).

    Parameters
    ----------
    systems : sequence of AugmentedSystem
        M augmented systems of the same fleet (same vehicles, sizes, topology and time domain),
        e.g. built from identified rigs or from samples of a parameter spread.
    strategy : str
        ``"serial"``, ``"decentralized"`` or ``"centralized"``, as in :func:`designs.design`.
    Q, R, X0
        Weights (SI units) and initial-state covariance, as in :func:`designs.design`.
    objective : str, optional
        ``"average"`` (default): minimise ``sum_k w_k trace(P_k X0)``; ``"worst_case"``: minimise
        ``max_k trace(P_k X0)`` through a log-sum-exp smoothing of decreasing temperature.
    weights : array_like, optional
        M positive model weights (default 1/M each; normalised to sum 1).
    mask : ndarray, optional
        0/1 pattern of K for ``decentralized`` (default block-diagonal).
    start : ndarray, optional
        Overrides the strategy's default start gain; it must stabilise every model and respect
        the mask.
    tol : float, optional
        Relative gradient tolerance of the Newton-CG (default 1e-6).
    max_iter : int, optional
        Newton iterations at most (default 200).

    Returns
    -------
    RobustDesign
        ``K`` of ``u = u0 - K x_a`` (deviations from the nominal trims), the objective value
        ``cost``, each model's ``costs``, and per model its largest closed-loop real part
        (``max_real_eigenvalue``; ``stability_margin`` in its JSON).

    Raises
    ------
    DesignError
        Models that do not form one set, an unknown strategy or objective, bad weights, or no
        gain that stabilises every model.

    Examples
    --------
    >>> import vehicles
    >>> from designs import Topology, build_augmented
    >>> from designs.robust import robust_design
    >>> vt = vehicles.get_type("tandem3dof")
    >>> book = vehicles.load_param_set("tandem3dof-liu2006", vt)
    >>> fleets = [vehicles.instance_params(vt, [dict(book, m_h=m_h)] * 2) for m_h in (1.44, 1.6)]  # kg
    >>> systems = [build_augmented(vt.linearise(p), Topology.serial_chain(2)) for p in fleets]
    >>> rd = robust_design(systems, "decentralized", [100, 10, 100, 1, 1, 1, 50, 10], [1, 1])
    >>> rd.K.shape, len(rd.costs), bool((rd.max_real_eigenvalue < 0).all())
    ((4, 16), 2, True)
    """
    t0 = time.perf_counter()
    _check_set(systems)
    if objective not in OBJECTIVES:
        raise DesignError(f"objective must be one of {', '.join(OBJECTIVES)}, got {objective!r}")
    M = len(systems)
    w = np.full(M, 1.0 / M) if weights is None else np.asarray(weights, dtype=float)
    if w.shape != (M,) or np.any(w <= 0):
        raise DesignError(f"weights must be {M} positive numbers")
    w = w / w.sum()
    first = systems[0]
    if strategy == "serial":
        K0 = _robust_serial(systems, Q, R, X0, objective, w, tol, max_iter)
        mask_m, evaluate_only = block_diagonal(first), True
    elif strategy == "decentralized":
        mask_m = block_diagonal(first) if mask is None else check_mask(first, mask)
        K0 = start if start is not None else _robust_serial(systems, Q, R, X0, objective, w, tol, max_iter)
        evaluate_only = False
    elif strategy == "centralized":
        mask_m = full(first)
        K0 = start if start is not None else robust_design(systems, "decentralized", Q, R, X0, objective=objective,
                                                           weights=w, tol=tol, max_iter=max_iter).K
        evaluate_only = False
    else:
        raise DesignError(f"unknown strategy {strategy!r}; known: serial, decentralized, centralized")
    problems = _problems(systems, Q, R, X0, mask_m)
    K, iterations, gnorm = _optimise(problems, w, objective, np.asarray(K0, dtype=float) * mask_m, tol, max_iter,
                                     evaluate_only=evaluate_only)
    final = MultiModelLQ(problems, w, None).point(K)
    value = _objective_value(final.costs, w, objective)
    margins = np.array([_margin(pt.lyap.eigenvalues, first.sample_period is not None) for pt in final.points])
    solver = (f"multi-model Newton-CG ({objective} over {M} models, exact summed gradients and Hessians)"
              + ("; vehicle-wise multi-model gains on the block diagonal" if strategy == "serial" else ""))
    return RobustDesign(strategy, objective, K, mask_m, value, final.costs, iterations, gnorm, solver,
                        time.perf_counter() - t0, margins, first.sample_period,
                        tuple(np.asarray(pt.lyap.eigenvalues) for pt in final.points))


def _objective_value(costs: np.ndarray, w: np.ndarray, objective: str) -> float:
    return float(w @ costs) if objective == "average" else float(costs.max())


def _margin(eigenvalues: np.ndarray, discrete: bool) -> float:
    return float(np.max(np.abs(eigenvalues)) if discrete else np.max(eigenvalues.real))


def _optimise(problems, w, objective, K0, tol, max_iter, evaluate_only=False) -> tuple[np.ndarray, int, float]:
    """Newton-CG on the average, or on the soft-max with decreasing temperatures; returns (K, iterations, |grad|)."""
    prob = MultiModelLQ(problems, w, None)
    pt = prob.point(K0)
    if not pt.stable:
        raise DesignError("robust design: the start gain does not stabilise every model of the set "
                          f"(unstable on model(s) {[k for k, q in enumerate(pt.points) if not q.stable]})")
    if evaluate_only:
        return K0, 0, float(np.linalg.norm(pt.gradient()))
    if objective == "average":
        res = minimise(prob, K0, tol=tol, max_iter=max_iter)
        return res.K, res.iterations, res.gradient_norm
    K, total, gnorm = K0, 0, math.nan
    scale = pt.cost
    for t in TEMPERATURES:
        res = minimise(MultiModelLQ(problems, w, t * scale), K, tol=tol, max_iter=max_iter)
        K, total, gnorm = res.K, total + res.iterations, res.gradient_norm
    return K, total, gnorm


def _robust_serial(systems, Q, R, X0, objective, w, tol, max_iter) -> np.ndarray:
    """Block-diagonal gain of per-vehicle multi-model designs (each vehicle alone tracking r)."""
    first = systems[0]
    discrete = first.sample_period is not None
    K = np.zeros((first.m, first.n))
    Qm, Rm = state_weight(first, Q), input_weight(first, R)
    for i, (s, u) in enumerate(zip(first.state_slices, first.input_slices)):
        singles = [system.single(i) for system in systems]
        Qi, Ri = Qm[s, s], Rm[u, u]
        X0i = initial_covariance(first, X0)[s, s]
        problems = [StructuredLQ(one.A, one.B, Qi, Ri, X0i, full(one), discrete) for one in singles]
        K[u, s] = _optimise(problems, w, objective, _start(singles, problems, w, Qi, Ri, discrete, first.names[i]),
                            tol, max_iter)[0]
    return K


def _start(singles, problems, w, Qi, Ri, discrete: bool, name: str) -> np.ndarray:
    """The single-model LQR gain (of any model of the set) that stabilises every model at the least average cost."""
    best, best_cost = None, math.inf
    prob = MultiModelLQ(problems, w, None)
    for one in singles:
        K0 = lqr(one.A, one.B, Qi, Ri, discrete, "slycot")[0]
        pt = prob.point(K0)
        if pt.stable and pt.cost < best_cost:
            best, best_cost = K0, pt.cost
    if best is None:
        raise DesignError(f"robust serial design of {name}: no single-model LQR gain of the set stabilises every "
                          "model of the set; narrow the model set")
    return best
