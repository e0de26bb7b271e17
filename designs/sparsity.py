"""Sparsity-promoting LQ: which communication links between helicopters earn their place.

Method: F. Lin, M. Fardad, M. R. Jovanovic, "Design of optimal sparse feedback gains via the
alternating direction method of multipliers", IEEE TAC 58(9), 2013. For each penalty ``gamma``

    minimise  J(K) + gamma sum_{i != j} w_ij ||K_ij||_F          (block sparsity, their sec. V)

with ``K_ij`` the block from vehicle j's augmented states to vehicle i's inputs (a link j -> i:
vehicle i needs vehicle j's states); the own blocks ``K_ii`` are free. ADMM on ``K - G = 0``
(their eqs 8-10):

* K-step: ``K = argmin J(K) + rho/2 ||K - (G - Lam/rho)||_F^2``: Newton-CG of
  :func:`designs.structured.minimise` on the proximal cost (exact gradient ``grad J + rho (K - U)``
  and Hessian ``H + rho I``), warm-started;
* G-step: block soft thresholding ``G_ij = max(0, 1 - a_ij / ||V_ij||_F) V_ij``,
  ``a_ij = gamma w_ij / rho``, ``V = K + Lam / rho`` (own blocks ``G_ii = V_ii``);
* ``Lam += rho (K - G)``; stop when ``||K - G||_F`` and ``||G - G_prev||_F`` are below
  ``1e-4 ||K||_F``.

Weights: reweighted l1 (their sec. II-C, after Candes, Wakin & Boyd 2008):
``w_ij = 1 / (||K_ij||_F + eps)`` from the previous gamma's solution (the centralized gain for the
first), ``eps = 1e-3 max ||K_ij||``. Gammas are relative: ``gamma = gamma_rel J_c / sum w_ij ||K_c,ij||``.
Polishing (their sec. IV): the structured optimal gain on the identified pattern (block diagonal plus
the surviving links; :func:`designs.lq.design`, ``decentralized`` with that mask), started from the
block-diagonal optimum so that every polished gain is stabilising and ``J <= J_decentralized``.
At ``gamma = 0`` every link survives and the polished gain is the centralized LQR gain; for large
gamma no link survives and it is the block-diagonal (decentralized) gain.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .augment import AugmentedSystem
from .errors import DesignError
from .lq import design
from .masks import block_diagonal, full
from .result import Design
from .structured import StructuredLQ, minimise
from .weights import initial_covariance, input_weight, state_weight


@dataclass
class SparsePoint:
    """One gamma of the sweep: the surviving links (follower i, source j) and the polished design."""

    gamma_rel: float
    gamma: float | None  #: absolute penalty; None when no link was left to penalise
    links: list[tuple[int, int]]
    admm_iterations: int
    polished: Design

    @property
    def n_links(self) -> int:
        return len(self.links)


@dataclass
class SparsitySweep:
    centralized: Design
    decentralized: Design
    points: list[SparsePoint] = field(default_factory=list)

    def to_json(self) -> dict:
        names = self.centralized.system.names
        return {
            "method": "Lin, Fardad & Jovanovic 2013, block-sparse ADMM with reweighting, polished on the pattern",
            "J_centralized": self.centralized.cost, "J_decentralized": self.decentralized.cost,
            "possible_links": len(names) * (len(names) - 1),
            "points": [{"gamma_rel": p.gamma_rel, "gamma": p.gamma, "n_links": p.n_links,
                        "links": [f"{names[j]} -> {names[i]}" for i, j in p.links], "cost": p.polished.cost,
                        "cost_over_centralized": p.polished.cost / self.centralized.cost,
                        "admm_iterations": p.admm_iterations} for p in self.points],
        }


class _ProximalPoint:
    def __init__(self, base, U: np.ndarray, rho: float):
        self.base, self.K, self.stable = base, base.K, base.stable
        self.lyap, self.U, self.rho = base.lyap, U, rho
        if self.stable:
            self.P = base.P
            self.cost = base.cost + 0.5 * rho * float(np.sum((base.K - U) ** 2))

    def gradient(self) -> np.ndarray:
        return self.base.gradient() + self.rho * (self.K - self.U)


class _Proximal:
    """J(K) + rho/2 ||K - U||^2 with the interface of :func:`designs.structured.minimise` (full mask)."""

    def __init__(self, prob: StructuredLQ, U: np.ndarray, rho: float):
        self.prob, self.U, self.rho, self.mask = prob, U, rho, prob.mask

    def point(self, K):
        return _ProximalPoint(self.prob.point(K), self.U, self.rho)

    def hessp(self, pt, D):
        return self.prob.hessp(pt.base, D) + self.rho * D * self.mask

    def preconditioner(self, pt):
        return self.prob.preconditioner(pt.base)


def _blocks(aug: AugmentedSystem) -> list[tuple[int, int, slice, slice]]:
    """(i, j, input rows of i, augmented columns of j) for every off-diagonal vehicle pair."""
    return [(i, j, u, s) for i, u in enumerate(aug.input_slices) for j, s in enumerate(aug.state_slices) if i != j]


def _admm(prob: StructuredLQ, K: np.ndarray, blocks, weights: np.ndarray, gamma: float, rho: float,
          max_iter: int) -> tuple[np.ndarray, int]:
    G, Lam = K.copy(), np.zeros_like(K)
    for it in range(1, max_iter + 1):
        K = minimise(_Proximal(prob, G - Lam / rho, rho), K, tol=1e-6, max_iter=100).K
        V = K + Lam / rho
        G_prev, G = G, V.copy()
        for (i, j, u, s), w in zip(blocks, weights):
            norm = np.linalg.norm(V[u, s])
            G[u, s] = 0.0 if norm <= gamma * w / rho else (1.0 - gamma * w / (rho * norm)) * V[u, s]
        Lam += rho * (K - G)
        scale = 1e-4 * max(np.linalg.norm(K), 1e-12)
        if np.linalg.norm(K - G) <= scale and np.linalg.norm(G - G_prev) <= scale:
            return G, it
    return G, max_iter


def sparsity_sweep(aug: AugmentedSystem, Q, R, X0="identity", gammas: Sequence[float] = (0.0, 1e-3, 1e-2, 0.1, 1.0),
                   rho_rel: float = 10.0, max_admm: int = 300, on_point=None) -> SparsitySweep:
    """Sparse gains for increasing relative penalties ``gammas`` (see the module docstring).

    ``rho = rho_rel J_c / ||K_c||_F^2`` (J_c, K_c: centralized cost and gain). ``on_point(point)`` is
    called after each gamma (progress).
    """
    if aug.n_vehicles < 2:
        raise DesignError("sparsity search needs at least two vehicles (links are between vehicles)")
    if any(g < 0 for g in gammas) or list(gammas) != sorted(gammas):
        raise DesignError("gammas must be non-negative and increasing")
    cen = design(aug, "centralized", Q, R, X0)
    ser = design(aug, "serial", Q, R, X0)
    dec = design(aug, "decentralized", Q, R, X0, start=ser)
    discrete = aug.sample_period is not None
    prob = StructuredLQ(aug.A, aug.B, state_weight(aug, Q), input_weight(aug, R), initial_covariance(aug, X0),
                        full(aug), discrete, [np.arange(s.start, s.stop) for s in aug.state_slices])
    blocks = _blocks(aug)
    rho = rho_rel * cen.cost / float(np.sum(cen.K ** 2))
    sweep = SparsitySweep(cen, dec)
    K = cen.K.copy()
    for gamma_rel in gammas:
        norms = np.array([np.linalg.norm(K[u, s]) for _, _, u, s in blocks])
        if not norms.any():  # no link left: larger penalties keep it so
            sweep.points.append(SparsePoint(gamma_rel, None, [], 0, dec))
            if on_point is not None:
                on_point(sweep.points[-1])
            continue
        eps = 1e-3 * max(norms.max(), 1e-12)
        weights = 1.0 / (norms + eps)
        gamma = gamma_rel * cen.cost / max(float(weights @ norms), 1e-300)
        G, its = _admm(prob, K, blocks, weights, gamma, rho, max_admm) if gamma > 0 else (cen.K.copy(), 0)
        links = [(i, j) for i, j, u, s in blocks if np.any(G[u, s] != 0.0)]
        sweep.points.append(SparsePoint(gamma_rel, gamma, links, its, _polish(aug, Q, R, X0, links, dec, cen)))
        if on_point is not None:
            on_point(sweep.points[-1])
        if prob.point(G).stable:
            K = G
    return sweep


def _polish(aug, Q, R, X0, links, dec: Design, cen: Design) -> Design:
    """Structured optimum on block diagonal + links, from the block-diagonal optimum."""
    if len(links) == aug.n_vehicles * (aug.n_vehicles - 1):
        return cen
    if not links:
        return dec
    mask = block_diagonal(aug)
    for i, j in links:
        mask[aug.input_slices[i], aug.state_slices[j]] = 1
    return design(aug, "decentralized", Q, R, X0, mask=mask, start=dec)
