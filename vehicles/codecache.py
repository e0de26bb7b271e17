"""Generated Python modules on disk, so that numba's ``cache=True`` works for generated kernels.

numba caches a compiled function next to the source file it was defined in and cannot cache
functions that receive other compiled functions as arguments or that are built in closures.
Kernels that depend on the registered vehicle types (batch evaluation of one type, the
simulator's dispatch over all types) are therefore written out as source text, once, to

    $XDG_CACHE_HOME/helilab/kernels/<stem>_<sha256 of the text>.py   (default ~/.cache/helilab)

and imported from there. The text names the files it depends on with their hashes, so that
editing any of them gives a new file (and a fresh compile) instead of a stale numba cache; a
second process with the same text compiles nothing. Files are created atomically (written to
a temporary name, then hard-linked into place, never replaced), so that processes starting at
the same time do not disturb each other's cache. Writing a new version of a module removes the
versions of the same stem older than :data:`KEEP_DAYS` days, with their numba cache files (a
checkout that still needs one writes it again).
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType

#: environment variable overriding the directory of generated kernel modules
CACHE_ENV = "HELILAB_KERNEL_CACHE"
#: generated modules of the same stem older than this are removed when a new one is written
KEEP_DAYS = 14


def cache_dir() -> Path:
    """Directory of the generated modules (created if missing)."""
    if os.environ.get(CACHE_ENV):
        path = Path(os.environ[CACHE_ENV])
    else:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        path = Path(base) / "helilab" / "kernels"
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:  # read-only home: a per-user directory under the system's temporary directory
        path = Path(tempfile.gettempdir()) / f"helilab-kernels-{os.getuid() if hasattr(os, 'getuid') else 'user'}"
        path.mkdir(parents=True, exist_ok=True)
    return path


def file_digest(path: str | os.PathLike) -> str:
    """sha256 of a file's bytes (hex, first 16 digits): the dependency stamps of generated text."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def _prune(directory: Path, stem: str, keep: Path) -> None:
    """Remove ``<stem>_<hash>.py`` files older than KEEP_DAYS and their numba caches."""
    cutoff = time.time() - KEEP_DAYS * 86400
    for old in directory.glob(f"{stem}_*.py"):
        try:
            if old != keep and old.stat().st_mtime < cutoff:
                old.unlink()
                for cached in (directory / "__pycache__").glob(f"{old.stem}.*"):
                    cached.unlink()
        except OSError:  # another process pruned it first
            pass


def load_generated(stem: str, source: str) -> ModuleType:
    """Import ``source`` as the module ``<stem>_<hash>`` from the cache directory (writing it once)."""
    name = f"{stem}_{hashlib.sha256(source.encode()).hexdigest()[:16]}"
    if name in sys.modules:
        return sys.modules[name]
    directory = cache_dir()
    path = directory / f"{name}.py"
    if not path.is_file():
        fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=directory)
        try:
            with os.fdopen(fd, "w") as fh:
                fh.write(source)
            try:
                os.link(tmp, path)  # atomic, and never replaces a file another process may be compiling
            except FileExistsError:
                pass
            else:
                _prune(directory, stem, keep=path)
        finally:
            os.unlink(tmp)
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise
    return module
