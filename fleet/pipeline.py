"""The main job: experiment -> linear models -> augmented system -> gains -> runs -> reports.

Shared by ``fleet design``, ``fleet run`` and ``fleet compare`` and by every backend (the
in-process simulation, the Zenoh bus), so every command designs and flies the same way.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

import designs
from vehicles import LinearModel

from .backend import Backend, SimBackend
from .closed_loop import closed_loop
from .controllers import own_controllers
from .experiment import OWN, Experiment, ExperimentError
from .report import tracking_report
from .robust_models import design_robust, models_spec
from .runlog import RunLog


MASKS = {"block_diagonal": designs.block_diagonal, "own_plus_predecessor_outputs": designs.own_plus_predecessor_outputs}


@dataclass
class Prepared:
    """Everything the designs need, computed once per experiment."""

    models: list[LinearModel]
    topology: "designs.Topology"
    aug: "designs.AugmentedSystem"
    designs: dict[str, "designs.Design"] = field(default_factory=dict)


def prepare(exp: Experiment) -> Prepared:
    """Linearise every vehicle at its trim and build the augmented tracking system.

    Parameters
    ----------
    exp : Experiment
        A validated experiment (:func:`fleet.experiment.load_experiment`).

    Returns
    -------
    Prepared
        ``models`` (each vehicle's :class:`vehicles.LinearModel` on its design parameters, SI
        units), the ``topology``, the augmented system ``aug`` and an empty ``designs`` cache.

    Raises
    ------
    ExperimentError
        A topology the fleet cannot fly, naming the experiment file.

    Examples
    --------
    >>> from fleet.experiment import load_experiment
    >>> from fleet.pipeline import prepare
    >>> exp = load_experiment("experiments/liu2006_elevation_step.yaml")
    >>> prep = prepare(exp)
    >>> prep.models[0].A.shape, prep.aug.A.shape      # one vehicle; the fleet's augmented system
    ((6, 6), (24, 24))
    """
    models = []
    for i, v in enumerate(exp.vehicles):
        params = v.vtype.make_params([v.design_params], [f"fleet[{i}].design_params"])
        models += v.vtype.linearise(params, [v.id])
    try:
        topology = designs.Topology.from_edges(exp.N, exp.edges, names=[v.id for v in exp.vehicles])
        aug = designs.build_augmented(models, topology)
    except designs.DesignError as exc:
        text = str(exc)
        raise ExperimentError(f"{exp.path}: {text if text.startswith('topology') else 'topology: ' + text}") from None
    return Prepared(models, topology, aug)


def design_strategies(exp: Experiment, prep: Prepared, names: list[str] | None = None,
                      progress: bool = False) -> dict:
    """Design the requested strategies of an experiment (cached in ``prep.designs``).

    Serial first: decentralized starts from it (or from the LMI gain with ``design.start: lmi``);
    with ``design.models`` each strategy is its multi-model counterpart (:mod:`designs.robust`).
    When the strategies share Q, R and X0 their costs must obey
    ``J_centralized <= J_decentralized <= J_serial``.

    Parameters
    ----------
    exp : Experiment
        The experiment; its ``design`` section gives weights, X0, mask, sample period.
    prep : Prepared
        From :func:`prepare`.
    names : list of str, optional
        Strategies to design (default: every strategy of the experiment but ``own``).
    progress : bool, optional
        Print a line per Newton iteration of a decentralized design that takes more than a second.

    Returns
    -------
    dict of str to Design
        One design per requested strategy: ``K`` of ``u = u0 - K x_aug``, ``cost`` =
        ``trace(P X0)``, closed-loop eigenvalues.

    Raises
    ------
    ExperimentError
        A strategy the experiment does not define, or a design that fails (naming
        ``design.strategies.<name>``).
    designs.CostOrderingError
        The costs of comparable strategies are not ordered.

    Examples
    --------
    >>> from fleet.experiment import load_experiment
    >>> from fleet.pipeline import prepare
    >>> exp = load_experiment("experiments/liu2006_elevation_step.yaml")
    >>> from fleet.pipeline import design_strategies
    >>> designed = design_strategies(exp, prepare(exp), ["serial", "decentralized"])
    >>> designed["decentralized"].K.shape, bool(designed["decentralized"].cost <= designed["serial"].cost)
    ((6, 24), True)
    """
    from .progress import DesignProgress

    wanted = [n for n in (names or [s.name for s in exp.strategies]) if n != OWN]
    for name in wanted:
        exp.strategy(name)  # refuse names the experiment does not define
    needed = list(wanted)
    if "decentralized" in needed and "serial" not in needed:
        needed.insert(0, "serial")
    if models_spec(exp):  # design.models: the multi-model counterparts fill prep.designs
        design_robust(exp, prep, needed, MASKS)
    for name in ("serial", "decentralized", "centralized"):
        if name not in needed or name in prep.designs:
            continue
        spec = exp.strategy(name) if name in [s.name for s in exp.strategies] else exp.strategies[0]
        decentralized = name == "decentralized"
        start = "lmi" if exp.design.start == "lmi" else prep.designs.get("serial")
        shown = DesignProgress(name, enabled=progress)
        try:
            prep.designs[name] = designs.design(
                prep.aug, name, spec.Q, spec.R, X0=spec.X0, sample_period=exp.sample_period,
                mask=MASKS[spec.mask](prep.aug) if decentralized else None,
                start=start if (start is not None and decentralized) else None,
                time_limit=exp.design.time_limit if decentralized else None,
                progress=shown if decentralized else None,
            )
        except designs.DesignError as exc:
            raise ExperimentError(f"{exp.path}: design.strategies.{name}: {exc}") from None
        finally:
            shown.close()
    comparable = comparable_strategies(exp, list(prep.designs))
    if len(comparable) > 1:
        designs.check_cost_ordering({n: prep.designs[n] for n in comparable})
    return {name: prep.designs[name] for name in wanted}


def comparable_strategies(exp: Experiment, names: list[str]) -> list[str]:
    """The designed strategies whose costs can be ordered: those sharing Q, R and X0 with the first.

    Parameters
    ----------
    exp : Experiment
        The experiment whose ``design.strategies`` define the weights.
    names : list of str
        Strategy names, the first one the reference.

    Returns
    -------
    list of str
        The names, in order, whose Q, R and X0 equal the first one's.

    Examples
    --------
    >>> from fleet.experiment import load_experiment
    >>> from fleet.pipeline import prepare
    >>> exp = load_experiment("experiments/liu2006_elevation_step.yaml")
    >>> from fleet.pipeline import comparable_strategies
    >>> comparable_strategies(exp, ["serial", "decentralized", "centralized"])   # centralized has its own weights
    ['serial', 'decentralized']
    """
    defined = {s.name: s for s in exp.strategies}
    specs = [defined.get(n, exp.strategies[0]) for n in names]
    if not specs:
        return []
    first = specs[0]
    same = lambda a, b: all(np.array_equal(x, y) for x, y in zip(a, b))  # noqa: E731
    return [n for n, s in zip(names, specs)
            if same(s.Q, first.Q) and same(s.R, first.R) and _same_x0(s.X0, first.X0)]


def _same_x0(a, b) -> bool:
    if isinstance(a, str) or isinstance(b, str):
        return isinstance(a, str) and isinstance(b, str) and a == b
    return np.array_equal(a, b)


def run_strategy(exp: Experiment, prep: Prepared, name: str, progress: bool = True,
                 backend: Backend | None = None) -> tuple[RunLog, dict]:
    """Design (if needed) and fly one strategy, then report it; every backend reports with the same code.

    Parameters
    ----------
    exp : Experiment
        The experiment (``run.duration`` s, ``run.control_rate`` Hz, the plant, the reference).
    prep : Prepared
        From :func:`prepare`.
    name : str
        A strategy of the experiment, or ``own`` (the vehicles' own controllers).
    progress : bool, optional
        Show a progress bar (default True).
    backend : Backend, optional
        Where it flies (default :class:`fleet.backend.SimBackend`, in process; the bus backend
        is :class:`fleet.bus.backend.BusBackend`).

    Returns
    -------
    log : RunLog
        The run's arrays (SI units; ``r``, ``z``, ``c``, ``xi`` deviations from trim, ``x``,
        ``u`` absolute), also for an aborted or interrupted run.
    report : dict
        The ``report.json`` content: status, L2 errors per output and vehicle (deg·s^0.5 for
        angles), step metrics, peak inputs, the design model's closed loop.

    Examples
    --------
    >>> from fleet.experiment import load_experiment
    >>> from fleet.pipeline import prepare
    >>> exp = load_experiment("experiments/liu2006_elevation_step.yaml")
    >>> from fleet.pipeline import run_strategy
    >>> exp.run.duration = 0.5                          # s
    >>> log, report = run_strategy(exp, prepare(exp), "serial", progress=False)
    >>> report["status"], report["pairs"]
    ('completed', ['r -> heli1', 'heli1 -> heli2', 'heli2 -> heli3'])
    >>> log.z.shape                                     # (ticks, vehicles, outputs) at 1 kHz
    (501, 3, 2)
    """
    K, laws = gains(exp, prep, name, progress)
    log = (backend or SimBackend()).fly(exp, name, K, laws, prep, progress)
    log.meta.setdefault("strategy", name)
    return log, strategy_report(exp, prep, name, K, laws, log)


def strategy_report(exp: Experiment, prep: Prepared, name: str, K: np.ndarray, laws, log: RunLog) -> dict:
    """The report of one flown strategy.

    Parameters
    ----------
    exp : Experiment
        The experiment flown.
    prep : Prepared
        From :func:`prepare`.
    name : str
        The strategy flown.
    K : ndarray
        Its gain (m_total x n_aug), ``u = u0 - K x_aug``.
    laws : object or None
        The vehicles' own control laws (strategy ``own``), else None.
    log : RunLog
        The run's log.

    Returns
    -------
    dict
        :func:`fleet.report.tracking_report` of the log, plus ``closed_loop`` (the design
        model's dominant damping and slowest time constant, :mod:`fleet.closed_loop`) when
        the strategy has one.
    """
    report = tracking_report(exp, name, log)
    section = closed_loop(exp, prep, name, K, laws)
    if section is not None:
        report["closed_loop"] = section
    return report


def gains(exp: Experiment, prep: Prepared, name: str, progress: bool = False):
    """The gain and control laws of strategy ``name``.

    Parameters
    ----------
    exp : Experiment
        The experiment.
    prep : Prepared
        From :func:`prepare`; designs are cached in it.
    name : str
        A coordinated strategy of the experiment, or ``own``.
    progress : bool, optional
        Show the decentralized design's progress lines.

    Returns
    -------
    K : ndarray
        The gain (m_total x n_aug) of ``u = u0 - K x_aug``.
    laws : object or None
        The vehicles' own control laws for ``own``, None for a coordinated design.
    """
    if name == OWN:
        return own_controllers(exp, prep.models)
    exp.strategy(name)
    return design_strategies(exp, prep, [name], progress)[name].K, None
