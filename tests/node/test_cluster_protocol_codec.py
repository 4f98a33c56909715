"""Clustering messages: byte layouts round-trip, sizes are what is sent, malformed bytes raise WireError."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from camnet.errors import WireError
from camnet.node.cluster_messages import (
    ALL_MESSAGES,
    HEADER_BYTES,
    MESSAGE_TYPES,
    Elect,
    Handoff,
    HandoffAck,
    HeadAnnounce,
    Heartbeat,
    Join,
    JoinAck,
    JoinNack,
    Leave,
    Merge,
    decode_cluster_message,
    quantize_criterion,
)

node_ids = st.integers(0, 0xFFFF)
target_ids = st.integers(0, 0xFF)
epochs = st.integers(0, 0xFFFF)
criteria = st.floats(-1e6, 1e6, allow_nan=False, width=32)
payloads = st.binary(max_size=300)

messages = st.one_of(
    st.builds(Elect, node_ids, target_ids, criteria),
    st.builds(HeadAnnounce, node_ids, target_ids, epochs, criteria, st.integers(0, 255)),
    st.builds(Join, node_ids, target_ids, node_ids, criteria, st.booleans()),
    st.builds(JoinAck, node_ids, target_ids, node_ids, epochs),
    st.builds(JoinNack, node_ids, target_ids, node_ids, st.integers(0, 255)),
    st.builds(Leave, node_ids, target_ids, node_ids),
    st.builds(Heartbeat, node_ids, target_ids, epochs, criteria,
              st.lists(node_ids, max_size=255).map(tuple)),
    st.builds(Handoff, node_ids, target_ids, node_ids, epochs, epochs, payloads),
    st.builds(HandoffAck, node_ids, target_ids, node_ids, epochs),
    st.builds(Merge, node_ids, target_ids, node_ids, epochs, criteria, payloads),
)


@settings(max_examples=300, deadline=None)
@given(messages)
def test_every_message_round_trips_and_size_bits_is_the_frame_length(msg):
    data = msg.encode()
    assert decode_cluster_message(data) == msg
    assert type(msg).decode(data) == msg
    assert msg.size_bits == 8 * len(data)
    assert data[0] == msg.TYPE_ID and data[1] == msg.target_id
    assert struct.unpack_from("<H", data, 2)[0] == msg.src_id
    # camnet.wire's registry writes [version][type id] itself and calls pack_body / unpack_body.
    assert type(msg).unpack_body(msg.pack_body()) == msg


@settings(max_examples=200, deadline=None)
@given(messages, st.data())
def test_truncated_or_extended_frames_raise_wire_error(msg, data):
    frame = msg.encode()
    cut = data.draw(st.integers(0, len(frame) - 1))
    with pytest.raises(WireError):
        decode_cluster_message(frame[:cut])
    with pytest.raises(WireError):
        decode_cluster_message(frame + data.draw(st.binary(min_size=1, max_size=4)))


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=40))
def test_random_bytes_decode_or_raise_wire_error_only(blob):
    try:
        msg = decode_cluster_message(blob)
    except WireError:
        return
    assert msg.encode() == blob  # whatever decodes is a canonical frame


def test_type_ids_are_unique_in_the_clustering_range_and_listed():
    assert set(MESSAGE_TYPES) <= set(range(0x20, 0x30))
    by_id = sorted(ALL_MESSAGES, key=lambda c: c.TYPE_ID)
    assert [MESSAGE_TYPES[c.TYPE_ID] for c in by_id] == by_id
    assert len({c.NAME for c in ALL_MESSAGES}) == len(ALL_MESSAGES)


def test_fixed_sizes_match_the_documented_layouts():
    sizes = {Elect: 8, HeadAnnounce: 11, Join: 11, JoinAck: 8, JoinNack: 7, Leave: 6, HandoffAck: 8}
    for cls, nbytes in sizes.items():
        assert cls(1, 2).size_bits == 8 * nbytes, cls.NAME
    assert Heartbeat(1, 0, 3, 0.5, (4, 5, 6)).size_bits == 8 * (HEADER_BYTES + 7 + 2 * 3)
    assert Handoff(1, 0, 2, 3, 4, b"abc").size_bits == 8 * (HEADER_BYTES + 6 + 4 + 3)
    assert Merge(1, 0, 2, 3, 0.5, b"abcd").size_bits == 8 * (HEADER_BYTES + 8 + 4 + 4)


@pytest.mark.parametrize("frame, fragment", [
    (b"", "empty"),
    (bytes([0x2F, 0, 1, 0]), "unknown type id 0x2F"),
    (bytes([0x20, 0, 1, 0]) + struct.pack("<f", math.nan), "finite"),
    (bytes([0x20, 0, 1, 0]) + struct.pack("<f", math.inf), "finite"),
    (bytes([0x22, 0, 1, 0]) + struct.pack("<HfB", 2, 0.5, 7), "flags byte"),
    (bytes([0x26, 0, 1, 0]) + struct.pack("<HfB", 0, 0.5, 3) + b"\x01\x00", "member count 3"),
    (bytes([0x27, 0, 1, 0]) + struct.pack("<HHHI", 2, 0, 1, 10) + b"abc", "payload length says 10"),
    (bytes([0x29, 0, 1, 0]) + struct.pack("<HHf", 2, 0, 0.5) + b"\x00\x00", "truncated"),
])
def test_malformed_frames_name_the_problem(frame, fragment):
    with pytest.raises(WireError, match=fragment):
        decode_cluster_message(frame)


def test_decode_with_the_wrong_class_is_refused():
    with pytest.raises(WireError, match="expected type id 0x25"):
        Leave.decode(JoinAck(1, 0, 2, 3).encode())


@pytest.mark.parametrize("msg, fragment", [
    (Leave(70000, 0, 1), "src_id"),
    (Leave(1, 300, 1), "target_id"),
    (Leave(1, 0, -1), "dst_id"),
    (Elect(1, 0, math.nan), "criterion"),
    (Elect(1, 0, 1e300), "float32"),
    (Heartbeat(1, 0, 0, 0.0, tuple(range(256))), "at most 255"),
    (Handoff(1, 0, 2, 70000, 0, b""), "epoch"),
    (Handoff(1, 0, 2, 0, 70000, b""), "transfer_id"),
    (Handoff(1, 0, 2, 0, 0, "text"), "payload"),  # type: ignore[arg-type]
])
def test_unencodable_fields_raise_wire_error_naming_the_field(msg, fragment):
    with pytest.raises(WireError, match=fragment):
        msg.encode()


def test_quantize_criterion_is_what_the_receiver_sees():
    x = 0.1  # not a float32
    q = quantize_criterion(x)
    assert q != x
    assert decode_cluster_message(Elect(1, 0, x).encode()).criterion == q
    with pytest.raises(WireError):
        quantize_criterion(math.nan)
