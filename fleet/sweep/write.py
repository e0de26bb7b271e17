"""Sweep output files, each written to a temporary name and renamed (:func:`fleet.output.atomic`)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import yaml

from ..output import atomic as _atomic
from ..output import write_json  # noqa: F401  (strict JSON, atomic: the sweep's summary files)


def atomic(path: Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` for a temporary file next to ``path``, then rename it to ``path``."""
    with _atomic(Path(path)) as tmp:
        write(tmp)
    return Path(path)


def write_text(path: Path, text: str) -> Path:
    return atomic(path, lambda tmp: tmp.write_text(text))


class _NoAliases(yaml.SafeDumper):
    """Repeated lists (shared weights) written out in full, not as YAML anchors."""

    def ignore_aliases(self, data) -> bool:
        return True


def write_yaml(path: Path, doc: dict) -> Path:
    return write_text(path, yaml.dump(doc, Dumper=_NoAliases, sort_keys=False))
