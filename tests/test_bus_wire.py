"""The bus wire format: layout, round trip, and robustness against any input bytes."""

from __future__ import annotations

import logging
import struct
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fleet import wire
from fleet.wire import HEADER_SIZE, MAX_PAYLOAD, DropCounter, Kind, Message, WireError, decode, encode

u32 = st.integers(0, 2**32 - 1)
u64 = st.integers(0, 2**64 - 1)
finite = st.floats(allow_nan=False, allow_infinity=False)
any_float = st.floats(allow_nan=True, allow_infinity=True)


@st.composite
def messages(draw, max_len: int = 64) -> Message:
    kind = draw(st.sampled_from(Kind))
    values = any_float if kind in wire.NONFINITE_OK else finite
    return Message(
        kind=kind,
        payload=np.array(draw(st.lists(values, max_size=max_len)), dtype=np.float64),
        vehicle=draw(u32),
        vehicle_hash=draw(u32),
        seq=draw(u64),
        tick=draw(u64),
        t_sim=draw(finite),
        t_wall_ns=draw(st.integers(-(2**63), 2**63 - 1)),
    )


def assert_same(a: Message, b: Message) -> None:
    assert (a.kind, a.vehicle, a.vehicle_hash, a.seq, a.tick, a.t_wall_ns) == (
        b.kind, b.vehicle, b.vehicle_hash, b.seq, b.tick, b.t_wall_ns)
    assert a.t_sim == b.t_sim
    np.testing.assert_array_equal(a.payload, b.payload)  # NaN == NaN here, bit-exact values


def sample(n: int = 3, kind: Kind = Kind.STATE) -> bytes:
    return encode(Message(kind, np.arange(n, dtype=float), vehicle=2, vehicle_hash=wire.vehicle_hash("heli2"),
                          seq=7, tick=8, t_sim=0.25, t_wall_ns=123))


def reason(buf: object) -> str:
    with pytest.raises(WireError) as info:
        decode(buf)  # type: ignore[arg-type]
    assert info.value.reason in WireError.REASONS
    return info.value.reason


def test_layout_matches_docstring():
    assert HEADER_SIZE == 48
    buf = sample(2)
    assert buf[:4] == b"HELI" and buf[4] == wire.VERSION and buf[5] == Kind.STATE
    n, vehicle, vhash, seq, tick, t_sim, t_wall = struct.unpack_from("<HIIQQdq", buf, 6)
    assert (n, vehicle, vhash, seq, tick, t_sim, t_wall) == (2, 2, wire.vehicle_hash("heli2"), 7, 8, 0.25, 123)
    assert struct.unpack_from("<2d", buf, 48) == (0.0, 1.0)
    assert len(buf) == 48 + 16


@settings(deadline=None)
@given(messages())
def test_round_trip(msg: Message):
    buf = encode(msg)
    assert len(buf) == HEADER_SIZE + 8 * msg.payload.size
    out = decode(buf)
    assert_same(out, msg)
    assert not out.payload.flags.writeable


def test_round_trip_largest_payload_and_buffer_types():
    msg = Message(Kind.CONTROL, np.linspace(-1, 1, MAX_PAYLOAD), seq=1)
    buf = encode(msg)
    for view in (buf, bytearray(buf), memoryview(buf)):
        assert_same(decode(view), msg)


def test_decoded_payload_does_not_alias_a_mutable_buffer():
    buf = bytearray(sample(1))
    out = decode(buf)
    buf[48:56] = struct.pack("<d", 99.0)
    assert out.payload[0] == 0.0


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=2 * HEADER_SIZE + 64))
def test_arbitrary_bytes_raise_only_wire_error(buf: bytes):
    try:
        decode(buf)
    except WireError as exc:
        assert exc.reason in WireError.REASONS


@settings(deadline=None)
@given(st.binary(max_size=256))
def test_arbitrary_bytes_after_a_valid_header_raise_only_wire_error(tail: bytes):
    """The header says how long the message is: any byte after it is a length error, none is a message."""
    if tail:
        assert reason(sample(0) + tail) == "length"
    else:
        msg = decode(sample(0))
        assert msg.kind == Kind.STATE and msg.payload.size == 0 and (msg.vehicle, msg.seq, msg.tick) == (2, 7, 8)


@settings(deadline=None)
@given(messages(max_len=8), st.data())
def test_truncation_is_a_wire_error(msg: Message, data: st.DataObject):
    buf = encode(msg)
    cut = data.draw(st.integers(0, len(buf) - 1))
    assert reason(buf[:cut]) == "truncated"


@settings(max_examples=300, deadline=None)
@given(messages(max_len=8), st.data())
def test_bit_flips_raise_only_wire_error(msg: Message, data: st.DataObject):
    buf = bytearray(encode(msg))
    for bit in data.draw(st.lists(st.integers(0, 8 * len(buf) - 1), min_size=1, max_size=4)):
        buf[bit // 8] ^= 1 << (bit % 8)
    try:
        decoded = decode(bytes(buf))
    except WireError as exc:
        assert exc.reason in WireError.REASONS
    else:  # flips the format cannot see (payload, sequence, times): what was read is exactly what was sent
        assert encode(decoded) == bytes(buf)


@pytest.mark.parametrize("mutate, expected", [
    (lambda b: b"HELX" + b[4:], "magic"),
    (lambda b: b[:4] + bytes([wire.VERSION + 1]) + b[5:], "version"),
    (lambda b: b[:5] + bytes([0]) + b[6:], "kind"),
    (lambda b: b[:5] + bytes([200]) + b[6:], "kind"),
    (lambda b: b + b"\0" * 8, "length"),
    (lambda b: b + b"\0", "length"),
    (lambda b: b[:-1], "truncated"),
    (lambda b: b[:HEADER_SIZE - 1], "truncated"),
    (lambda b: b[:6] + struct.pack("<H", MAX_PAYLOAD + 1) + b[8:], "oversized"),
    (lambda b: b + b"\0" * (8 * MAX_PAYLOAD), "oversized"),
    (lambda b: b[:32] + struct.pack("<d", float("nan")) + b[40:], "nonfinite"),
    (lambda b: b[:48] + struct.pack("<d", float("inf")) + b[56:], "nonfinite"),
])
def test_bad_buffers_name_their_reason(mutate, expected):
    assert reason(mutate(sample(3))) == expected


@pytest.mark.parametrize("buf", ["HELI", 48, None, [1, 2, 3], np.zeros(8)])
def test_non_bytes_input_is_a_wire_error(buf):
    assert reason(buf) == "type"


def test_nonfinite_allowed_only_for_status_and_meta():
    for kind in Kind:
        msg = Message(kind, [1.0, np.nan, np.inf], t_sim=1.0)
        if kind in wire.NONFINITE_OK:
            assert np.isnan(decode(encode(msg)).payload[1])
        else:
            with pytest.raises(WireError, match="nonfinite"):
                encode(msg)


@pytest.mark.parametrize("fields", [
    dict(vehicle=-1), dict(vehicle=2**32), dict(seq=-1), dict(tick=2**64), dict(t_wall_ns=2**63),
    dict(vehicle=1.5), dict(t_sim=float("inf")), dict(payload=np.zeros((2, 2))),
    dict(payload=np.zeros(MAX_PAYLOAD + 1)), dict(kind=99),
])
def test_encode_refuses_unrepresentable_messages(fields):
    base = dict(kind=Kind.CMD, payload=np.zeros(2))
    with pytest.raises(WireError):
        encode(Message(**{**base, **fields}))


def test_message_payload_is_read_only_copy():
    source = np.array([1.0, 2.0])
    msg = Message(Kind.REF, source)
    source[0] = 5.0
    assert msg.payload[0] == 1.0 and not msg.payload.flags.writeable


def test_drop_counter_counts_and_never_raises(caplog):
    drops = DropCounter("test")
    with caplog.at_level(logging.DEBUG, logger="fleet.wire"):
        assert drops.decode(sample(2)).seq == 7
        for buf in (b"", b"junk" * 20, sample(2)[:-3], b"", "text"):
            assert drops.decode(buf) is None  # type: ignore[arg-type]
        drops.drop("stale", "seq 3 after 7")
    assert drops.counts == {"truncated": 3, "magic": 1, "type": 1, "stale": 1}
    assert drops.total == 6
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 4  # first drop of each reason only


def test_vehicle_hash_is_crc32_of_the_id():
    assert wire.vehicle_hash("heli1") == zlib.crc32(b"heli1")
    assert wire.vehicle_hash("heli1") != wire.vehicle_hash("heli2")
