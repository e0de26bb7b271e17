"""Scenarios of a sweep: the experiment document with the swept values written into it.

A scenario is a list of assignments (YAML path in the experiment document -> value) applied to
the experiment's self-contained base document (:func:`base_document`). Grid sweeps take the
cartesian product of every parameter's values (first parameter slowest); random sweeps draw
``samples`` scenarios with ``numpy.random.default_rng(seed)``, parameters in file order, so the
same file gives the same scenarios on every machine.
"""

from __future__ import annotations

import copy
import itertools
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..config import yaml_path
from ..config.experiment import STRATEGY_NAMES
from ..experiment import Experiment, ExperimentError, resolve_experiment
from ..output import resolved_document
from .spec import (
    FLEET_WIDE_PLANT_KEYS,
    FRICTION_KEYS,
    PLANT_KEYS,
    Parameter,
    SweepError,
    SweepSpec,
)

INTEGER_KEYS = ("seed", "encoder_counts")
#: values written into the experiment over all scenarios (scenarios x document paths of the swept parameters)
MAX_ASSIGNMENTS = 2_000_000


@dataclass
class Scenario:
    """One point of the sweep: ``inputs`` as drawn (factors when relative), ``assignments`` as written."""

    id: str
    inputs: dict[str, float]
    assignments: list[tuple[tuple, Any]]


def base_document(exp: Experiment) -> dict:
    """The experiment as a self-contained document (parameter sets inlined) in which every vehicle's
    design model is pinned (``design_params``), so sweeping ``params.*`` changes the truth plant
    only, and ``design.strategies`` is a mapping."""
    doc = resolved_document(exp)
    doc.pop("provenance", None)
    doc["fleet"] = [{**item, "design_params": dict(v.design_params)} for item, v in zip(doc["fleet"], exp.vehicles)]
    if "design" in doc:
        chosen = doc["design"].get("strategies", STRATEGY_NAMES)
        doc["design"]["strategies"] = {n: None for n in chosen} if isinstance(chosen, (list, tuple)) else dict(chosen)
    return doc


def apply(doc: dict, assignments: list[tuple[tuple, Any]]) -> dict:
    """A deep copy of ``doc`` with every assignment written (missing mappings are created)."""
    out = copy.deepcopy(doc)
    for path, value in assignments:
        node = out
        for key, nxt in zip(path[:-1], path[1:]):
            if isinstance(node, dict) and node.get(key) is None:
                node[key] = [] if isinstance(nxt, int) else {}
            node = node[key]
        node[path[-1]] = value
    return out


def parse_path(text: str) -> tuple:
    """'reference.elevation[0].step.magnitude' -> ('reference', 'elevation', 0, 'step', 'magnitude')."""
    parts: list = []
    for token in text.split("."):
        m = re.fullmatch(r"([^\[\]]+)((?:\[\d+\])*)", token)
        if not m:
            raise ValueError(f"not a YAML path: {text!r}")
        parts.append(m.group(1))
        parts += [int(i) for i in re.findall(r"\[(\d+)\]", m.group(2))]
    return tuple(parts)


def _lookup(doc: Any, path: tuple) -> Any:
    for key in path:
        doc = doc[key]
    return doc


def targets(spec: SweepSpec, exp: Experiment, base: dict, where: Path) -> dict[str, list[tuple]]:
    """The document paths every parameter writes, checked against the experiment."""
    ids = [v.id for v in exp.vehicles]
    out = {}
    for name, par in spec.parameters.items():
        here = f"{where}: parameters.{name}"
        head, _, rest = par.target.partition(".")
        for vid in par.vehicles or []:
            if vid not in ids:
                raise SweepError(f"{here}.vehicles: no vehicle {vid!r} in {exp.path} (vehicles: {', '.join(ids)})")
        chosen = [ids.index(v) for v in par.vehicles] if par.vehicles else list(range(exp.N))
        if head in ("params", "design_params"):
            for i in chosen:
                known = exp.vehicles[i].vtype.param_names
                if rest not in known:
                    raise SweepError(f"{here}.target: unknown parameter {rest!r} of {exp.vehicles[i].vtype.name} "
                                     f"(vehicle {ids[i]}); known: {', '.join(known)}")
            out[name] = [("fleet", i, head, rest) for i in chosen]
        elif head == "plant":
            out[name] = _plant_paths(rest, par, chosen, exp, here)
        else:
            if par.vehicles:
                raise SweepError(f"{here}.vehicles: only params.*, design_params.* and plant.* targets name vehicles")
            try:
                path = parse_path(par.target)
                value = _lookup(base, path)
            except (ValueError, KeyError, IndexError, TypeError):
                raise SweepError(f"{here}.target: unknown parameter {par.target!r}: not in the experiment document "
                                 f"(use params.NAME, design_params.NAME, plant.KEY or a YAML path such as "
                                 f"reference.elevation[0].step.magnitude)") from None
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise SweepError(f"{here}.target: {par.target} is not a number in the experiment ({value!r})")
            out[name] = [path]
        if par.relative:
            for path in out[name]:
                nominal = _nominal(base, path)
                if nominal is None:
                    raise SweepError(f"{here}.relative: {yaml_path(path)} has no value in the experiment to scale")
    return out


def _plant_paths(key: str, par: Parameter, chosen: list[int], exp: Experiment, here: str) -> list[tuple]:
    sub, _, leaf = key.partition(".")
    if sub in FLEET_WIDE_PLANT_KEYS and not leaf:
        if par.vehicles:
            raise SweepError(f"{here}.vehicles: plant.{sub} is fleet-wide (the simulator has one "
                             f"{'transport delay' if sub == 'delay' else 'noise seed'} per run)")
        return [("plant", sub)]
    if sub in PLANT_KEYS and not leaf:
        return [("fleet", i, "plant", sub) for i in chosen]
    if sub == "friction" and leaf in FRICTION_KEYS:
        return [("fleet", i, "plant", "friction", leaf) for i in chosen]
    if sub == "noise" and leaf:
        for i in chosen:
            states = [s.name for s in exp.vehicles[i].vtype.states]
            if leaf not in states:
                raise SweepError(f"{here}.target: {exp.vehicles[i].vtype.name} (vehicle {exp.vehicles[i].id}) has no "
                                 f"state {leaf!r}; known: {', '.join(states)}")
        return [("fleet", i, "plant", "noise", leaf) for i in chosen]
    raise SweepError(f"{here}.target: unknown parameter 'plant.{key}'; known: "
                     + ", ".join([f"plant.{k}" for k in PLANT_KEYS] + [f"plant.friction.{k}" for k in FRICTION_KEYS]
                                 + ["plant.noise.STATE"]))


def _nominal(base: dict, path: tuple) -> float | None:
    """The experiment's own value at ``path`` (vehicle plant options fall back to the fleet-wide ones)."""
    try:
        value = _lookup(base, path)
    except (KeyError, IndexError, TypeError):
        value = None
    if value is None and path[0] == "fleet" and path[2] == "plant":
        try:
            value = _lookup(base.get("plant", {}), path[3:])
        except (KeyError, IndexError, TypeError):
            value = None
    return None if value is None or isinstance(value, bool) else float(value)


def draw(spec: SweepSpec) -> list[dict[str, float]]:
    """The swept values of every scenario, {parameter name: value}."""
    names = list(spec.parameters)
    if spec.mode == "grid":
        return [dict(zip(names, combo)) for combo in itertools.product(*(spec.parameters[n].grid() for n in names))]
    rng = np.random.default_rng(spec.seed)
    columns = {}
    for name in names:
        par, n = spec.parameters[name], spec.samples
        if par.values is not None:
            columns[name] = rng.choice(np.asarray(par.values, dtype=float), size=n)
        elif par.distribution == "uniform":
            columns[name] = rng.uniform(par.low, par.high, size=n)
        elif par.distribution == "log_uniform":
            columns[name] = np.exp(rng.uniform(np.log(par.low), np.log(par.high), size=n))
        else:
            columns[name] = rng.normal(par.mean, par.std, size=n)
    return [{name: float(columns[name][k]) for name in names} for k in range(spec.samples)]


def build_scenarios(spec: SweepSpec, exp: Experiment, base: dict, where: Path) -> list[Scenario]:
    """Every scenario of the sweep, each checked to be a valid experiment (physical checks included)."""
    paths = targets(spec, exp, base, where)
    per_scenario = sum(len(paths[name]) for name in spec.parameters)
    if spec.scenarios * per_scenario > MAX_ASSIGNMENTS:
        raise SweepError(f"{where}: parameters: {spec.scenarios:,} scenarios writing {per_scenario} values each into "
                         f"{exp.path} are {spec.scenarios * per_scenario:,} values (about "
                         f"{spec.scenarios * per_scenario * 200 / 1024**3:.2g} GiB); the limit is {MAX_ASSIGNMENTS:,}: "
                         "fewer scenarios, parameters or vehicles per parameter")
    out = []
    for k, values in enumerate(draw(spec)):
        assignments = []
        for name, value in values.items():
            for path in paths[name]:
                v = value * _nominal(base, path) if spec.parameters[name].relative else value
                assignments.append((path, int(round(v)) if path[-1] in INTEGER_KEYS else v))
        scenario = Scenario(f"s{k:05d}", values, assignments)
        try:
            resolve_experiment(apply(base, assignments), exp.path)
        except (ExperimentError, ValueError) as exc:
            name = _culprit(str(exc), paths, spec)
            shown = ", ".join(f"{n} = {v:.6g}" for n, v in values.items())
            raise SweepError(f"{where}: parameters.{name}: scenario {scenario.id} ({shown}) is not a valid experiment: "
                             f"{str(exc).removeprefix(f'{exp.path}: ')}") from None
        out.append(scenario)
    return out


def _culprit(message: str, paths: dict[str, list[tuple]], spec: SweepSpec) -> str:
    """The parameter whose paths the experiment's error names (the first parameter otherwise)."""
    for name, plist in paths.items():
        for path in plist:
            prefix = yaml_path(path[:3]) if path[0] == "fleet" else yaml_path(path)
            if prefix in message:
                return name
    return next(iter(spec.parameters))
