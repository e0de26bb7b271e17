"""Crafted run folders (for the hostile tests, the fuzz targets and benchmarks/input_campaign.py):
a real run folder with its ``log.npz`` rewritten member by member, zip bombs, pickled object arrays,
truncated and empty members, odd meta, hostile YAML and JSON beside it."""

from __future__ import annotations

import io
import json
import shutil
import zipfile
from pathlib import Path

import numpy as np
from numpy.lib import format as npy

CHUNK = bytes(8 * 1024 * 1024)


def members(npz: Path) -> dict[str, bytes]:
    """The raw .npy bytes of every member of a log.npz."""
    with zipfile.ZipFile(npz) as z:
        return {info.filename: z.read(info) for info in z.infolist()}


def npy_bytes(array: np.ndarray, allow_pickle: bool = False) -> bytes:
    buf = io.BytesIO()
    npy.write_array(buf, np.asanyarray(array), allow_pickle=allow_pickle)
    return buf.getvalue()


def write_npz(path: Path, parts: dict[str, bytes], bomb: tuple[str, tuple[int, ...]] | None = None) -> Path:
    """A log.npz of ``parts`` (member name -> raw bytes); ``bomb`` (member, shape): that member is
    float64 zeros of ``shape``, deflated (about 1 MB per GB)."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=9) as z:
        for name, data in parts.items():
            if bomb and name == bomb[0]:
                with z.open(name, "w", force_zip64=True) as f:
                    npy.write_array_header_1_0(f, {"descr": "<f8", "fortran_order": False, "shape": bomb[1]})
                    left = int(np.prod(bomb[1])) * 8
                    while left:
                        n = min(left, len(CHUNK))
                        f.write(CHUNK[:n])
                        left -= n
            else:
                z.writestr(name, data)
    return path


def copy_run(source: Path, target: Path) -> Path:
    shutil.copytree(source, target)
    return target


def meta_of(parts: dict[str, bytes]) -> dict:
    return json.loads(str(npy.read_array(io.BytesIO(parts["meta.npy"]))))


def with_meta(parts: dict[str, bytes], meta) -> dict[str, bytes]:
    return {**parts, "meta.npy": npy_bytes(np.array(json.dumps(meta)))}
