"""Parameter sets: shipped YAML files, a type's inline sets, user files, per-instance overrides and
random spreads."""

from __future__ import annotations

from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import yaml

from .base import ModelError, ParamArray, VehicleType

DATA = resources.files("vehicles") / "data"


def shipped_param_sets(vehicle: str | None = None) -> list[str]:
    """Names of the parameter sets shipped with helilab (optionally for one vehicle type, then
    including the type's inline ``param_sets``)."""
    names = sorted(p.name[:-5] for p in DATA.iterdir() if p.name.endswith(".yaml"))
    if vehicle is None:
        return names
    from .registry import get_type

    return sorted({n for n in names if n.startswith(vehicle + "-")} | set(get_type(vehicle).param_sets))


def load_param_set(name_or_path: str | Path, vtype: VehicleType,
                   read: Callable[[Path], Any] | None = None) -> dict[str, float]:
    """Read a parameter set: a name of the type's inline ``param_sets``, a shipped name
    (``tandem3dof-liu2006``) or a YAML file path.

    The file holds ``vehicle: TYPE`` and ``params: {name: value}``; the vehicle must match.
    ``read(path) -> document`` parses a user's file (default: ``yaml.safe_load`` of its text);
    helilab's commands pass their bounded reader (:func:`fleet.config.read_yaml`: size, alias
    expansion and nesting limits) and let its typed error through.
    """
    text_name = str(name_or_path)
    if text_name in vtype.param_sets:
        return dict(vtype.param_sets[text_name])
    candidate = DATA / f"{text_name}.yaml"
    if candidate.is_file():
        source, doc = f"shipped parameter set {text_name!r}", _parse(candidate.read_text())
    else:
        path = Path(name_or_path)
        if not path.is_file():
            raise ModelError(f"parameter set {text_name!r}: no such file and no shipped set of that name; "
                             f"shipped for {vtype.name}: {', '.join(shipped_param_sets(vtype.name))}")
        source = str(path)
        try:
            doc = read(path) if read is not None else _parse(path.read_text())
        except yaml.YAMLError as exc:
            raise ModelError(f"{source}: not valid YAML: {exc}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("params"), dict):
        raise ModelError(f"{source}: expected a mapping with a 'params' mapping")
    if doc.get("vehicle", vtype.name) != vtype.name:
        raise ModelError(f"{source}: parameter set is for {doc['vehicle']!r}, not {vtype.name!r}")
    return dict(doc["params"])


@lru_cache(maxsize=64)
def _parse(text: str):
    """The parsed YAML of a parameter-set file's text (cached: sweeps resolve the same sets for every
    scenario; callers copy what they return and never change it)."""
    return yaml.safe_load(text)


def instance_params(
    vtype: VehicleType,
    bases: Sequence[Mapping[str, float]],
    overrides: Sequence[Mapping[str, float]] | None = None,
    where: Sequence[str] | None = None,
) -> ParamArray:
    """Validated parameters of N instances: base set i updated with override i.

    Parameters
    ----------
    vtype : VehicleType
        The instances' type.
    bases : sequence of mapping
        One full parameter set per instance (name -> value, SI units), e.g. from
        :func:`load_param_set`.
    overrides : sequence of mapping, optional
        Per-instance changes (name -> value), one mapping per instance.
    where : sequence of str, optional
        How error messages name each instance (e.g. ``fleet[2].params``).

    Returns
    -------
    ParamArray
        The N instances' parameters in the type's parameter order.

    Raises
    ------
    ModelError
        Unknown, missing, non-finite or physically impossible values, naming the instance.

    Examples
    --------
    >>> import vehicles
    >>> vt = vehicles.get_type("tandem3dof")
    >>> book = vehicles.load_param_set("tandem3dof-liu2006", vt)
    >>> params = vehicles.instance_params(vt, [book, book], [{}, {"m_h": 1.6}])
    >>> params["m_h"].tolist()
    [1.44, 1.6]
    """
    overrides = overrides or [{}] * len(bases)
    if len(overrides) != len(bases):
        raise ModelError(f"{len(overrides)} override mappings for {len(bases)} instances")
    where = list(where) if where is not None else [f"{vtype.name}[{i}].params" for i in range(len(bases))]
    rows = []
    for i, (base, extra) in enumerate(zip(bases, overrides)):
        unknown = sorted(set(extra) - set(vtype.param_names))
        if unknown:
            raise ModelError(f"{where[i]}.{unknown[0]}: unknown parameter of {vtype.name}; "
                             f"known: {', '.join(vtype.param_names)}")
        rows.append({**base, **extra})
    return vtype.make_params(rows, where)


def spread_params(
    vtype: VehicleType,
    base: Mapping[str, float],
    n: int,
    relative_sigma: Mapping[str, float],
    seed: int,
) -> ParamArray:
    """N instances whose listed parameters get independent Gaussian relative spreads.

    ``value_i = base * (1 + sigma * xi_i)``, xi ~ N(0, 1) from ``numpy.random.default_rng(seed)``.
    Draws that make an instance impossible are refused, naming the instance.
    """
    rng = np.random.default_rng(seed)
    names = vtype.param_names
    for key in relative_sigma:
        if key not in names:
            raise ModelError(f"spread.{key}: unknown parameter of {vtype.name}")
    values = np.tile([float(base[k]) for k in names], (n, 1))
    for k, name in enumerate(names):
        sigma = relative_sigma.get(name, 0.0)
        if sigma:
            values[:, k] *= 1.0 + sigma * rng.standard_normal(n)
    return vtype.make_params([dict(zip(names, row)) for row in values],
                             [f"{vtype.name}[{i}].params" for i in range(n)])


def default_params(vtype: VehicleType, n: int = 1) -> ParamArray:
    """N instances with the type's default parameter set (``VehicleType.default_param_set``).

    Parameters
    ----------
    vtype : VehicleType
        The instances' type.
    n : int, optional
        Number of instances (default 1).

    Returns
    -------
    ParamArray
        N identical rows of the default set, SI units.

    Examples
    --------
    >>> import vehicles
    >>> len(vehicles.default_params(vehicles.get_type("vstand_yaw"), 3))
    3
    """
    base = load_param_set(vtype.default_param_set, vtype)
    return instance_params(vtype, [base] * n)
