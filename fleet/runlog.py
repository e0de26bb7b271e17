"""What a run recorded: the one log type of every backend (simulator, bus recorder, report), and
the bounded reader of its file, ``log.npz`` (:func:`read_log_arrays`)."""

from __future__ import annotations

import json
import math
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .config.errors import ConfigError


@dataclass
class RunLog:
    """What a run recorded, one row per logged control tick (SI units, see log.npz schema)."""

    t: np.ndarray         # (T,) s
    r: np.ndarray         # (T, p) reference, deviation from trim
    z: np.ndarray         # (T, N, p) true performance outputs, deviation from trim
    c: np.ndarray         # (T, N, p) commands each vehicle tracked (from measured outputs)
    x: np.ndarray         # (T, N, nmax) true states (absolute; NaN-padded for mixed fleets)
    u: np.ndarray         # (T, N, mmax) applied (saturated) inputs (absolute)
    xi: np.ndarray        # (T, N, p) integral states
    status: str = "completed"
    message: str = ""
    meta: dict = field(default_factory=dict)
    ascent: "AscentLog | None" = None  # the take-off from rest before tick 0 (in-process simulation)

    @property
    def completed(self) -> bool:
        return self.status == "completed"


@dataclass
class AscentLog:
    """The take-off from rest before the experiment's tick 0 (:class:`fleet.ramp.Ascent`), one row per
    control period, each vehicle's rows ending at the period before tick 0 (t < 0; NaN before the
    take-off of a vehicle whose ascent was shorter, and for a vehicle that started at trim)."""

    t: np.ndarray        # (A,) s, negative: time before the experiment's clock started
    z: np.ndarray        # (A, N, p) true performance outputs, deviation from trim
    x: np.ndarray        # (A, N, nmax) true states (absolute)
    u: np.ndarray        # (A, N, mmax) inputs the regulator commanded (absolute)
    seconds: np.ndarray  # (N,) each vehicle's ascent, s (0: it started at trim)


# ------------------------------------------------------------------ reading log.npz, bounded
#: bytes of log.npz's arrays once decompressed: the most a run may allocate for its log
#: (:data:`fleet.experiment.MAX_RUN_BYTES`), so whatever a run writes can be read back
MAX_LOG_BYTES = 1024**3
#: the arrays of log.npz, in file order (shapes: t (T,), r (T, p), z c xi (T, N, p), x (T, N, nmax), u (T, N, mmax))
LOG_ARRAYS = ("t", "r", "z", "c", "x", "u", "xi")
#: the take-off's arrays of log.npz, present only for runs from rest (all or none; fleet.output's docstring)
ASCENT_ARRAYS = ("ascent_t", "ascent_z", "ascent_x", "ascent_u", "ascent_s")
#: bytes of the JSON meta (names, units, status, message, safety events)
MAX_META_BYTES = 64 * 1024**2
#: s, latest logged time (the log times of an export must fit 64-bit nanoseconds)
MAX_TIME = 1e9
_DIMS = {"t": 1, "r": 2, "z": 3, "c": 3, "x": 3, "u": 3, "xi": 3,
         "ascent_t": 1, "ascent_z": 3, "ascent_x": 3, "ascent_u": 3, "ascent_s": 1}


class LogFileError(ConfigError):
    """A log.npz that cannot be read (damaged, crafted, too large); the message names the file."""


def read_log_arrays(path: str | Path, ascent: bool = False) -> tuple[dict[str, np.ndarray], dict]:
    """(arrays by name as float64, meta mapping) of ``path`` (a log.npz written by
    :func:`fleet.output.write_log`), checked before anything is decompressed; with ``ascent``, the
    take-off's :data:`ASCENT_ARRAYS` too when the log has them (all five or none).

    Every member's ``.npy`` header is read first: numeric dtypes only (object arrays and pickles
    are refused, ``allow_pickle=False``), and the declared shape x itemsize of all members together
    at most :data:`MAX_LOG_BYTES` (the zip directory's uncompressed sizes likewise, and for a
    ``zstd`` log the content sizes its frames declare), so a zip bomb is refused from its headers.
    Then the log must be one :func:`fleet.output.write_log` can write (:func:`check_log`). Reads
    every codec :func:`fleet.output.write_log` writes (stored, deflated, Zstandard members).
    """
    import struct
    import zipfile
    import zlib

    import zstandard

    path, names = Path(path), LOG_ARRAYS
    try:
        with zipfile.ZipFile(path) as archive:
            members = {info.filename.removesuffix(ZSTD_SUFFIX).removesuffix(".npy"): info
                       for info in archive.infolist()}
            took_off = [name for name in ASCENT_ARRAYS if name in members]
            if ascent and took_off:
                if len(took_off) != len(ASCENT_ARRAYS):
                    raise LogFileError(f"{path}: the take-off's arrays are incomplete ({', '.join(took_off)})")
                names = LOG_ARRAYS + ASCENT_ARRAYS
            missing = [name for name in (*names, "meta") if name not in members]
            if missing:
                raise LogFileError(f"{path}: missing arrays {', '.join(missing)}")
            total = sum(_size(archive, members[name], path) for name in (*names, "meta"))
            if total > MAX_LOG_BYTES + MAX_META_BYTES:
                raise LogFileError(f"{path}: its arrays would take {total / 1024**2:,.0f} MiB decompressed; the "
                                   f"limit is {MAX_LOG_BYTES / 1024**2:,.0f} MiB (the largest log a run writes)")
            headers = {name: _header(archive, members[name], path) for name in (*names, "meta")}
            declared = sum(_nbytes(shape, dtype) for name, (shape, dtype) in headers.items() if name != "meta")
            if declared > MAX_LOG_BYTES:
                raise LogFileError(f"{path}: its arrays declare {declared / 1024**2:,.0f} MiB; the limit is "
                                   f"{MAX_LOG_BYTES / 1024**2:,.0f} MiB (the largest log a run writes)")
            if _nbytes(*headers["meta"]) > MAX_META_BYTES or headers["meta"][1].kind != "U" or headers["meta"][0]:
                raise LogFileError(f"{path}: meta is not one JSON text of at most {MAX_META_BYTES // 1024**2} MiB")
            arrays = {}
            for name in names:
                shape, dtype = headers[name]
                if dtype.kind not in "fiu" or len(shape) != _DIMS[name]:
                    raise LogFileError(f"{path}: {name} is not a {_DIMS[name]}-dimensional array of numbers "
                                       f"(shape {shape}, dtype {dtype})")
                arrays[name] = _read(archive, members[name]).astype(np.float64, copy=False)
            meta = json.loads(str(_read(archive, members["meta"])))
    except LogFileError:
        raise
    except (OSError, EOFError, zipfile.BadZipFile, zipfile.LargeZipFile, zlib.error, struct.error,
            NotImplementedError, zstandard.ZstdError) as exc:
        raise LogFileError(f"{path}: damaged, cannot be read ({type(exc).__name__}: {exc})") from None
    except (ValueError, RecursionError, OverflowError, UnicodeError) as exc:  # numpy's format checks, JSON
        raise LogFileError(f"{path}: damaged, cannot be read ({type(exc).__name__}: {exc})") from None
    check_log(arrays, meta, path)
    if "ascent_t" in arrays:
        _check_ascent(arrays, path)
    return arrays, meta


def _check_ascent(arrays: dict[str, np.ndarray], path: Path) -> None:
    """Refuse a take-off whose arrays disagree with each other and with the run's (vehicles, widths)."""
    t, N = arrays["ascent_t"], arrays["z"].shape[1]
    rows = t.shape[0]
    for name, like in (("ascent_z", "z"), ("ascent_x", "x"), ("ascent_u", "u")):
        if arrays[name].shape != (rows, *arrays[like].shape[1:]):
            raise LogFileError(f"{path}: {name} has shape {arrays[name].shape}, expected {(rows, *arrays[like].shape[1:])}")
    if arrays["ascent_s"].shape != (N,) or not np.all(np.isfinite(arrays["ascent_s"])) or np.any(arrays["ascent_s"] < 0):
        raise LogFileError(f"{path}: ascent_s: expected {N} take-off durations of at least 0 s")
    if rows and not (np.all(np.isfinite(t)) and np.all(t < 0) and np.all(np.diff(t) > 0) and t[0] > -MAX_TIME):
        raise LogFileError(f"{path}: ascent_t: expected increasing negative times")


_TEXT_LISTS = ("states", "state_units", "inputs", "input_units")


def check_log(arrays: dict[str, np.ndarray], meta: Any, path: Path) -> None:
    """Refuse, naming the file, a log whose meta and arrays disagree with the layout of log.npz
    (module docstring of :mod:`fleet.output`): every reader indexes the arrays by the meta's names."""
    import vehicles

    def fail(text: str):
        raise LogFileError(f"{path}: {text}")

    def texts(value: Any, what: str, n: int | None = None) -> list[str]:
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value) or \
                (n is not None and len(value) != n):
            fail(f"meta.{what}: expected a list of {n if n is not None else 'some'} texts")
        return value

    if not isinstance(meta, dict):
        fail(f"meta is not a mapping (got {type(meta).__name__})")
    for key in ("experiment", "strategy", "status", "message"):
        if key in meta and not isinstance(meta[key], str):
            fail(f"meta.{key}: expected text, got {type(meta[key]).__name__}")
    for key in ("vehicles", "types", "outputs", *_TEXT_LISTS):
        if key not in meta:
            fail(f"meta has no {key!r}")
    ids = texts(meta["vehicles"], "vehicles")
    N = len(ids)
    if not N or len(set(ids)) != N:
        fail("meta.vehicles: expected distinct vehicle ids")
    types = texts(meta["types"], "types", N)
    outputs = texts(meta["outputs"], "outputs")
    for key in _TEXT_LISTS:
        if not isinstance(meta[key], list) or len(meta[key]) != N:
            fail(f"meta.{key}: expected one list per vehicle ({N})")
        for i, row in enumerate(meta[key]):
            texts(row, f"{key}[{i}]")
    t = arrays["t"]
    if t.size and not (np.all(np.isfinite(t)) and 0 <= t[0] and t[-1] < MAX_TIME and np.all(np.diff(t) >= 0)):
        fail(f"t: expected non-decreasing times from 0 to less than {MAX_TIME:g} s")
    if arrays["r"].shape[1] != len(outputs):
        fail(f"r has {arrays['r'].shape[1]} columns for {len(outputs)} outputs")
    widths = {name: arrays[name].shape[2] for name in ("z", "c", "x", "u", "xi")}
    for name in widths:
        if arrays[name].shape[1] != N:
            fail(f"{name} has {arrays[name].shape[1]} vehicles, meta {N}")
    for i, vtype_name in enumerate(types):
        try:
            vtype = vehicles.get_type(vtype_name)
        except vehicles.ModelError:
            fail(f"meta.types[{i}]: unknown vehicle type {vtype_name!r}")
        for name, labels in (("x", meta["states"][i]), ("u", meta["inputs"][i])):
            if len(labels) > widths[name]:
                fail(f"{name} has {widths[name]} columns, vehicle {ids[i]} names {len(labels)}")
        if len(meta["state_units"][i]) != len(meta["states"][i]) or len(meta["input_units"][i]) != len(meta["inputs"][i]):
            fail(f"meta: vehicle {ids[i]} has not one unit per state and input")
        for name in ("z", "c", "xi"):
            if widths[name] < vtype.p:
                fail(f"{name} has {widths[name]} columns, {vtype.name} has {vtype.p} outputs")
    if vehicles.get_type(types[0]).p < len(outputs):
        fail(f"meta.outputs names {len(outputs)} outputs, {types[0]} has {vehicles.get_type(types[0]).p}")


#: name ending of a Zstandard-compressed member (``outputs.log_compression: zstd``, :mod:`fleet.output`)
ZSTD_SUFFIX = ".zst"


@contextmanager
def _open(archive, info):
    """A member's .npy bytes, read as a stream (a Zstandard member decompressed, one frame only)."""
    import zstandard

    with archive.open(info) as raw:
        if not info.filename.endswith(ZSTD_SUFFIX):
            yield raw
            return
        with zstandard.ZstdDecompressor().stream_reader(raw, read_across_frames=False) as f:
            yield f


def _size(archive, info, path: Path) -> int:
    """Bytes of a member once decompressed: the zip directory's size, for a Zstandard member the content
    size its frame header declares (refused when the frame does not declare it)."""
    import zstandard

    if not info.filename.endswith(ZSTD_SUFFIX):
        return info.file_size
    with archive.open(info) as raw:
        size = zstandard.frame_content_size(raw.read(18))  # the longest frame header
    if size < 0:
        raise LogFileError(f"{path}: {info.filename} does not declare its size; not a log of fleet run")
    return size


def _header(archive, info, path: Path) -> tuple[tuple[int, ...], np.dtype]:
    """(shape, dtype) of one .npy member, from its header alone (object dtypes refused)."""
    from numpy.lib import format as npy

    with _open(archive, info) as f:
        version = npy.read_magic(f)
        if version == (1, 0):
            shape, _, dtype = npy.read_array_header_1_0(f)
        elif version in ((2, 0), (3, 0)):
            shape, _, dtype = npy.read_array_header_2_0(f)
        else:
            raise ValueError(f"unknown .npy format version {version}")
    if dtype.hasobject:
        raise LogFileError(f"{path}: {info.filename} holds Python objects (a pickle); log.npz holds numbers and text only")
    return shape, dtype


def _nbytes(shape: tuple[int, ...], dtype: np.dtype) -> int:
    return math.prod(shape) * dtype.itemsize


def _read(archive, info) -> np.ndarray:
    from numpy.lib import format as npy

    with _open(archive, info) as f:
        return npy.read_array(f, allow_pickle=False)
