"""The three LQ gain strategies of Liu & Nowotny section IV on one augmented system.

* ``serial``: the single-vehicle LQ tracker (paper eq 16, section III) of each vehicle,
  repeated on the block diagonal. One single-vehicle design per distinct
  (linear model, Q_i, R_i), so a mixed fleet gets one design per vehicle kind.
* ``decentralized``: the whole group at once with K restricted to a mask, block-diagonal by
  default (paper eq 38); minimises ``J = trace(P X0)`` by Newton-CG
  (:mod:`designs.structured`) starting from the serial gain, so ``J_dec <= J_serial``
  (or from the certified LMI gain of :mod:`designs.lmi`).
* ``centralized``: unconstrained LQR of the whole group (paper eq 39) through SLICOT.

Every design is checked: finite gain and stable closed loop (which certifies that the pair is
stabilisable); when no stabilising gain results, the PBH test on the augmented pair and the
detectability of (Q, A) say why.
"""

from __future__ import annotations

import time
from typing import Sequence

import numpy as np

from .augment import AugmentedSystem
from .checks import check_cost_ordering, check_detectable, check_finite, check_stabilisable, check_stable
from .errors import DesignError
from .lmi import lmi_gain
from .masks import block_diagonal, check_mask, full
from .result import Design
from .riccati import lqr
from .structured import StructuredLQ, minimise
from .weights import initial_covariance, input_weight, state_weight

STRATEGIES = ("serial", "decentralized", "centralized")


def design(
    aug: AugmentedSystem,
    strategy: str,
    Q,
    R,
    X0="identity",
    sample_period: float | None = None,
    mask=None,
    *,
    start: Design | np.ndarray | str | None = None,
    tol: float = 1e-6,
    max_iter: int = 100,
    riccati: str = "slycot",
    structure: str = "auto",
    time_limit: float | None = None,
    progress=None,
) -> Design:
    """Design one gain for ``aug`` (discretised first when ``sample_period`` is given).

    The gain is that of ``u = u0 - K x_aug`` on deviation variables and minimises the LQ cost
    ``J(K) = trace(P X0)`` of the closed loop under the strategy's structure (Liu & Nowotny,
    sections III-IV).

    Parameters
    ----------
    aug : AugmentedSystem
        The fleet's augmented tracking system (:func:`designs.build_augmented`), continuous time.
    strategy : str
        ``"serial"`` (one single-vehicle LQR per distinct vehicle model, repeated),
        ``"decentralized"`` (structured LQ under ``mask``) or ``"centralized"`` (full LQR).
    Q, R : array_like
        State and input weights in SI units: per-vehicle diagonals (states, then the integrals
        of the tracking errors), one block for every vehicle, or full matrices
        (:mod:`designs.weights`).
    X0 : str or array_like, optional
        ``"identity"`` (default), ``"step"`` or an n_aug x n_aug matrix: the initial-state
        covariance of the cost (:func:`designs.weights.initial_covariance`).
    sample_period : float, optional
        Ts in s for a discrete design (ZOH plant, forward-Euler integrators, ``dlqr``); None
        (default) for continuous time.
    mask : ndarray, optional
        0/1 pattern of K for ``decentralized`` (default :func:`designs.masks.block_diagonal`).
    start : Design, ndarray or str, optional
        Initial gain of ``decentralized``: ``"serial"`` (default; guarantees J_dec <= J_serial),
        ``"lmi"`` (:func:`designs.lmi.lmi_gain`, certified stabilising), a Design or a matrix
        respecting the mask.
    tol : float, optional
        Stop ``decentralized`` when ``||P_mask grad J||_F <= tol * J`` (default 1e-6).
    max_iter : int, optional
        Newton iterations of ``decentralized`` at most (default 100).
    riccati : str, optional
        ``"slycot"`` (default; SLICOT ``sb02md``/``sb02od``, scipy if slycot is missing) or ``"scipy"``.
    structure : str, optional
        ``"auto"`` (block-triangular Lyapunov solves where possible) or ``"dense"``.
    time_limit : float, optional
        Bound in s on the ``decentralized`` optimisation (None: no bound).
    progress : callable, optional
        ``decentralized`` only: called as ``progress(iteration, J, relative gradient norm, seconds)``.

    Returns
    -------
    Design
        The gain ``K`` (m_total x n_aug), ``cost`` = ``trace(P X0)``, closed-loop
        ``eigenvalues``, the weights used, iterations, solver and time taken.

    Raises
    ------
    DesignError
        An unknown strategy, weights of the wrong shape, no stabilising gain, or a
        ``decentralized`` optimisation that did not converge within its limits.

    Examples
    --------
    >>> import vehicles
    >>> from designs import Topology, build_augmented, design
    >>> vtype = vehicles.get_type("tandem3dof")
    >>> models = vtype.linearise(vehicles.default_params(vtype, 3), ids=["heli1", "heli2", "heli3"])
    >>> aug = build_augmented(models, Topology.serial_chain(3))
    >>> d = design(aug, "serial", Q=[100, 10, 100, 1, 1, 1, 50, 10], R=[1, 1])
    >>> d.K.shape
    (6, 24)
    >>> bool(d.cost > 0 and (d.eigenvalues.real < 0).all())
    True
    """
    t0 = time.perf_counter()
    if strategy not in STRATEGIES:
        raise DesignError(f"unknown strategy {strategy!r}; known: {', '.join(STRATEGIES)}")
    if mask is not None and strategy != "decentralized":
        raise DesignError(f"mask applies to the decentralized strategy only, not {strategy!r}")
    system = _in_time_domain(aug, sample_period)
    Qm, Rm, X0m = state_weight(system, Q), input_weight(system, R), initial_covariance(system, X0)
    try:
        if strategy == "centralized":
            fields = _centralized(system, Qm, Rm, X0m, riccati)
        elif strategy == "serial":
            fields = _serial(system, Qm, Rm, X0m, riccati, structure)
        else:
            fields = _decentralized(system, Qm, Rm, X0m, mask, start, tol, max_iter, riccati, structure,
                                    time_limit, progress)
    except _NoStabilisingGain as exc:
        _explain_failure(system, Qm)
        raise DesignError(str(exc)) from None
    return Design(strategy, system, Qm, Rm, X0m, **fields, seconds=time.perf_counter() - t0)


def design_all(
    aug: AugmentedSystem,
    strategies: Sequence[str],
    Q,
    R,
    X0="identity",
    sample_period: float | None = None,
    mask=None,
    **options,
) -> dict[str, Design]:
    """Design several strategies on one system and check their cost ordering.

    Serial first, then decentralized (started from the serial gain, so ``J_dec <= J_ser``),
    then centralized; the ordering ``J_centralized <= J_decentralized <= J_serial`` is checked.

    Parameters
    ----------
    aug : AugmentedSystem
        The fleet's augmented tracking system (:func:`designs.build_augmented`).
    strategies : sequence of str
        A subset of :data:`STRATEGIES`; only those are designed and returned.
    Q, R, X0, sample_period, mask
        As for :func:`design` (SI units; Ts in s).
    **options
        ``tol``, ``max_iter``, ``riccati``, ``structure``, ``time_limit``, ``progress``:
        passed to :func:`design`.

    Returns
    -------
    dict of str to Design
        One design per requested strategy, in the order serial, decentralized, centralized.

    Raises
    ------
    DesignError
        An unknown strategy name, or any failure of :func:`design`.
    CostOrderingError
        ``J_centralized <= J_decentralized <= J_serial`` does not hold.

    Examples
    --------
    >>> import vehicles
    >>> from designs import Topology, build_augmented, design_all
    >>> vtype = vehicles.get_type("tandem3dof")
    >>> aug = build_augmented(vtype.linearise(vehicles.default_params(vtype, 3)), Topology.serial_chain(3))
    >>> ds = design_all(aug, ["serial", "decentralized", "centralized"], Q=[100, 10, 100, 1, 1, 1, 50, 10], R=[1, 1])
    >>> bool(ds["centralized"].cost <= ds["decentralized"].cost <= ds["serial"].cost)
    True
    """
    unknown = [s for s in strategies if s not in STRATEGIES]
    if unknown:
        raise DesignError(f"unknown strategy {unknown[0]!r}; known: {', '.join(STRATEGIES)}")
    system = _in_time_domain(aug, sample_period)
    out: dict[str, Design] = {}
    if "serial" in strategies:
        out["serial"] = design(system, "serial", Q, R, X0, **options)
    if "decentralized" in strategies:
        start = out["serial"] if "serial" in out else None
        out["decentralized"] = design(system, "decentralized", Q, R, X0, mask=mask, start=start, **options)
    if "centralized" in strategies:
        out["centralized"] = design(system, "centralized", Q, R, X0, **options)
    check_cost_ordering(out)
    return out


class _NoStabilisingGain(DesignError):
    """A strategy found no stabilising gain; :func:`design` then looks for the cause."""


def _centralized(system: AugmentedSystem, Qm, Rm, X0m, riccati: str) -> dict:
    """Full LQR of the whole group (paper eq 39)."""
    discrete = system.sample_period is not None
    try:
        K, P, solver = lqr(system.A, system.B, Qm, Rm, discrete, riccati)
        check_finite(K, "centralized")
        eig = np.linalg.eigvals(system.A - system.B @ K)
        check_stable(eig, discrete, "centralized")
    except DesignError as exc:
        raise _NoStabilisingGain(str(exc)) from None
    return dict(K=K, mask=full(system), P=P, cost=float(np.sum(P * X0m)), eigenvalues=eig, iterations=None,
                gradient_norm=None, solver=solver)


def _serial(system: AugmentedSystem, Qm, Rm, X0m, riccati: str, structure: str) -> dict:
    """Single-vehicle trackers on the block diagonal, evaluated on the coupled system."""
    K, solver = _serial_gain(system, Qm, Rm, riccati)
    prob = StructuredLQ(system.A, system.B, Qm, Rm, X0m, block_diagonal(system), system.sample_period is not None,
                        _groups(system), structure)
    pt = prob.point(K)
    if not pt.stable:
        raise _NoStabilisingGain("serial design: the single-vehicle gains do not stabilise the coupled system "
                                 f"({system.topology!r})")
    return dict(K=K, mask=block_diagonal(system), P=pt.P, cost=pt.cost, eigenvalues=pt.lyap.eigenvalues,
                iterations=0, gradient_norm=float(np.linalg.norm(pt.gradient())), solver=solver)


def _decentralized(system: AugmentedSystem, Qm, Rm, X0m, mask, start, tol: float, max_iter: int, riccati: str,
                   structure: str, time_limit: float | None = None, progress=None) -> dict:
    """Structured LQ over the mask (paper eq 38 for the block-diagonal default), from the serial gain."""
    discrete = system.sample_period is not None
    mask = block_diagonal(system) if mask is None else check_mask(system, mask)
    if start is None or (isinstance(start, str) and start == "serial"):
        K0, origin = _serial_gain(system, Qm, Rm, riccati)[0], "serial gain"
    elif isinstance(start, str) and start == "lmi":
        lmi = lmi_gain(system, Qm, Rm, X0m)
        K0, origin = lmi.K, f"LMI gain ({lmi.solver}, certified J <= {lmi.bound:.6g})"
    elif isinstance(start, str):
        raise DesignError(f"start must be 'serial', 'lmi', a Design or a gain matrix, got {start!r}")
    else:
        K0 = np.asarray(start.K if isinstance(start, Design) else start, dtype=float)
        origin = f"{start.strategy} design" if isinstance(start, Design) else "given gain"
        if K0.shape != mask.shape:
            raise DesignError(f"start gain must have shape {mask.shape}, got {K0.shape}")
    if np.any(K0[mask == 0] != 0):
        raise DesignError("start gain has non-zero entries outside the mask (the serial start needs a mask that "
                          "contains the block-diagonal pattern); pass start= explicitly")
    prob = StructuredLQ(system.A, system.B, Qm, Rm, X0m, mask, discrete, _groups(system), structure)
    try:
        res = minimise(prob, K0, tol=tol, max_iter=max_iter, time_limit=time_limit, progress=progress)
    except DesignError as exc:
        raise _NoStabilisingGain(f"decentralized design: {exc}") from None
    check_finite(res.K, "decentralized")
    check_stable(res.eigenvalues, discrete, "decentralized")
    solver = ("Newton-CG, exact gradient and Hessian, "
              f"{'block-triangular' if res.blocks > 1 else 'dense'} Bartels-Stewart Lyapunov solves; "
              f"started from the {origin}")
    return dict(K=res.K, mask=mask, P=res.P, cost=res.cost, eigenvalues=res.eigenvalues, iterations=res.iterations,
                gradient_norm=res.gradient_norm, solver=solver)


def _groups(system: AugmentedSystem) -> list[np.ndarray]:
    return [np.arange(s.start, s.stop) for s in system.state_slices]


def _explain_failure(system: AugmentedSystem, Qm: np.ndarray) -> None:
    """After a failed design: raise the PBH (stabilisability) or detectability error if that is the cause.

    A stable closed loop certifies stabilisability, so these O(n^3) checks only run on failure.
    """
    discrete = system.sample_period is not None
    check_stabilisable(system.A, system.B, system.state_labels, discrete)
    check_detectable(system.A, Qm, system.state_labels, discrete)


def _in_time_domain(aug: AugmentedSystem, sample_period: float | None) -> AugmentedSystem:
    if sample_period is None:
        return aug
    if aug.sample_period is not None:
        if aug.sample_period != sample_period:
            raise DesignError(f"system is discrete with sample period {aug.sample_period:g} s, "
                              f"sample_period={sample_period!r} was requested")
        return aug
    return aug.discretise(sample_period)


def _serial_gain(system: AugmentedSystem, Qm: np.ndarray, Rm: np.ndarray, riccati: str) -> tuple[np.ndarray, str]:
    """Block-diagonal K of single-vehicle LQ trackers, one design per distinct (model, Q_i, R_i)."""
    discrete = system.sample_period is not None
    K = np.zeros((system.m, system.n))
    gains: dict[tuple, np.ndarray] = {}
    solver = ""
    for i, (s, u) in enumerate(zip(system.state_slices, system.input_slices)):
        mo, Qi, Ri = system.models[i], Qm[s, s], Rm[u, u]
        key = (mo.A.tobytes(), mo.B.tobytes(), mo.H.tobytes(), Qi.tobytes(), Ri.tobytes())
        if key not in gains:
            one = system.single(i)
            what = f"vehicle {system.names[i]} alone"
            check_stabilisable(one.A, one.B, one.state_labels, discrete, what=f"(A, B) of {what}")
            check_detectable(one.A, Qi, one.state_labels, discrete)
            gains[key], _, solver = lqr(one.A, one.B, Qi, Ri, discrete, riccati)
            check_finite(gains[key], f"serial ({what})")
        K[u, s] = gains[key]
    return K, f"{solver}; {len(gains)} single-vehicle design(s) on the block diagonal"
