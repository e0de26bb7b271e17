"""Multi-objective weight tuning: the Pareto front of tracking error, control effort and damping.

One Optuna multi-objective study per strategy (each strategy its own diagonal Q and R, the search
space of :class:`fleet.sweep.tune.Space`), over the objectives (:func:`objectives`)

* the tuner's error objective (``followers_l2`` by default; :mod:`fleet.sweep.tune`), minimised;
* ``effort_peak`` and ``effort_rms``: peak and rms of u - u_trim (:mod:`fleet.sweep.effort`), minimised;
* ``noise_rms``: the input noise rms, minimised, only when some truth plant has noise or encoders;
* ``damping``: the dominant closed-loop damping ratio of the design model, maximised.

With ``--robust`` scenarios the error is their mean, the efforts their maximum and the damping
their minimum. The hard constraints of :func:`fleet.sweep.tune.violation` (summed over the runs of
a trial) go to the sampler through Optuna's ``constraints_func`` (a trial is feasible iff its
violation is 0), not as a penalty: NSGA-II and TPE rank infeasible trials after feasible ones by
their violation (``Trial.set_constraint``; ``constraints_func`` on Optuna 4). The study ``<experiment>:<strategy>:pareto`` lives in ``DIR/study.db`` next to
single-objective studies and resumes like them; the experiment's own weights are its first trial.

The front table (:data:`FRONT_COLUMNS`) keeps every feasible trial that no other feasible trial
of the same strategy dominates in all objectives, plus the experiment's own weights ("shipped")
wherever they fall; :func:`best_point` and :func:`reduction` read it at a given damping and effort.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from ..config.errors import ConfigError
from .effort import has_noise
from .tune import PENALTY, Group, StudyError, Tuner, check_database, drive, finished_trials
from .write import atomic, write_json

SAMPLERS = ("nsga2", "tpe")

#: columns of front.parquet / front.csv: (unit, meaning); {error}, {input} are filled per experiment
FRONT_COLUMNS = {
    "strategy": ("-", "gain strategy"),
    "trial": ("-", "trial number in the strategy's study (DIR/study.db)"),
    "shipped": ("-", "true for the experiment's own weights (the study's first trial)"),
    "on_front": ("-", "no feasible trial of the strategy is at least as good in every objective and better in one"),
    "feasible": ("-", "every run met the hard constraints (violation 0)"),
    "violation": ("-", "sum of the relative constraint excesses (fleet.sweep.tune.violation)"),
    "error": ("{error}", "the error objective: followers' (or every vehicle's) L2 error summed over outputs"),
    "leader_error": ("{error}", "the leader's (the vehicles tracking r) L2 error summed over outputs: a lazy "
                                "leader makes the followers' error small"),
    "effort_peak": ("{input}", "max |u - u_trim| over ticks, vehicles and inputs (u_trim: hover trim)"),
    "effort_rms": ("{input}", "rms of u - u_trim over ticks, vehicles and inputs"),
    "noise_rms": ("{input}", "rms of u minus its centred 0.1 s moving average"),
    "damping": ("-", "dominant closed-loop damping ratio of the design model (designs.modes)"),
    "slowest_tau": ("s", "time constant of the slowest closed-loop mode of the design model"),
    "input_use": ("-", "max |u - centre| / half-range of the input limits (1 = at a limit)"),
    "settling_max": ("s", "slowest 2 % settling time after a step (NaN: some step never settles)"),
    "Q.<label>, R.<label>": ("SI", "the trial's diagonal weights (rad, rad/s, rad s; V), vehicle type "
                                   "prefixed in mixed fleets"),
}


def objectives(exp) -> list[tuple[str, str]]:
    """(front column, 'minimize' | 'maximize') of every objective of the experiment."""
    out = [("error", "minimize"), ("effort_peak", "minimize"), ("effort_rms", "minimize")]
    if has_noise(exp):
        out.append(("noise_rms", "minimize"))
    return out + [("damping", "maximize")]


def units(exp) -> dict[str, str]:
    """Units of the error and input columns, e.g. {'error': 'deg*s^0.5', 'input': 'V'}."""
    from ..units import display_factor

    errors = sorted({f"{display_factor(o.unit)[1]}*s^0.5" for v in exp.vehicles for o in v.vtype.outputs})
    inputs = sorted({s.unit for v in exp.vehicles for s in v.vtype.inputs})
    return {"error": " + ".join(errors), "input": " + ".join(inputs)}


def metrics(tuner: Tuner, group: Group, rows: list[dict]) -> tuple[dict, dict]:
    """(objective and summary columns, the tuner's details) of one trial's rows."""
    _, details = tuner.score_rows(group, rows)
    [summary] = details["strategies"].values()

    def worst(column: str) -> float:
        vals = [r.get(column, math.nan) for r in rows]
        return math.nan if not vals or any(not math.isfinite(v) for v in vals) else float(max(vals))

    out = {"error": details["objective"], "effort_peak": worst("effort_peak"), "effort_rms": worst("effort_rms"),
           "noise_rms": worst("noise_rms"), "damping": summary["damping_min"], "slowest_tau": summary["slowest_tau"],
           "input_use": summary["input_use"],
           "settling_max": math.nan if summary["settling_max"] is None else summary["settling_max"],
           "violation": details["violation"], "feasible": details["feasible"]}
    return out, details


def _constraints(trial) -> list[float]:
    """Optuna 4's constraints_func: the trial's violation (<= 0 feasible); a trial without one is infeasible."""
    return [float(trial.user_attrs.get("violation", 1.0))]


def _set_constraint(trial, violation: float) -> None:
    """Optuna >= 5: the violation as the trial's constraint (the samplers read it); Optuna 4 reads the
    user attribute through :func:`_constraints`."""
    trial.set_user_attr("violation", violation)
    if hasattr(trial, "set_constraint"):
        trial.set_constraint("violation", violation)


def _sampler(name: str, seed: int, population: int):
    import optuna

    legacy = {} if hasattr(optuna.trial.Trial, "set_constraint") else {"constraints_func": _constraints}
    if name == "nsga2":
        return optuna.samplers.NSGAIISampler(population_size=population, seed=seed, **legacy)
    if name == "tpe":
        return optuna.samplers.TPESampler(seed=seed, multivariate=True, **legacy)
    raise ConfigError(f"--sampler {name}: a Pareto study samples with {' or '.join(SAMPLERS)}")


def population_of(trials: int) -> int:
    """NSGA-II generation size for a budget: about six generations, 8 to 50 trials each."""
    return int(min(50, max(8, trials // 6)))


def run_pareto_study(tuner: Tuner, strategy: str, trials: int, storage: str, sampler: str = "nsga2", seed: int = 0,
                     progress: bool = True, engine: str = "serial", scheduler: str | None = None,
                     workers: int | None = None, batch: int = 1, client=None, security=None):
    """Create or resume the strategy's multi-objective study and run it up to ``trials`` finished trials
    (a resumed study file is first checked for size, integrity and trial count, as ``fleet tune`` does)."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    group = Group([strategy])
    spec = [name for name, _ in objectives(tuner.exp)]
    name = f"{tuner.exp.name}:{strategy}:pareto"
    population = population_of(trials)
    path = Path(storage.removeprefix("sqlite:///"))
    if path.exists():
        check_database(path)
    try:
        old = optuna.load_study(study_name=name, storage=storage)
    except KeyError:
        old = None
    except Exception as exc:  # noqa: BLE001 - what Optuna and SQLAlchemy raise on a database they did not write
        raise StudyError(f"{path}: not a study fleet tune can resume ({type(exc).__name__}: "
                         f"{' '.join(str(exc).split())[:300]}); use a new --out directory") from None
    if old is not None and old.user_attrs.get("objectives") != spec:
        raise ConfigError(f"{storage}: study {name} has the objectives {old.user_attrs.get('objectives')}, this "
                          f"experiment {spec}; use another --out")
    if old is not None:
        population = int(old.user_attrs.get("population", population))
    study = optuna.create_study(storage=storage, study_name=name, sampler=_sampler(sampler, seed, population),
                                directions=[d for _, d in objectives(tuner.exp)], load_if_exists=True)
    if old is None:
        study.set_user_attr("objectives", spec)
        study.set_user_attr("population", population)
    finished = finished_trials(study)
    if not finished:
        study.enqueue_trial(tuner.space.start(tuner.exp, strategy), user_attrs={"start": True})
    missing = max(0, trials - len(finished))
    if not missing:
        return study
    signs = [1.0 if d == "minimize" else -1.0 for _, d in objectives(tuner.exp)]
    fronts = {"feasible": 0}

    def tell(trial, rows: list[dict], seconds: float) -> None:
        values, details = metrics(tuner, group, rows)
        trial.set_user_attr("details", details)
        trial.set_user_attr("metrics", values)
        trial.set_user_attr("seconds", seconds)
        _set_constraint(trial, values["violation"])
        fronts["feasible"] += values["feasible"]
        told = [values[k] if math.isfinite(values[k]) else s * PENALTY for k, s in zip(spec, signs)]
        study.tell(trial, told)

    def status() -> str:
        return f"{fronts['feasible']} feasible this session"

    drive(study, tuner, group, missing, tell, status, progress, engine, scheduler, workers, batch, client, security)
    return study


def front_mask(points: np.ndarray) -> np.ndarray:
    """True for the rows of ``points`` (n, k; every column minimised) that no other row dominates."""
    points = np.asarray(points, dtype=float)
    keep = np.ones(len(points), dtype=bool)
    for i, p in enumerate(points):
        better_eq = np.all(points <= p, axis=1)
        strictly = np.any(points < p, axis=1)
        keep[i] = not np.any(better_eq & strictly)
    return keep


def trial_rows(study, tuner: Tuner, strategy: str) -> list[dict]:
    """One row (FRONT_COLUMNS) per finished trial of the strategy's study."""
    rows = []
    for t in study.trials:
        m = t.user_attrs.get("metrics")
        if m is None or not t.state.is_finished():
            continue
        weights = tuner.space.weights(t.params)
        single = len(weights) == 1
        w = {}
        for vtype, (q, r) in weights.items():
            ql, rl = tuner.space.labels[vtype]
            pre = "" if single else f"{vtype}."
            w.update({f"Q.{pre}{lab}": v for lab, v in zip(ql, q)})
            w.update({f"R.{pre}{lab}": v for lab, v in zip(rl, r)})
        summary = next(iter(t.user_attrs["details"]["strategies"].values()))
        leader = sum(summary["total"].values()) - sum(summary["followers"].values()) if summary["total"] else math.nan
        rows.append({"strategy": strategy, "trial": t.number, "shipped": bool(t.user_attrs.get("start", False)),
                     **{k: m[k] for k in ("feasible", "violation", "error")}, "leader_error": leader,
                     **{k: m[k] for k in ("effort_peak", "effort_rms", "noise_rms", "damping", "slowest_tau",
                                          "input_use", "settling_max")}, **w})
    return rows


def front_rows(rows: list[dict], objective_spec: list[tuple[str, str]]) -> list[dict]:
    """The feasible rows on their strategy's front, plus every shipped row, each with ``on_front``."""
    out = []
    for strategy in dict.fromkeys(r["strategy"] for r in rows):
        mine = [r for r in rows if r["strategy"] == strategy]
        ok = [r for r in mine if r["feasible"] and all(math.isfinite(r[k]) for k, _ in objective_spec)]
        pts = np.array([[r[k] if d == "minimize" else -r[k] for k, d in objective_spec] for r in ok]).reshape(
            len(ok), len(objective_spec))
        on = {id(r) for r, f in zip(ok, front_mask(pts)) if f}
        out += [{**r, "on_front": id(r) in on} for r in mine if id(r) in on or r["shipped"]]
    return out


def write_front(rows: list[dict], out: Path) -> tuple[Path, Path]:
    """DIR/front.parquet and DIR/front.csv (atomically), sorted by strategy and error."""
    import pyarrow as pa
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    rows = sorted(rows, key=lambda r: (r["strategy"], r["error"]))
    names = list(dict.fromkeys(k for r in rows for k in r))
    table = pa.Table.from_pylist([{k: r.get(k) for k in names} for r in rows])
    return (atomic(out / "front.parquet", lambda tmp: pq.write_table(table, tmp)),
            atomic(out / "front.csv", lambda tmp: pcsv.write_csv(table, tmp)))


def read_front(path: Path) -> list[dict]:
    """The rows of a front.parquet or front.csv."""
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    path = Path(path)
    table = pq.read_table(path) if path.suffix == ".parquet" else pcsv.read_csv(path)
    return table.to_pylist()


def best_point(rows: list[dict], strategy: str, min_damping: float | None = None, max_effort: float | None = None,
               effort: str = "effort_peak", max_leader: float | None = None) -> dict | None:
    """The strategy's feasible row of least error with damping >= ``min_damping``, ``effort`` <=
    ``max_effort`` and leader_error <= ``max_leader`` (each bound optional); None when no row qualifies."""
    fits = [r for r in rows if r["strategy"] == strategy and r["feasible"] and math.isfinite(r["error"])
            and (min_damping is None or r["damping"] >= min_damping)
            and (max_effort is None or r[effort] <= max_effort)
            and (max_leader is None or r["leader_error"] <= max_leader)]
    return min(fits, key=lambda r: r["error"]) if fits else None


def reduction(rows: list[dict], strategy: str, baseline: str = "serial", min_damping: float | None = None,
              max_effort: float | None = None, effort: str = "effort_peak", max_leader: float | None = None) -> float:
    """1 - best error of ``strategy`` / best error of ``baseline``, both within the same bounds
    (:func:`best_point`; 0.4 = 40 % less error); NaN when either has no such point."""
    a = best_point(rows, strategy, min_damping, max_effort, effort, max_leader)
    b = best_point(rows, baseline, min_damping, max_effort, effort, max_leader)
    return math.nan if a is None or b is None else 1.0 - a["error"] / b["error"]


def reduction_table(rows: list[dict], dampings: list[float], efforts: list[float], effort: str = "effort_peak",
                    baseline: str = "serial", max_leader: float | None = None) -> list[dict]:
    """Rows (kind 'damping' | 'effort', level, then per strategy: best error and reduction) for the levels,
    every point with leader_error <= ``max_leader`` when given."""
    strategies = [s for s in dict.fromkeys(r["strategy"] for r in rows)]
    out = []
    for kind, levels in (("damping", dampings), ("effort", efforts)):
        for level in levels:
            kw = {"min_damping": level} if kind == "damping" else {"max_effort": level, "effort": effort}
            kw["max_leader"] = max_leader
            line = {"kind": kind, "level": level}
            for s in strategies:
                p = best_point(rows, s, **kw)
                line[f"{s}.error"] = math.nan if p is None else p["error"]
                line[f"{s}.reduction"] = reduction(rows, s, baseline, **kw) if s != baseline else 0.0
            out.append(line)
    return out


def write_summary(out: Path, exp, tuner: Tuner, studies: dict, rows: list[dict], sampler: str, seed: int,
                  seconds: float, command: str) -> Path:
    """DIR/pareto.json: how the fronts were made, the columns with units, per strategy the shipped point."""
    u = units(exp)
    return write_json(out / "pareto.json", {
        "experiment": str(exp.path), "command": command, "error_objective": tuner.objective, "sampler": sampler,
        "seed": seed, "seconds_this_session": seconds, "constraints": vars(tuner.constraints),
        "objectives": objectives(exp),
        "columns": {k: [unit.format(**u), meaning] for k, (unit, meaning) in FRONT_COLUMNS.items()},
        "strategies": {s: {"trials": len(st.trials), "population": st.user_attrs.get("population"),
                           "feasible": sum(1 for t in st.trials if (t.user_attrs.get("metrics") or {}).get("feasible")),
                           "front": sum(1 for r in rows if r["strategy"] == s and r["on_front"]),
                           "shipped": next((r for r in rows if r["strategy"] == s and r["shipped"]), None)}
                       for s, st in studies.items()}})


def tune_fronts(tuner: Tuner, strategies: list[str], out: Path, trials: int, sampler: str = "nsga2", seed: int = 0,
                progress: bool = True, engine: str = "serial", scheduler: str | None = None,
                workers: int | None = None, batch: int = 1, command: str = "fleet tune --pareto (API)",
                security=None) -> list[dict]:
    """Run (or resume) every strategy's study into ``out``; write the front table, figure and pareto.json.
    Returns the front rows."""
    from .front_figure import front_figure

    storage = f"sqlite:///{(Path(out) / 'study.db').resolve()}"
    t0 = time.perf_counter()
    studies, rows = {}, []
    for s in strategies:
        studies[s] = run_pareto_study(tuner, s, trials, storage, sampler, seed, progress, engine, scheduler,
                                      workers, batch, security=security)
        rows += trial_rows(studies[s], tuner, s)
    front = front_rows(rows, objectives(tuner.exp))
    write_front(front, out)
    label = {"followers_l2": "followers' L2 error", "total_l2": "every vehicle's L2 error"}[tuner.objective]
    front_figure(front, units(tuner.exp), out / "front.png", tuner.exp.name, f"{label}, sum over outputs",
                 noise=has_noise(tuner.exp))
    write_summary(out, tuner.exp, tuner, studies, front, sampler, seed, time.perf_counter() - t0, command)
    return front
