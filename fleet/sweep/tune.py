"""Weight tuning with Optuna: diagonal Q and R on a log scale, under closed-loop constraints.

Search space: for every vehicle type of the fleet, log10 of each diagonal entry of Q (states,
then the integrals of the tracking errors) in ``q_range`` and of R (inputs) in ``r_range``; the
same weights for every vehicle of a type (as the shipped experiments do). A *group* of
strategies shares one set of weights and is one Optuna study (``--per-strategy``: one group per
strategy; ``--shared``: one group of all); the group's objective is the sum over its strategies
(and the mean over the scenarios of ``--robust``) of the objective column of the result rows
(:mod:`fleet.sweep.evaluate`): ``followers_l2`` = sum over outputs of the followers' L2 errors,
``total_l2`` = the same over every vehicle.

Constraints (each run of the group, every scenario): the run completes; the dominant
closed-loop damping ratio of the design model (:mod:`designs.modes`) is at least
``min_damping``; every step response settles (2 %) inside the run, within ``max_settling`` if
given; overshoot at most ``max_overshoot`` % if given; no input reaches its saturation limit
unless ``allow_saturation``, and every input stays within ``max_input`` of its half-range around
the centre of its limits (``input_use`` of the rows; 0.8: at most 4 V of a +-5 V amplifier). A trial that violates them scores ``PENALTY * (1 + violation)``
(violation = sum of the relative excesses), so every feasible trial beats every infeasible one
and both samplers (TPE, CMA-ES; both rank-based) see how far a trial is from feasibility.

The study lives in ``DIR/study.db`` (SQLite, Optuna RDB storage): the same command resumes it
and runs only the trials still missing to reach ``trials``. A resumed study is untrusted input:
:func:`open_study` checks the file (an SQLite database of at most :data:`MAX_STUDY_BYTES` and
:data:`MAX_TRIALS` trials), then every trial (state, value, parameters within the search space,
user attributes) before the sampler sees it; :func:`scored` re-scores the best and the start trial
when this process did not score them itself (its trials carry its random ``session`` mark), and
refuses a study whose stored values are not what their weights score.
"""

from __future__ import annotations

import math
import secrets
import sqlite3
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import ConfigError
from ..experiment import Experiment
from .evaluate import Unit, evaluate
from .scenarios import Scenario, apply, base_document

PENALTY = 1e6
OBJECTIVES = {"followers_l2": "followers", "total_l2": "total"}
#: bytes of a study.db to resume (a study of 10,000 trials is a few MiB)
MAX_STUDY_BYTES = 256 * 1024**2
#: trials of a study to resume
MAX_TRIALS = 100_000
#: this process's mark on the trials it scored (trials without it are checked and re-scored before use)
SESSION = secrets.token_hex(16)
#: user attributes fleet tune sets on a trial, and their types
USER_ATTRS = {"start": bool, "details": dict, "seconds": float, "session": str}


class StudyError(ConfigError):
    """A study.db that fleet tune will not resume; the message names the file."""


@dataclass
class Constraints:
    min_damping: float = 0.3
    dominant_rate: float = 0.0  # 1/s, floor of the dominant-mode band (designs.modes)
    max_settling: float | None = None  # s after the step; None: inside the run
    require_settling: bool = True
    max_overshoot: float | None = None  # %
    allow_saturation: bool = False
    max_input: float = 1.0  # largest input_use allowed (fraction of each input's half-range from its centre)


@dataclass
class Space:
    """Log10 bounds of the diagonal weights and the labels of every weight, per vehicle type."""

    labels: dict[str, tuple[list[str], list[str]]]  # type -> (Q labels, R labels)
    q_range: tuple[float, float] = (1e-3, 1e4)
    r_range: tuple[float, float] = (1e-2, 1e2)
    scalar_r: bool = False  # R = r I (one weight for every input of a vehicle, e.g. twin motors)

    @classmethod
    def of(cls, exp: Experiment, q_range, r_range, scalar_r: bool = False) -> Space:
        labels = {}
        for v in exp.vehicles:
            vt = v.vtype
            labels[vt.name] = ([s.name for s in vt.states] + [f"int_e_{o.name}" for o in vt.outputs],
                               [s.name for s in vt.inputs])
        return cls(labels, tuple(q_range), tuple(r_range), scalar_r)

    def names(self) -> list[tuple[str, str, str, tuple[float, float]]]:
        """(optuna parameter name, vehicle type, 'Q'|'R', bounds) of every weight."""
        single = len(self.labels) == 1
        out = []
        for vtype, (ql, rl) in self.labels.items():
            pre = "" if single else f"{vtype}."
            out += [(f"log10_Q.{pre}{lab}", vtype, "Q", self.q_range) for lab in ql]
            out += [(f"log10_R.{pre}{lab}", vtype, "R", self.r_range) for lab in (["r"] if self.scalar_r else rl)]
        return out

    def weights(self, params: dict[str, float]) -> dict[str, tuple[list[float], list[float]]]:
        """Optuna parameters -> {vehicle type: (Q diagonal, R diagonal)} (3 significant digits)."""
        out = {t: ([], []) for t in self.labels}
        for name, vtype, kind, _ in self.names():
            out[vtype][0 if kind == "Q" else 1].append(float(f"{10.0 ** params[name]:.3g}"))
        if self.scalar_r:
            out = {t: (q, r * len(self.labels[t][1])) for t, (q, r) in out.items()}
        return out

    def start(self, exp: Experiment, strategy: str) -> dict[str, float]:
        """The experiment's own diagonal weights of ``strategy`` (clipped into the bounds)."""
        spec = exp.strategy(strategy)
        params = {}
        for name, vtype, kind, (lo, hi) in self.names():
            i = next(k for k, v in enumerate(exp.vehicles) if v.vtype.name == vtype)
            diag = np.diag(spec.Q[i] if kind == "Q" else spec.R[i])
            labels = self.labels[vtype][0 if kind == "Q" else 1]
            label = name.rsplit(".", 1)[-1]
            value = float(np.mean(diag)) if label == "r" and self.scalar_r else float(diag[labels.index(label)])
            params[name] = float(np.clip(math.log10(max(value, lo)), math.log10(lo), math.log10(hi)))
        return params


def weight_assignments(strategies: list[str], weights: dict[str, tuple[list[float], list[float]]],
                       X0: str | None = None) -> list[tuple[tuple, object]]:
    """Assignments (:func:`fleet.sweep.scenarios.apply`) writing the weights (and X0 when given) into
    design.strategies.<name> of every strategy: one list for one vehicle type, else per type."""
    single = len(weights) == 1
    q = next(iter(weights.values()))[0] if single else {t: w[0] for t, w in weights.items()}
    r = next(iter(weights.values()))[1] if single else {t: w[1] for t, w in weights.items()}
    out = []
    for name in strategies:
        where = ("design", "strategies", name)
        out += [(where + ("Q",), q), (where + ("R",), r)] + ([(where + ("X0",), X0)] if X0 else [])
    return out


def with_weights(base: dict, strategies: list[str], weights: dict[str, tuple[list[float], list[float]]],
                 X0: str | None = None) -> dict:
    """The base document with the weights (and X0 when given) written into design.strategies.<name>."""
    return apply(base, weight_assignments(strategies, weights, X0))


def violation(row: dict, c: Constraints) -> float:
    """Sum of the relative constraint excesses of one result row (0 = feasible)."""
    if row["status"] != "completed":
        return 10.0
    v = 0.0
    zeta = row.get("damping_min", float("nan"))
    if c.min_damping > 0:
        v += 1.0 if not math.isfinite(zeta) else max(0.0, c.min_damping - zeta) / c.min_damping
    for key, value in row.items():
        if key.startswith("settling.") and not math.isnan(row[key.replace("settling.", "overshoot.", 1)]):
            if math.isnan(value):
                v += 1.0 if c.require_settling else 0.0
            elif c.max_settling is not None:
                v += max(0.0, value - c.max_settling) / c.max_settling
        if key.startswith("overshoot.") and c.max_overshoot is not None and not math.isnan(value):
            v += max(0.0, value - c.max_overshoot) / max(c.max_overshoot, 1e-9)
    if not c.allow_saturation:
        if row["saturated"] > 0:
            v += 0.01 + row["saturated"]
        if c.max_input < 1.0 and math.isfinite(row["input_use"]):
            v += max(0.0, row["input_use"] - c.max_input) / c.max_input
    return v


def objective_value(row: dict, objective: str) -> float:
    prefix = OBJECTIVES[objective] + "."
    return float(sum(v for k, v in row.items() if k.startswith(prefix)))


@dataclass
class Group:
    """Strategies that share one set of weights: one Optuna study."""

    strategies: list[str]

    @property
    def name(self) -> str:
        return "+".join(self.strategies)


@dataclass
class Tuner:
    exp: Experiment
    space: Space
    constraints: Constraints
    objective: str = "followers_l2"
    X0: str | None = None  # override of the tuned strategies' X0 ("identity" or "step")
    scenarios: list[Scenario] = field(default_factory=list)  # robust tuning: the plants to average over
    base: dict = field(init=False)

    def __post_init__(self):
        self.base = base_document(self.exp)

    def units(self, group: Group, weights, tag: str = "") -> list[Unit]:
        """The runs that score one set of weights: every plant of the group's scenarios with every strategy
        of the group, the weights (and X0) written as assignments into the base document (as
        :func:`with_weights` writes them); ``tag`` prefixes the scenario ids (one trial of a batch)."""
        design = weight_assignments(group.strategies, weights, self.X0)
        plants = self.scenarios or [Scenario("nominal", {}, [])]
        return [Unit(tag + s.id, name, design + s.assignments, s.inputs) for s in plants for name in group.strategies]

    def score(self, group: Group, weights) -> tuple[float, dict]:
        """(value to minimise, details) of one set of weights for the group, evaluated in this process."""
        return self.score_rows(group, evaluate(self.base, str(self.exp.path), self.units(group, weights),
                                               self.constraints.dominant_rate))

    def score_rows(self, group: Group, rows: list[dict]) -> tuple[float, dict]:
        """(value to minimise, details) from the result rows of :meth:`units`."""
        viol = sum(violation(r, self.constraints) for r in rows)
        per = {name: [r for r in rows if r["strategy"] == name] for name in group.strategies}
        objective = sum(float(np.mean([objective_value(r, self.objective) for r in rs])) for rs in per.values())
        details = {"objective": objective, "violation": viol, "feasible": viol == 0.0,
                   "strategies": {name: _summary(rs, self.objective) for name, rs in per.items()}}
        if viol > 0 or not math.isfinite(objective):
            return PENALTY * (1.0 + viol), details
        return objective, details


def _summary(rows: list[dict], objective: str) -> dict:
    """Worst case over the scenarios of one strategy's rows (what the constraints look at);
    settling is NaN when some step response never settles."""
    def worst(metric: str) -> float | None:
        vals = [v for r in rows for k, v in r.items() if k.startswith(metric + ".")
                and math.isfinite(r.get(k.replace(metric, "overshoot", 1), float("nan")))]
        return None if not vals else float("nan") if any(math.isnan(v) for v in vals) else max(vals)
    done = [r for r in rows if r["status"] == "completed"]
    return {"objective": float(np.mean([objective_value(r, objective) for r in rows])),
            "status": sorted({r["status"] for r in rows}),
            "damping_min": min(r.get("damping_min", float("nan")) for r in rows),
            "slowest_tau": max(r.get("slowest_tau", float("nan")) for r in rows),
            "settling_max": worst("settling"), "overshoot_max": worst("overshoot"),
            "saturated": max(r.get("saturated", 0.0) for r in rows),
            "input_use": max(r.get("input_use", float("nan")) for r in rows),
            **{group: {k.split(".", 1)[1]: float(np.mean([r[k] for r in done])) for k in done[0]
                       if k.startswith(f"{group}.")} if done else {} for group in ("followers", "total")}}


def run_study(tuner: Tuner, group: Group, trials: int, storage: str, sampler: str, seed: int,
              progress: bool = True, engine: str = "serial", scheduler: str | None = None,
              workers: int | None = None, batch: int = 1, client=None, security=None):
    """Create or resume the group's study and run it up to ``trials`` finished trials.

    The trials run through :func:`drive`. With the serial engine and ``batch`` 1 one trial is in
    flight at a time, as ``study.optimize`` runs it (the same samples for the same seed); in parallel
    the samplers see the trials still running (TPE's constant liar, CMA-ES generations).
    """
    import optuna


    optuna.logging.set_verbosity(optuna.logging.WARNING)
    start = tuner.space.start(tuner.exp, group.strategies[0])
    if sampler == "cmaes":
        # CMA-ES starts from the centre of the log bounds (Optuna >= 4.9 deprecates x0); the
        # experiment's own weights are still the study's first, enqueued trial
        chosen = optuna.samplers.CmaEsSampler(seed=seed, warn_independent_sampling=False)
    else:
        chosen = optuna.samplers.TPESampler(seed=seed, multivariate=True)
    study = open_study(storage, f"{tuner.exp.name}:{group.name}", chosen, tuner.space)
    finished = finished_trials(study)
    if not finished:
        study.enqueue_trial(start, user_attrs={"start": True})
    missing = max(0, trials - len(finished))
    if not missing:
        return study

    def tell(trial, rows: list[dict], seconds: float) -> None:
        value, details = tuner.score_rows(group, rows)
        trial.set_user_attr("details", details)
        trial.set_user_attr("seconds", seconds)  # wall time of its task, per trial
        trial.set_user_attr("session", SESSION)
        study.tell(trial, value)

    def status() -> str:
        best = study.best_value if study.best_trial else float("nan")
        return f"best {best:.4g}" if best < PENALTY else "no feasible trial yet"

    drive(study, tuner, group, missing, tell, status, progress, engine, scheduler, workers, batch, client, security)
    return study


def finished_trials(study) -> list:
    """The study's finished trials; trials left running by an interrupted session are marked failed
    (and so asked again)."""
    import optuna

    finished = [t for t in study.trials if t.state.is_finished()]
    for t in study.trials:
        if not t.state.is_finished():
            study.tell(t.number, state=optuna.trial.TrialState.FAIL, skip_if_finished=True)
    return finished


def drive(study, tuner: Tuner, group: Group, missing: int, tell, status, progress: bool = True,
          engine: str = "serial", scheduler: str | None = None, workers: int | None = None, batch: int = 1,
          client=None, security=None) -> None:
    """Ask ``missing`` trials of ``study``, score them on the engine and hand each one's rows to
    ``tell(trial, rows, seconds per trial)``; ``status()`` is the progress bar's postfix.

    Optuna's ask-and-tell interface: the trials are asked here and told here (the study's storage is
    touched by this process only); each task of the engine (:class:`fleet.sweep.engines.Pool`)
    scores ``batch`` trials in one :func:`fleet.sweep.evaluate.evaluate` call, and enough tasks are
    kept in flight to keep every worker busy.
    """
    from ..progress import bar
    from .engines import Pool, Task

    bounds = [(name, math.log10(lo), math.log10(hi)) for name, _, _, (lo, hi) in tuner.space.names()]
    batch = max(1, batch)
    pending: dict[int, tuple[list, float]] = {}  # id(task) -> (its trials, submission time)

    def submit(pool: Pool, n: int) -> None:
        trials_, units = [], []
        for _ in range(n):  # ask and sample one trial after the other, as study.optimize does
            trial = study.ask()
            params = {name: trial.suggest_float(name, lo, hi) for name, lo, hi in bounds}
            units += tuner.units(group, tuner.space.weights(params), tag=f"t{trial.number}:")
            trials_.append(trial)
        task = Task(units)
        pending[id(task)] = (trials_, time.perf_counter())
        pool.submit(task)

    with Pool(tuner.base, str(tuner.exp.path), engine, scheduler, workers, tuner.constraints.dominant_rate,
              client, security) as pool, \
            bar(total=missing, desc=f"tune {group.name}", unit="trial", disable=not progress, delay=1.0) as shown:
        asked = 0
        for _ in range(pool.slots):
            if asked < missing:
                submit(pool, min(batch, missing - asked))
                asked += min(batch, missing - asked)
        for task, rows in pool.finished():
            trials_, submitted = pending.pop(id(task))
            seconds = time.perf_counter() - submitted
            for trial in trials_:
                tell(trial, [r for r in rows if r["scenario"].startswith(f"t{trial.number}:")], seconds / len(trials_))
            shown.update(len(trials_))
            shown.set_postfix_str(status())
            if asked < missing:
                submit(pool, min(batch, missing - asked))
                asked += min(batch, missing - asked)


# ------------------------------------------------------------------ resuming a study safely
def open_study(storage: str, name: str, sampler, space: Space):
    """Create study ``name`` in ``storage`` (``sqlite:///PATH``), or load it after checking the file
    and every trial (:func:`check_trials`); :class:`StudyError` names the file."""
    import optuna
    import sqlalchemy.exc

    path = Path(storage.removeprefix("sqlite:///"))
    if path.exists():
        check_database(path)
    try:
        study = optuna.create_study(storage=storage, study_name=name, direction="minimize", sampler=sampler,
                                    load_if_exists=True)
        trials = study.get_trials(deepcopy=False)
        direction = study.direction
    except (sqlalchemy.exc.SQLAlchemyError, sqlite3.Error, RuntimeError, ValueError, KeyError, TypeError,
            AttributeError) as exc:  # what Optuna raises on a database it did not write
        raise StudyError(f"{path}: not a study fleet tune can resume ({type(exc).__name__}: "
                         f"{' '.join(str(exc).split())[:300]}); use a new --out directory") from None
    if direction != optuna.study.StudyDirection.MINIMIZE:
        raise StudyError(f"{path}: study {name} maximises; fleet tune minimises (use a new --out directory)")
    check_trials(trials, space, path)
    return study


def check_database(path: Path) -> None:
    """An SQLite database of bounded size and trial count (read only)."""
    size = path.stat().st_size
    if size > MAX_STUDY_BYTES:
        raise StudyError(f"{path}: {size / 1024**2:,.0f} MiB, more than the {MAX_STUDY_BYTES // 1024**2} MiB of a study "
                         "fleet tune resumes")
    try:
        with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as db:
            if db.execute("PRAGMA quick_check").fetchone() != ("ok",):
                raise StudyError(f"{path}: a damaged SQLite database (PRAGMA quick_check); use a new --out directory")
            count = db.execute("SELECT count(*) FROM trials").fetchone()[0]
    except sqlite3.Error as exc:
        raise StudyError(f"{path}: not an Optuna study ({type(exc).__name__}: {exc}); use a new --out directory") from None
    if count > MAX_TRIALS:
        raise StudyError(f"{path}: {count:,} trials, more than the {MAX_TRIALS:,} fleet tune resumes")


def check_trials(trials, space: Space, path: Path) -> None:
    """Every trial of a resumed study as fleet tune writes them: a known state, a finite non-negative
    value when complete, exactly the search space's parameters within their bounds, and only
    fleet tune's user attributes with their types."""
    import optuna
    from optuna.distributions import FloatDistribution

    State = optuna.trial.TrialState
    bounds = {name: (math.log10(lo), math.log10(hi)) for name, _, _, (lo, hi) in space.names()}
    for t in trials:
        where = f"{path}: trial {t.number}"
        if t.state not in (State.COMPLETE, State.FAIL, State.PRUNED, State.RUNNING, State.WAITING):
            raise StudyError(f"{where}: unknown state {t.state!r}")
        if t.state == State.COMPLETE and (not isinstance(t.value, float) or not 0 <= t.value < math.inf):
            raise StudyError(f"{where}: value {t.value!r} is not a score of fleet tune (finite, >= 0)")
        if t.state == State.COMPLETE and set(t.params) != set(bounds):
            raise StudyError(f"{where}: parameters {sorted(t.params)} are not this search space's {sorted(bounds)} "
                             "(other experiment, --scalar-r or vehicle types?); use a new --out directory")
        for name, value in t.params.items():
            lo, hi = bounds.get(name, (math.nan, math.nan))
            dist = t.distributions.get(name)
            if not (isinstance(value, float) and lo <= value <= hi) or dist != FloatDistribution(lo, hi):
                raise StudyError(f"{where}: parameter {name} = {value!r} is outside this search space "
                                 f"(log10 bounds {lo:g} to {hi:g}); use a new --out directory")
        for key, value in t.user_attrs.items():
            kind = USER_ATTRS.get(key)
            if kind is None or not isinstance(value, kind) or (kind is float and not math.isfinite(value)):
                raise StudyError(f"{where}: user attribute {key!r} is not one fleet tune writes")


@dataclass
class Scored:
    """A trial whose value and details this process computed (or checked by scoring it again)."""

    number: int
    value: float
    params: dict[str, float]
    details: dict


def scored(tuner: Tuner, group: Group, study, path: Path) -> tuple[Scored, Scored]:
    """(best, start) of a finished study. A trial this process did not score (its ``session`` mark
    is not :data:`SESSION`) is scored again; a stored value its weights do not give refuses the study."""
    import optuna

    complete = sorted((t for t in study.get_trials(deepcopy=False) if t.state == optuna.trial.TrialState.COMPLETE),
                      key=lambda t: t.value)
    if not complete:
        raise StudyError(f"{path}: study of {group.name} has no complete trial")
    start = next((t for t in complete if t.user_attrs.get("start")), complete[0])

    def verified(t) -> Scored:
        if t.user_attrs.get("session") == SESSION:
            return Scored(t.number, t.value, dict(t.params), t.user_attrs.get("details") or {})
        value, details = tuner.score(group, tuner.space.weights(t.params))
        if not math.isclose(value, t.value, rel_tol=1e-9, abs_tol=1e-12):
            raise StudyError(f"{path}: trial {t.number} stores the value {t.value:.6g}, but its weights score "
                             f"{value:.6g}: not a study of this experiment by fleet tune; use a new --out directory")
        return Scored(t.number, value, dict(t.params), details)

    return verified(complete[0]), verified(start)
