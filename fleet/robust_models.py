"""``design.models``: design the experiment's strategies on a set of plant models (:mod:`designs.robust`).

Experiment syntax (every key optional; the nominal fleet — each vehicle's ``design_params`` — is
model 0 unless ``include_nominal: false``)::

    design:
      models:
        objective: average            # average | worst_case of trace(P_k X0) over the set
        sets:                          # explicit fleet models
          - {m_h: 1.60}                # a parameter name: that value for every vehicle
          - {heli2: heli2-identified.yaml, heli3: {m_h: 1.7}}   # per vehicle: a set/file or overrides
        spread: {m_h: 0.05}            # and/or random fleets: relative Gaussian sigma per parameter
        samples: 8                     #   number of random fleets (vehicle i of fleet k: seed [seed, k, i])
        seed: 1

Parameter files are read relative to the experiment file. Every strategy of ``design.strategies``
is then the multi-model counterpart of its single-model design (serial, decentralized from the
robust serial gain, centralized from the robust decentralized gain), so the costs stay ordered.
The gains still act on deviations from the *nominal* trims (the controller's ``x0``, ``u0``).
"""

from __future__ import annotations

import numpy as np

import designs
import vehicles
from designs.robust import robust_design
from vehicles import ModelError

from .config import ConfigError
from .experiment import Experiment, ExperimentError, load_param_set



def models_spec(exp: Experiment) -> dict | None:
    """``design.models`` as validated (:class:`fleet.config.experiment.ModelsSpec`), as a mapping; None if absent."""
    if exp.design is None or exp.design.models is None:
        return None
    return exp.design.models.model_dump(exclude_none=True)


def fleet_models(exp: Experiment) -> list[list[dict[str, float]]]:
    """Parameter rows of every fleet model of the set: list over models of list over vehicles."""
    spec = models_spec(exp)
    ids = [v.id for v in exp.vehicles]
    nominal = [dict(v.design_params) for v in exp.vehicles]
    out = [nominal] if spec.get("include_nominal", True) else []
    for k, entry in enumerate(spec.get("sets", [])):
        where = f"design.models.sets[{k}]"
        rows = [dict(r) for r in nominal]
        for key, value in entry.items():
            if key in ids:
                i = ids.index(key)
                rows[i] = _vehicle_params(exp, i, value, f"{where}.{key}")
            elif isinstance(value, (int, float)):
                for row in rows:
                    row[key] = float(value)
            else:
                raise ExperimentError(f"{exp.path}: {where}.{key}: neither a vehicle id ({', '.join(ids)}) nor a "
                                      "parameter name with a number")
        out.append(rows)
    if spec.get("spread"):
        samples, seed = int(spec.get("samples", 8)), int(spec.get("seed", 0))
        for k in range(samples):
            rows = []
            for i, v in enumerate(exp.vehicles):
                try:
                    rows.append(vehicles.spread_params(v.vtype, nominal[i], 1, spec["spread"],
                                                       np.random.SeedSequence([seed, k, i])).row(0))
                except ModelError as exc:
                    raise ExperimentError(f"{exp.path}: design.models.spread: {exc}") from None
            out.append(rows)
    if not out:
        raise ExperimentError(f"{exp.path}: design.models: the model set is empty (include_nominal: false and no "
                              "sets or spread)")
    return out


def _vehicle_params(exp: Experiment, i: int, value, where: str) -> dict[str, float]:
    v = exp.vehicles[i]
    try:
        if isinstance(value, str):
            candidate = exp.path.parent / value
            base = load_param_set(candidate if candidate.is_file() else value, v.vtype)
            return vehicles.instance_params(v.vtype, [base], where=[where]).row(0)
        if isinstance(value, dict):
            return vehicles.instance_params(v.vtype, [v.design_params], [value], [where]).row(0)
    except (ModelError, ConfigError) as exc:
        raise ExperimentError(f"{exp.path}: {where}: {exc}") from None
    raise ExperimentError(f"{exp.path}: {where}: a parameter set name / file or a mapping of parameters")


def model_systems(exp: Experiment, prep) -> list["designs.AugmentedSystem"]:
    """Augmented systems of every fleet model (same topology), in the experiment's time domain."""
    systems = []
    for k, rows in enumerate(fleet_models(exp)):
        models = []
        for i, (v, row) in enumerate(zip(exp.vehicles, rows)):
            try:
                params = v.vtype.make_params([row], [f"design.models[{k}].{v.id}"])
            except ModelError as exc:
                raise ExperimentError(f"{exp.path}: {exc}") from None
            models += v.vtype.linearise(params, [v.id])
        aug = designs.build_augmented(models, prep.topology)
        systems.append(aug if exp.sample_period is None else aug.discretise(exp.sample_period))
    return systems


def design_robust(exp: Experiment, prep, wanted: list[str], masks: dict) -> dict:
    """The multi-model counterparts of the wanted strategies (cached in ``prep.designs``)."""
    spec = models_spec(exp)
    systems = model_systems(exp, prep)
    objective = spec.get("objective", "average")
    defined = {s.name: s for s in exp.strategies}
    for name in ("serial", "decentralized", "centralized"):
        if name not in wanted or name in prep.designs:
            continue
        s = defined.get(name, exp.strategies[0])
        start = None
        if name == "decentralized" and "serial" in prep.designs:
            start = prep.designs["serial"].K
        if name == "centralized" and "decentralized" in prep.designs:
            start = prep.designs["decentralized"].K
        try:
            prep.designs[name] = robust_design(
                systems, name, s.Q, s.R, s.X0, objective=objective, start=start,
                mask=masks[s.mask](systems[0]) if name == "decentralized" else None)
        except designs.DesignError as exc:
            raise ExperimentError(f"{exp.path}: design.models ({name}): {exc}") from None
    return {name: prep.designs[name] for name in wanted}
