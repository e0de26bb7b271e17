"""Writing an MCAP file of many small JSON messages of numbers, built a block of ticks at a time.

The mcap library's :class:`mcap.writer.Writer` spends several microseconds of Python on every
message; a large log has tens of millions of them (16 channels per tick for three vehicles). Here
a block of ticks becomes its message records with numpy: the numbers are formatted by orjson
(shortest text that reads back as the same float64, non-finite values as ``null``), each followed
by spaces up to the widest text of its field in the block (JSON whitespace: every message of a
channel has one length per block), and placed with the JSON keys and the records' headers into one
row of bytes per tick. The file's other records (header,
schemas, channels, chunks, message indexes, statistics, metadata and the summary section) are the
mcap library's own (:mod:`mcap.records`), laid out as its writer lays them out: chunks of about
1 MiB compressed with zstd (CRC of the uncompressed records), each followed by the message index
of every channel in it, the summary repeating schemas and channels, with statistics, chunk and
metadata indexes and summary offsets.

Every message is ``{"t": <t>, "tick": <k>, "<name>": <value>, ...}`` (``json.dumps``'s separators,
``tick`` an integer), log and publish time ``t0_ns + round(t * 1e9)`` ns, sequence = tick.
"""

from __future__ import annotations

import json
import struct
import zlib
from collections.abc import Sequence
from typing import BinaryIO

import numpy as np
import orjson
import zstandard
from numpy.lib.stride_tricks import sliding_window_view
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Metadata, MetadataIndex, Schema,
                          Statistics, SummaryOffset)
from mcap.writer import MCAP0_MAGIC

#: bytes of uncompressed records per chunk (the mcap library writer's default)
CHUNK_BYTES = 1024 * 1024
#: a message record's header: opcode, record length, channel id, sequence, log time, publish time
_HEADER = np.dtype([("op", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                    ("log_time", "<u8"), ("publish_time", "<u8")])


def _record(record) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


def _numbers(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(text (n, k, w) bytes, widths (k,)) of the JSON numbers of ``values`` (n, k): each number's text
    followed by spaces up to the widest one's of its column (``widths``), w the widest of all."""
    text = np.frombuffer(orjson.dumps(np.ascontiguousarray(values), option=orjson.OPT_SERIALIZE_NUMPY), np.uint8)
    number = (text != ord(",")) & (text != ord("[")) & (text != ord("]"))  # orjson's separators; the rest: numbers
    edges = np.flatnonzero(np.diff(number.view(np.int8)))  # text[0] is '[': every number has a start and an end
    starts, lengths = edges[0::2] + 1, edges[1::2] - edges[0::2]
    width = int(lengths.max())
    padded = sliding_window_view(np.concatenate([text, np.zeros(width, np.uint8)]), width)[starts]
    padded[np.arange(width) >= lengths[:, None]] = ord(" ")
    return padded.reshape(*values.shape, width), lengths.reshape(values.shape).max(axis=0)


def _columns(floats: tuple[np.ndarray, np.ndarray], ticks: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The number texts (n, k + 2, w) and widths of the columns t, tick (an integer), then the fields,
    from :func:`_numbers` of (t, fields) and of the ticks."""
    (ftext, fwidths), (ttext, twidths) = floats, ticks
    out = np.full((ftext.shape[0], ftext.shape[1] + 1, max(ftext.shape[2], ttext.shape[2])), ord(" "), np.uint8)
    out[:, :1, :ftext.shape[2]] = ftext[:, :1]
    out[:, 1:2, :ttext.shape[2]] = ttext
    out[:, 2:, :ftext.shape[2]] = ftext[:, 1:]
    return out, np.concatenate([fwidths[:1], twidths, fwidths[1:]])


class BulkMcapWriter:
    """MCAP writer of JSON number messages (see the module docstring): :meth:`channel` for each
    channel, :meth:`add_block` for each block of ticks (in time order), :meth:`finish`."""

    def __init__(self, stream: BinaryIO, library: str, profile: str = ""):
        self.stream = stream
        self.schemas: list[Schema] = []
        self.channels: list[tuple[Channel, list[bytes]]] = []  # with each field's key text '", "<name>": '
        self.chunk_indexes: list[ChunkIndex] = []
        self.metadata_indexes: list[MetadataIndex] = []
        self.counts: dict[int, int] = {}
        self.first_time: int | None = None
        self.last_time = 0
        self.messages = 0
        self._write(MCAP0_MAGIC + _record(Header(profile, library)))

    def _write(self, data: bytes) -> int:
        """Append ``data``; returns its offset in the file."""
        offset = self.stream.tell()
        self.stream.write(data)
        return offset

    def channel(self, topic: str, schema_name: str, schema: bytes, names: Sequence[str],
                metadata: dict[str, str]) -> int:
        """Register a JSON channel (and its JSON Schema) whose messages carry ``names``; returns its id."""
        record = Schema(id=len(self.schemas) + 1, name=schema_name, encoding="jsonschema", data=schema)
        self.schemas.append(record)
        channel = Channel(id=len(self.channels) + 1, topic=topic, message_encoding="json", schema_id=record.id,
                          metadata=metadata)
        self.channels.append((channel, [f", {json.dumps(name)}: ".encode() for name in names]))
        self.counts[channel.id] = 0
        self._write(_record(record) + _record(channel))
        return channel.id

    def add_block(self, t: np.ndarray, first_tick: int, t0_ns: int, values: Sequence[np.ndarray]) -> None:
        """Messages of ticks ``first_tick`` ... for ``t`` (n,) s, one per tick and channel (in the order
        registered, ``values[c]`` (n, fields of channel c)), tick by tick."""
        n, C = t.size, len(self.channels)
        if not n:
            return
        ticks = np.arange(first_tick, first_tick + n, dtype=np.int64)
        stamps = t0_ns + np.rint(t * 1e9).astype(np.int64)
        numbers, widths = _columns(_numbers(np.column_stack([t, *values])), _numbers(ticks[:, None]))
        # one row of bytes per tick: the records of every channel, numbers at fixed places (the message text
        # has fixed width in the block: JSON allows spaces between a number and the next comma)
        template, dst, src, heads = bytearray(), [], [], []
        column = 2
        for _, keys in self.channels:
            heads.append(len(template))
            template += bytes(_HEADER.itemsize)
            for key, col in ((b'{"t": ', 0), (b', "tick": ', 1), *((key, column + j) for j, key in enumerate(keys))):
                template += key
                dst.append(np.arange(len(template), len(template) + widths[col]))
                src.append(col * numbers.shape[2] + np.arange(widths[col]))
                template += bytes(int(widths[col]))
            column += len(keys)
            template += b"}"
        row = np.frombuffer(bytes(template), np.uint8)
        fixed = np.empty((n, row.size), dtype=np.uint8)
        fixed[:] = row
        fixed[:, np.concatenate(dst)] = numbers.reshape(n, -1)[:, np.concatenate(src)]
        ends = np.array(heads[1:] + [row.size])
        header = np.empty((n, C), dtype=_HEADER)
        header["op"] = int(Opcode.MESSAGE)
        header["length"] = ends - np.array(heads) - 9  # after the opcode and the length itself
        header["channel"] = np.arange(1, C + 1)
        header["sequence"] = ticks[:, None]
        header["log_time"] = header["publish_time"] = stamps.view(np.uint64)[:, None]
        raw = header.view(np.uint8).reshape(n, C, _HEADER.itemsize)
        for c, at in enumerate(heads):
            fixed[:, at:at + _HEADER.itemsize] = raw[:, c]
        out = fixed.reshape(-1)
        starts = np.append((np.arange(n)[:, None] * row.size + np.array(heads)).ravel(), out.size)
        self._chunks(out, starts, np.repeat(stamps, C))
        self.messages += n * C
        for c in range(1, C + 1):
            self.counts[c] += n
        self.first_time = int(stamps.min()) if self.first_time is None else min(self.first_time, int(stamps.min()))
        self.last_time = max(self.last_time, int(stamps.max()))

    def _chunks(self, out: np.ndarray, starts: np.ndarray, times: np.ndarray) -> None:
        """Write the records ``out`` (message m at ``starts[m]``, of channel m % C + 1, at ``times[m]`` ns)
        as chunks of about :data:`CHUNK_BYTES`, each followed by its message indexes."""
        C = len(self.channels)
        cut = np.flatnonzero(np.diff(starts[:-1] // CHUNK_BYTES)) + 1  # first message of each chunk after the first
        for a, b in zip(np.concatenate([[0], cut]).tolist(), np.concatenate([cut, [starts.size - 1]]).tolist()):
            data = out[starts[a]:starts[b]].tobytes()
            compressed = zstandard.compress(data)
            chunk = Chunk(compression="zstd", data=compressed, message_start_time=int(times[a:b].min()),
                          message_end_time=int(times[a:b].max()), uncompressed_crc=zlib.crc32(data),
                          uncompressed_size=len(data))
            raw = _record(chunk)
            chunk_start = self._write(raw)
            index_start, index_offsets, indexes = chunk_start + len(raw), {}, []
            for m in range(a, min(a + C, b)):  # the first message of each channel in the chunk
                mine = slice(m, b, C)
                entries = np.empty((len(range(m, b, C)), 2), dtype="<u8")  # (log time, offset in the chunk)
                entries[:, 0], entries[:, 1] = times[mine], starts[mine] - starts[a]
                cid = m % C + 1
                index_offsets[cid] = index_start + sum(map(len, indexes))
                indexes.append(struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 2 + 4 + entries.nbytes, cid, entries.nbytes)
                               + entries.tobytes())
            self._write(b"".join(indexes))
            self.chunk_indexes.append(ChunkIndex(
                message_start_time=chunk.message_start_time, message_end_time=chunk.message_end_time,
                chunk_start_offset=chunk_start, chunk_length=len(raw), message_index_offsets=index_offsets,
                message_index_length=sum(map(len, indexes)), compression="zstd", compressed_size=len(compressed),
                uncompressed_size=len(data)))

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        raw = _record(Metadata(name=name, metadata=data))
        self.metadata_indexes.append(MetadataIndex(offset=self._write(raw), length=len(raw), name=name))

    def finish(self) -> None:
        """Write the data end, the summary section and the footer."""
        self._write(_record(DataEnd(0)))
        summary_start = self.stream.tell()
        statistics = Statistics(attachment_count=0, channel_count=len(self.channels), channel_message_counts=self.counts,
                                chunk_count=len(self.chunk_indexes), message_count=self.messages,
                                message_start_time=self.first_time or 0, message_end_time=self.last_time,
                                metadata_count=len(self.metadata_indexes), schema_count=len(self.schemas))
        groups = [(Opcode.SCHEMA, self.schemas), (Opcode.CHANNEL, [c for c, _ in self.channels]),
                  (Opcode.STATISTICS, [statistics]), (Opcode.CHUNK_INDEX, self.chunk_indexes),
                  (Opcode.ATTACHMENT_INDEX, []), (Opcode.METADATA_INDEX, self.metadata_indexes)]
        summary, offsets = b"", []
        for opcode, records in groups:
            group = b"".join(map(_record, records))
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + len(summary),
                                         group_length=len(group)))
            summary += group
        offset_start = summary_start + len(summary)
        summary += b"".join(map(_record, offsets))
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, offset_start),
                         zlib.crc32(summary))
        self._write(summary + _record(Footer(summary_start=summary_start, summary_offset_start=offset_start,
                                             summary_crc=crc)) + MCAP0_MAGIC)

