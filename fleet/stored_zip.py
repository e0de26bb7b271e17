"""A stored (uncompressed) zip of ``.npy`` members, what :func:`numpy.savez` writes, at the speed of the disk.

:mod:`zipfile` computes each member's CRC-32 and writes its bytes one after the other, in one thread.
Here a second thread computes the CRC-32s (``zlib.crc32`` releases the GIL) while this one writes the
bytes (so does the file's ``write``): on a 30 s, N = 3, 1 kHz log (10.8 MB) the CRCs took about as long
as the writes, and the two now overlap. Every local header is written with a zero CRC and patched once
the CRC is known, as :mod:`zipfile` itself does on a seekable file.

Format: PKWARE's APPNOTE (version 2.0 records, no zip64: a member and the whole file stay below
4 GiB, which :data:`fleet.runlog.MAX_LOG_BYTES` guarantees for a log), names in ASCII, the members'
time the writing's local time, Unix permissions rw-------, as :mod:`zipfile` writes them; any zip
reader (``numpy.load``, ``zipfile``, ``unzip``) reads it and checks the CRCs.
"""

from __future__ import annotations

import io
import struct
import time
import zlib
from concurrent.futures import ThreadPoolExecutor
from typing import BinaryIO

import numpy as np

LOCAL = struct.Struct("<4s5H3L2H")           # local file header (APPNOTE 4.3.7)
CENTRAL = struct.Struct("<4s6H3L5H2L")       # central directory file header (4.3.12)
END = struct.Struct("<4s4H2LH")              # end of central directory record (4.3.16)
CRC_AT = 14                                  # offset of the CRC-32 in a local header
VERSION = 20                                 # 2.0: stored members, no zip64 (what zipfile writes)
MADE_BY = (3 << 8) | VERSION                 # made on Unix, version 2.0
PERMISSIONS = 0o600 << 16                    # external attributes: a regular file, rw-------
LIMIT = 0xFFFFFFFF                           # sizes and offsets of version 2.0 records


def npy_pieces(array: np.ndarray) -> tuple[bytes, memoryview]:
    """The bytes :func:`numpy.save` writes for ``array`` (format 1.0): its header and its C-order data
    (the array's own memory when it is C-contiguous)."""
    from numpy.lib import format as npy

    array = np.asanyarray(array)
    header = io.BytesIO()
    npy.write_array_header_1_0(header, {"descr": npy.dtype_to_descr(array.dtype), "fortran_order": False,
                                        "shape": array.shape})
    data = np.ascontiguousarray(array).reshape(-1)
    return header.getvalue(), memoryview(data).cast("B") if data.size else memoryview(b"")


def _crc(pieces: tuple) -> int:
    crc = 0
    for piece in pieces:
        crc = zlib.crc32(piece, crc)
    return crc


def write_npz(file: BinaryIO, arrays: dict[str, np.ndarray]) -> None:
    """Write ``arrays`` as a stored zip of ``<name>.npy`` members to the seekable binary ``file``
    (from its current position on; ``numpy.load`` reads it back).

    Raises ValueError for a name that is not ASCII or for more than 4 GiB (neither happens for a log).
    """
    stamp = time.localtime()
    dos_time = (stamp.tm_hour << 11) | (stamp.tm_min << 5) | (stamp.tm_sec // 2)
    dos_date = ((stamp.tm_year - 1980) << 9) | (stamp.tm_mon << 5) | stamp.tm_mday
    start = file.tell()
    members = []
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="npz-crc") as crcs:
        for name, array in arrays.items():
            entry = f"{name}.npy".encode("ascii")
            pieces = npy_pieces(array)
            size = sum(len(p) for p in pieces)
            offset = file.tell() - start
            if size >= LIMIT or offset + size >= LIMIT:
                raise ValueError(f"{name}: a stored zip without zip64 holds less than 4 GiB")
            pending = crcs.submit(_crc, pieces)  # while the bytes are written
            file.write(LOCAL.pack(b"PK\x03\x04", VERSION, 0, 0, dos_time, dos_date, 0, size, size, len(entry), 0))
            file.write(entry)
            for piece in pieces:
                file.write(piece)
            members.append((entry, offset, size, pending))
        end = file.tell()
        for entry, offset, size, pending in members:  # the CRCs into the local headers
            file.seek(start + offset + CRC_AT)
            file.write(struct.pack("<L", pending.result()))
    file.seek(end)
    directory = b"".join(CENTRAL.pack(b"PK\x01\x02", MADE_BY, VERSION, 0, 0, dos_time, dos_date, pending.result(),
                                      size, size, len(entry), 0, 0, 0, 0, PERMISSIONS, offset) + entry
                         for entry, offset, size, pending in members)
    if end - start + len(directory) >= LIMIT or len(members) > 0xFFFF:
        raise ValueError("a stored zip without zip64 holds less than 4 GiB and 65535 members")
    file.write(directory)
    file.write(END.pack(b"PK\x05\x06", 0, 0, len(members), len(members), len(directory), end - start, 0))
