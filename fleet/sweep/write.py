"""Atomic output files: written to a temporary name in the same directory, then renamed."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

import yaml


def atomic(path: Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` for a temporary file next to ``path``, then rename it to ``path``."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def write_text(path: Path, text: str) -> Path:
    return atomic(path, lambda tmp: tmp.write_text(text))


def write_json(path: Path, data: dict) -> Path:
    from ..output import _jsonable

    return write_text(path, json.dumps(data, indent=2, default=_jsonable, allow_nan=True) + "\n")


class _NoAliases(yaml.SafeDumper):
    """Repeated lists (shared weights) written out in full, not as YAML anchors."""

    def ignore_aliases(self, data) -> bool:
        return True


def write_yaml(path: Path, doc: dict) -> Path:
    return write_text(path, yaml.dump(doc, Dumper=_NoAliases, sort_keys=False))
