"""fleet.mcap_bulk writes the messages the mcap library's own writer writes (read back with its reader,
CRCs checked), for awkward numbers and names, over many chunks."""

from __future__ import annotations

import io
import json

import numpy as np
from mcap.reader import make_reader
from mcap.writer import Writer

from fleet.mcap_bulk import CHUNK_BYTES, BulkMcapWriter

NAMES = [["elevation", "pitch"], ['odd "name"\\', "ünïcode", "x"], ["one"]]


def awkward(n: int, k: int, rng: np.random.Generator) -> np.ndarray:
    values = rng.standard_normal((n, k)) * 10.0 ** rng.integers(-30, 30, (n, k))
    specials = [np.nan, np.inf, -np.inf, -0.0, 0.0, 5e-324, 1.7976931348623157e308, 1e16, 1e-5, 123456789.0]
    values.flat[rng.choice(values.size, size=min(values.size, 40), replace=False)] = rng.choice(specials, 40)
    return values


def library_file(t: np.ndarray, t0_ns: int, values: list[np.ndarray]) -> bytes:
    """The same messages through mcap.writer.Writer, one json.dumps each (the exporter's former way)."""
    f = io.BytesIO()
    writer = Writer(f)
    writer.start(library="test")
    ids = [writer.register_channel(f"/c{c}", "json", writer.register_schema(f"s{c}", "jsonschema", b"{}"))
           for c in range(len(NAMES))]
    for k, time in enumerate(t.tolist()):
        stamp = t0_ns + int(round(time * 1e9))
        for cid, names, v in zip(ids, NAMES, values):
            msg = {"t": time, "tick": k, **{n: (x if np.isfinite(x) else None) for n, x in zip(names, v[k].tolist())}}
            writer.add_message(cid, log_time=stamp, publish_time=stamp, sequence=k, data=json.dumps(msg).encode())
    writer.finish()
    return f.getvalue()


def bulk_file(t: np.ndarray, t0_ns: int, values: list[np.ndarray], block: int) -> bytes:
    f = io.BytesIO()
    writer = BulkMcapWriter(f, library="test")
    for c, names in enumerate(NAMES):
        writer.channel(f"/c{c}", f"s{c}", b"{}", names, {})
    for first in range(0, t.size, block):
        writer.add_block(t[first:first + block], first, t0_ns, [v[first:first + block] for v in values])
    writer.add_metadata("helilab", {"meta": "{}"})
    writer.finish()
    return f.getvalue()


def messages(data: bytes, log_time_order: bool = False) -> list[tuple]:
    reader = make_reader(io.BytesIO(data), validate_crcs=True)
    return [(channel.topic, m.log_time, m.publish_time, m.sequence, json.dumps(json.loads(m.data)))  # types too
            for _, channel, m in reader.iter_messages(log_time_order=log_time_order)]


def test_same_messages_as_the_mcap_library_writer():
    rng = np.random.default_rng(7)
    n = 3000
    t = np.cumsum(rng.uniform(0.001, 0.01, n))
    t[5:9] = t[5]  # repeated times are allowed (non-decreasing)
    values = [awkward(n, len(names), rng) for names in NAMES]
    t0_ns = 1_700_000_000_123_456_789
    ours = bulk_file(t, t0_ns, values, block=700)
    expected = messages(library_file(t, t0_ns, values))
    assert messages(ours) == expected
    assert messages(ours, log_time_order=True) == messages(library_file(t, t0_ns, values), log_time_order=True)
    reader = make_reader(io.BytesIO(ours))
    stats = reader.get_summary().statistics
    assert stats.message_count == 3 * n and stats.channel_message_counts == {1: n, 2: n, 3: n}
    assert stats.message_start_time == t0_ns + int(round(t[0] * 1e9))
    assert [m.metadata for m in reader.iter_metadata()] == [{"meta": "{}"}]


def test_many_chunks_each_indexed():
    rng = np.random.default_rng(8)
    n = 40_000
    t = np.arange(n) / 500.0
    values = [rng.standard_normal((n, len(names))) for names in NAMES]
    data = bulk_file(t, 0, values, block=15_000)
    summary = make_reader(io.BytesIO(data)).get_summary()
    assert len(summary.chunk_indexes) > 3
    for index in summary.chunk_indexes:
        assert index.uncompressed_size < CHUNK_BYTES + 1024 and set(index.message_index_offsets) == {1, 2, 3}
    got = messages(data, log_time_order=True)
    assert [m[3] for m in got[::3]] == list(range(n))
    np.testing.assert_array_equal([json.loads(m[4])["x"] for m in got if m[0] == "/c1"], values[1][:, 2])
    topics = make_reader(io.BytesIO(data)).iter_messages(topics=["/c2"], starting_at=int(40e9), ending_before=int(41e9))
    assert [m.sequence for _, _, m in topics] == list(range(20_000, 20_500))


def test_empty_log():
    data = bulk_file(np.zeros(0), 0, [np.zeros((0, len(names))) for names in NAMES], block=10)
    assert messages(data) == []
    assert make_reader(io.BytesIO(data)).get_summary().statistics.message_count == 0
