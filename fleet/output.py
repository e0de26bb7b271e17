"""Writing run outputs: report.json, log.npz, experiment.yaml (resolved, with provenance).

log.npz schema (SI units, radians; T logged ticks, N vehicles, p outputs):

=========  ===============  =====================================================================
array      shape            meaning
=========  ===============  =====================================================================
t          (T,)             time, s
r          (T, p)           reference, deviation from trim
z          (T, N, p)        true performance outputs, deviation from trim
c          (T, N, p)        command each vehicle tracked (built from measured outputs)
x          (T, N, nmax)     true states, absolute (NaN padding for vehicles with fewer states)
u          (T, N, mmax)     applied (saturated) inputs, absolute
xi         (T, N, p)        controller integral states (before the tick's update)
meta       ()               JSON text: labels, units, vehicle ids, status, message, strategy
=========  ===============  =====================================================================

The file is a zip of one ``.npy`` member per array, as :func:`numpy.savez` writes it; the experiment
file's ``outputs.log_compression`` says how its members are stored (:data:`LOG_CODECS`):

* ``none`` (default): stored as they are, written at the speed of the disk (the members' CRC-32s
  computed on a second thread while the bytes are written: :mod:`fleet.stored_zip`); ``numpy.load`` reads it;
* ``zlib``: deflated (:func:`numpy.savez_compressed`); ``numpy.load`` reads it;
* ``zstd``: each member a Zstandard frame (``<name>.npy.zst``, content size in the frame header) in a
  stored zip; read by :func:`fleet.runlog.read_log_arrays` (so by every fleet command: report, export,
  replay, plot, dashboard, identify), not by ``numpy.load``; ``fleet export DIR --format mat|csv|parquet``
  converts it for other tools.

Measured on a 30 s, N = 3, 1 kHz log (10.8 MB of arrays; docs/performance.md): none 10.8 MB in 2.6x
the disk's floor, zlib 5.2 MB in 44x, zstd 5.1 MB in 6x (``benchmarks/bench_run_output.py``).

A run whose vehicles take off from rest (``initial: rest``) adds the take-off before tick 0, which
``t`` and the norms do not cover (A rows, one per control period, each vehicle's ending at the
period before tick 0, NaN before a shorter take-off; :class:`fleet.runlog.AscentLog`):

=============  ===============  =================================================================
ascent_t       (A,)             time, s, negative (the experiment's clock starts at 0)
ascent_z       (A, N, p)        true performance outputs, deviation from trim
ascent_x       (A, N, nmax)     true states, absolute
ascent_u       (A, N, mmax)     inputs the take-off regulator commanded, absolute
ascent_s       (N,)             each vehicle's take-off, s (0: started at trim)
=============  ===============  =================================================================

Bus runs keep each rig's take-off time in ``meta["ascent"]`` (``ascent_s``, from its AIRBORNE status)
and fill the ``ascent_*`` arrays from the trajectories the rigs tell in their typed ``airborne`` events
(:class:`fleet.bus.events.AirborneEvent`, :func:`fleet.ramp.told_outcome`): a row every 0.1 s at most
(30 rows), the first output and the inputs only (the other states NaN); the whole trajectory is in
each rig's own log (its ``airborne`` JSON line).
"""

from __future__ import annotations

import io
import json
import os
import subprocess
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np
import yaml

from .experiment import Experiment
from .stored_zip import write_npz

#: how log.npz's members are stored (outputs.log_compression; module docstring)
LOG_CODECS = ("none", "zlib", "zstd")
#: Zstandard level of ``zstd`` logs (1: the fastest; level 3 compressed the 30 s log 2 % more in 1.8x the time)
ZSTD_LEVEL = 1


def package_version() -> str:
    try:
        return version("helilab")
    except PackageNotFoundError:
        return "unknown"


def git_commit() -> str | None:
    """Commit of the helilab checkout, with '+dirty' when it has local changes; None outside git."""
    here = Path(__file__).resolve().parent
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True,
                                timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                               capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return commit + ("+dirty" if dirty else "")


@contextmanager
def atomic(path: Path) -> Iterator[Path]:
    """Yield a temporary name next to ``path`` (same suffix) to write the file to; it is fsynced
    and renamed to ``path`` when the block succeeds, deleted when it fails: a reader never finds a
    truncated file under ``path`` (a full disk, a crash), only the old file or the new one."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")
    try:
        yield tmp
        with open(tmp, "rb") as written:
            os.fsync(written.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_json(path: Path, data: dict) -> Path:
    """Write ``data`` as strict JSON (RFC 8259), atomically: to a temporary name, then renamed.

    Parameters
    ----------
    path : Path
        The file to write (e.g. ``DIR/report.json``); its folder must exist.
    data : dict
        JSON-able content; numpy values become Python values and a non-finite number becomes
        ``null`` (:func:`strict_json`).

    Returns
    -------
    Path
        ``path``, complete: a crash leaves either the old file or the new one, never a part.

    Examples
    --------
    >>> import json, tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> from fleet.output import write_json
    >>> path = write_json(Path(tempfile.mkdtemp()) / "report.json", {"l2": np.float64(2.0), "peak": float("inf")})
    >>> json.loads(path.read_text())
    {'l2': 2.0, 'peak': None}
    """
    with atomic(path) as tmp:
        tmp.write_text(json.dumps(strict_json(data), indent=2, allow_nan=False) + "\n")
    return path


def strict_json(obj):
    """``obj`` with numpy values as Python values and NaN/inf as None, ready for ``json.dumps(allow_nan=False)``."""
    if isinstance(obj, dict):
        return {str(k): strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return strict_json(obj.tolist())
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        obj = obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    if obj is None or isinstance(obj, (str, int, float, bool)):
        return obj
    raise TypeError(f"not JSON serialisable: {type(obj)}")


def write_log(path: Path, exp: Experiment, strategy: str, log) -> Path:
    """Write a run's log as ``log.npz`` (layout and codecs: the module docstring), atomically.

    Parameters
    ----------
    path : Path
        The file to write (``DIR/log.npz``); its folder must exist.
    exp : Experiment
        The experiment flown: names, units and vehicle types go into ``meta``; its
        ``outputs.log_compression`` (``none``, ``zlib``, ``zstd``) says how the members are stored.
    strategy : str
        The strategy flown (``meta["strategy"]``).
    log : RunLog
        The run's arrays (SI units; ``r``, ``z``, ``c``, ``xi`` deviations from trim, ``x``, ``u``
        absolute) and its status, message and meta.

    Returns
    -------
    Path
        ``path``, complete (written to a temporary name, fsynced, renamed). Read it back with
        :func:`fleet.runlog.read_log_arrays` (every codec) or ``numpy.load`` (``none``, ``zlib``).

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from fleet.experiment import load_experiment
    >>> from fleet.output import write_log
    >>> from fleet.runlog import read_log_arrays
    >>> from fleet.sim.harness import empty_log
    >>> exp = load_experiment("experiments/liu2006_elevation_step.yaml")
    >>> path = write_log(Path(tempfile.mkdtemp()) / "log.npz", exp, "serial", empty_log(exp, "completed", ""))
    >>> arrays, meta = read_log_arrays(path)
    >>> arrays["z"].shape, meta["vehicles"]
    ((0, 3, 2), ['heli1', 'heli2', 'heli3'])
    """
    meta = {
        "experiment": exp.name,
        "strategy": strategy,
        "status": log.status,
        "message": log.message,
        "vehicles": [v.id for v in exp.vehicles],
        "types": [v.vtype.name for v in exp.vehicles],
        "outputs": list(exp.channels),
        "states": [[s.name for s in v.vtype.states] for v in exp.vehicles],
        "state_units": [[s.unit for s in v.vtype.states] for v in exp.vehicles],
        "inputs": [[s.name for s in v.vtype.inputs] for v in exp.vehicles],
        "input_units": [[s.unit for s in v.vtype.inputs] for v in exp.vehicles],
        "conventions": "SI units, radians; r, z, c are deviations from trim; x, u absolute",
        **log.meta,
    }
    ascent = getattr(log, "ascent", None)
    extra = {} if ascent is None else {"ascent_t": ascent.t, "ascent_z": ascent.z, "ascent_x": ascent.x,
                                       "ascent_u": ascent.u, "ascent_s": ascent.seconds}
    arrays = {"t": log.t, "r": log.r, "z": log.z, "c": log.c, "x": log.x, "u": log.u, "xi": log.xi, **extra,
              "meta": np.array(json.dumps(strict_json(meta), allow_nan=False))}
    codec = exp.outputs.log_compression
    with atomic(path) as tmp, open(tmp, "wb") as file:  # a file object: numpy adds no second .npz
        if codec == "zstd":
            _savez_zstd(file, arrays)
        elif codec == "zlib":
            np.savez_compressed(file, **arrays)
        else:
            write_npz(file, arrays)
    return path


def _savez_zstd(file, arrays: dict[str, np.ndarray]) -> None:
    """A stored zip of one Zstandard frame per array (``<name>.npy.zst``: the .npy bytes numpy.savez would
    store, the content size in the frame header, which the bounded reader checks before decompressing)."""
    import zstandard
    from numpy.lib import format as npy

    compressor = zstandard.ZstdCompressor(level=ZSTD_LEVEL, write_content_size=True)
    with zipfile.ZipFile(file, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as archive:
        for name, array in arrays.items():
            buffer = io.BytesIO()
            npy.write_array(buffer, np.asanyarray(array), allow_pickle=False)
            archive.writestr(f"{name}.npy.zst", compressor.compress(buffer.getbuffer()))


def write_resolved_experiment(path: Path, exp: Experiment) -> Path:
    """Write :func:`resolved_document` as YAML (atomically)."""
    with atomic(path) as tmp:
        tmp.write_text(yaml.safe_dump(resolved_document(exp), sort_keys=False))
    return path


def resolved_document(exp: Experiment) -> dict:
    """The experiment as run: parameter sets expanded to values, CSV waypoints inlined, run defaults
    filled in, provenance added. It is itself a valid experiment needing no other file
    (``fleet run DIR/experiment.yaml`` repeats the run; the bus sends it to rigs and agents).
    """
    doc = dict(exp.document)
    doc["fleet"] = [{**item, "params": dict(v.params), **({"design_params": dict(v.design_params)}
                     if v.design_params != v.params else {})} for item, v in zip(doc["fleet"], exp.vehicles)]
    doc["reference"] = exp.reference  # CSV waypoints inlined
    doc["run"] = exp.run.model_dump()
    backend = doc.get("backend")
    if isinstance(backend, dict) and backend.get("security"):  # keep it valid from any directory
        doc["backend"] = {**backend, "security": str((exp.path.parent / exp.backend.security).resolve())}
    doc["provenance"] = {"helilab_version": package_version(), "git_commit": git_commit(),
                         "source_file": str(exp.path)}
    return doc
