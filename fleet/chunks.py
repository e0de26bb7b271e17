"""The crash-safe record file of a bus run, ``bus/truth.chunks``: its on-disk format, its writer and
its bounded reader (the recorder, :mod:`fleet.bus.recorder`, writes through them; ``fleet report DIR``,
:mod:`fleet.runfolder` and :mod:`fleet.truth` read through them).

Format: records back to back, each ``u32 length, u32 CRC-32 of the message bytes, message`` (little
endian), the message one of :mod:`fleet.wire` as received from the bus (``truth`` rows of kind STATE,
typed events of kind EVENT). Nothing else: no file header, no index.

Crash safety: :class:`ChunkWriter` flushes and fsyncs every ``sync_period`` seconds (:data:`SYNC_PERIOD`,
0.1 s, by default; ``fleet run --recorder-sync``) from a writer thread. That is the unsynced window: a
recorder killed with SIGKILL loses at most the samples of the last ``sync_period`` (measured: 44-60 ms
of rows at 0.1 s), a shorter period costs one fsync more per period. A recorder killed at any moment
leaves a file whose records are all intact except possibly the last one, which :func:`read_chunks`
detects and skips.

Disk full: a write error stops the writer (:attr:`ChunkWriter.error` says why; the supervisor aborts
the run on it); the file is cut back to its last complete record, and the writer's reserve
(:data:`RESERVE_BYTES`, allocated when it opens) is released, so that the report of the aborted run
still finds room.
"""

from __future__ import annotations

import errno
import os
import struct
import threading
import zlib
from pathlib import Path

from .config.errors import ConfigError
from .experiment import MAX_RUN_BYTES

SYNC_PERIOD = 0.1  # s between fsyncs of the chunk file (the unsynced window), by default
RECORD = struct.Struct("<II")  # length, CRC-32 of the message bytes
RESERVE_BYTES = 256 * 1024  # disk space held back for the report of a run whose disk filled up
#: bytes of a chunk file a reader accepts: a run's recording is at most what a run may allocate
MAX_CHUNK_BYTES = MAX_RUN_BYTES


class ChunkFileError(ConfigError):
    """A chunk file that cannot be read (too large, unreadable); the message names the file."""


def record(raw: bytes) -> bytes:
    """One record of the file: ``raw`` (a wire message) behind its length and CRC-32."""
    return RECORD.pack(len(raw), zlib.crc32(raw)) + raw


class ChunkWriter:
    """Append-only record file, flushed and fsynced every ``sync_period`` s from a background thread.

    A write error (e.g. ENOSPC) stops it: :attr:`error` says why, the file is cut back to its
    last complete record, the reserve ``<path>.reserve`` is deleted to make room for the report.
    """

    def __init__(self, path: Path, sync_period: float = SYNC_PERIOD):
        if not (0 < sync_period < float("inf")):
            raise ValueError(f"recorder sync period {sync_period!r}: expected a positive number of seconds")
        self.path, self.sync_period = path, sync_period
        self.reserve = path.with_name(path.name + ".reserve")
        with open(self.reserve, "wb") as ballast:
            try:
                os.posix_fallocate(ballast.fileno(), 0, RESERVE_BYTES)
            except OSError as exc:
                if exc.errno == errno.ENOSPC:
                    raise
                ballast.write(bytes(RESERVE_BYTES))  # a file system without fallocate
        self.file = open(path, "ab", buffering=0)  # unbuffered: nothing is left to write after an error
        self.good = self.file.tell()  # bytes of complete, synced records
        self.error: str | None = None
        self.pending: list[bytes] = []
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="chunk-writer", daemon=True)
        self.thread.start()

    def append(self, raw: bytes) -> None:
        """Queue one message (written and fsynced within ``sync_period``)."""
        with self.lock:
            if self.error is None:
                self.pending.append(record(raw))

    def _flush(self) -> None:
        with self.lock:
            batch, self.pending = self.pending, []
        if not batch or self.error is not None:
            return
        data = memoryview(b"".join(batch))
        try:
            written = 0
            while written < len(data):  # a short write (the disk filling up) is followed by the error
                written += self.file.write(data[written:])
            os.fsync(self.file.fileno())
            self.good += len(data)
        except OSError as exc:
            self._failed(exc)

    def _failed(self, exc: OSError) -> None:
        self.error = f"cannot write {self.path} ({exc.strerror or exc}); the recording stops at the last " \
                     "complete record"
        self.release()
        try:  # a torn record would be skipped anyway; cutting it frees its space
            os.truncate(self.path, self.good)
        except OSError:
            pass

    def release(self) -> None:
        """Give the reserved disk space back."""
        try:
            self.reserve.unlink()
        except FileNotFoundError:
            pass

    def _run(self) -> None:
        while not self.stop.wait(self.sync_period):
            self._flush()

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=5)
        self._flush()
        try:
            self.file.close()
        except OSError as exc:  # the buffered rest could not be written
            self._failed(exc)
        self.release()


def read_chunks(path: Path, max_bytes: int = MAX_CHUNK_BYTES) -> tuple[list[bytes], int]:
    """(intact records, number of bytes at the end that were not a complete record) of ``path``;
    :class:`ChunkFileError` for a file larger than ``max_bytes`` (checked before reading) or unreadable.
    The records are the messages' bytes, not yet decoded: a reader decodes and checks each
    (:func:`fleet.wire.decode`) like a sample from the bus."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > max_bytes:
            raise ChunkFileError(f"{path}: {size / 1024**2:,.0f} MiB, more than the {max_bytes / 1024**2:,.0f} MiB "
                                 "a run records")
        data = path.read_bytes()
    except OSError as exc:
        raise ChunkFileError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    records, offset = [], 0
    while offset + RECORD.size <= len(data):
        length, crc = RECORD.unpack_from(data, offset)
        start, end = offset + RECORD.size, offset + RECORD.size + length
        if end > len(data) or zlib.crc32(data[start:end]) != crc:
            break
        records.append(data[start:end])
        offset = end
    return records, len(data) - offset
