"""helilab's typed configuration: one pydantic model per file kind, every default in one place.

* :class:`~fleet.config.experiment.ExperimentFile` — experiment files;
* :class:`~fleet.config.rig.RigConfigFile` with :class:`~fleet.config.rig.SafetyOverrides` and
  :class:`~fleet.config.rig.QuanserSpec` — rig configurations (``--rig-config``);
* lab security files — :mod:`fleet.bus.security`.

:func:`load` reads a file with the bounds of :mod:`fleet.config.yamlfile` and validates it;
errors are :class:`ConfigError` naming the file and the YAML path (:mod:`fleet.config.errors`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, TypeVar

from pydantic import BaseModel, ValidationError

from .errors import ConfigError, describe, yaml_path
from .yamlfile import parse_yaml, read_yaml

M = TypeVar("M", bound=BaseModel)


def validate(model: type[M], doc: Any, source: str) -> M:
    """``model`` validated from a parsed document; :class:`ConfigError` otherwise."""
    if doc is None:
        raise ConfigError(f"{source}: the file is empty")
    if not isinstance(doc, dict):
        raise ConfigError(f"{source}: expected a mapping of sections at the top level, got {type(doc).__name__}")
    try:
        return model.model_validate(doc)
    except ValidationError as exc:
        raise describe(exc, doc, source, model) from None


def load(model: type[M], path: str | Path, what: str) -> tuple[M, Any]:
    """(validated model, parsed document) of a file; ``what`` names the file kind in errors."""
    doc = read_yaml(path, what)
    return validate(model, doc, str(path)), doc


__all__ = ["ConfigError", "describe", "load", "parse_yaml", "read_yaml", "validate", "yaml_path"]
