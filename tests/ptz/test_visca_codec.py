"""The pure VISCA codec: byte-exact commands (visca.md §1), nibbles, reply decoding, the streaming parser."""

from __future__ import annotations

import pytest
from camnet.drivers.ptz import codec
from camnet.drivers.ptz.codec import ReplyKind, ReplyParser
from hypothesis import given, settings
from hypothesis import strategies as st


def h(s: str) -> bytes:
    return bytes.fromhex(s)


# --- commands: byte-exact against the reference tables ------------------------------------------------------
@pytest.mark.parametrize(
    "packet,expected",
    [
        (codec.address_set(), "88 30 01 FF"),
        (codec.if_clear(None), "88 01 00 01 FF"),
        (codec.if_clear(1), "81 01 00 01 FF"),
        (codec.cancel(1, 2), "81 22 FF"),
        (codec.pan_tilt_drive(1, codec.PAN_STOP, codec.TILT_UP, 0x05, 0x06), "81 01 06 01 05 06 03 01 FF"),
        (codec.pan_tilt_drive(1, codec.PAN_STOP, codec.TILT_DOWN, 0x05, 0x06), "81 01 06 01 05 06 03 02 FF"),
        (codec.pan_tilt_drive(1, codec.PAN_LEFT, codec.TILT_STOP, 0x18, 0x14), "81 01 06 01 18 14 01 03 FF"),
        (codec.pan_tilt_drive(1, codec.PAN_RIGHT, codec.TILT_STOP, 0x18, 0x14), "81 01 06 01 18 14 02 03 FF"),
        (codec.pan_tilt_drive(2, codec.PAN_LEFT, codec.TILT_UP, 1, 1), "82 01 06 01 01 01 01 01 FF"),
        (codec.pan_tilt_drive(1, codec.PAN_RIGHT, codec.TILT_DOWN, 1, 1), "81 01 06 01 01 01 02 02 FF"),
        (codec.pan_tilt_stop(1, 0x18, 0x14), "81 01 06 01 18 14 03 03 FF"),
        # the observed libvisca trace for set_pantilt_absolute_position 5 6 -100 300 (visca.md §5.2)
        (codec.pan_tilt_absolute(1, -100, 300, 5, 6), "81 01 06 02 05 06 0F 0F 09 0C 00 01 02 0C FF"),
        (codec.pan_tilt_relative(1, -100, 300, 5, 6), "81 01 06 03 05 06 0F 0F 09 0C 00 01 02 0C FF"),
        (
            codec.pan_tilt_absolute(1, -100, 300, 5, 6, single_speed=True),
            "81 01 06 02 05 00 0F 0F 09 0C 00 01 02 0C FF",
        ),
        (
            codec.pan_tilt_absolute(1, 0x08A58, -6250, 0x18, 0, pan_nibbles=5, single_speed=True),
            "81 01 06 02 18 00 00 08 0A 05 08 0E 07 09 06 FF",
        ),
        (
            codec.pan_tilt_relative(1, -35416, 0x493D, 1, 0, pan_nibbles=5, single_speed=True),
            "81 01 06 03 01 00 0F 07 05 0A 08 04 09 03 0D FF",
        ),
        (codec.pan_tilt_home(1), "81 01 06 04 FF"),
        (codec.pan_tilt_reset(1), "81 01 06 05 FF"),
        (codec.zoom_stop(1), "81 01 04 07 00 FF"),
        (codec.zoom_tele(1), "81 01 04 07 02 FF"),
        (codec.zoom_wide(1), "81 01 04 07 03 FF"),
        (codec.zoom_tele(1, 0), "81 01 04 07 20 FF"),
        (codec.zoom_wide(1, 7), "81 01 04 07 37 FF"),
        (codec.zoom_direct(1, 0x4000), "81 01 04 47 04 00 00 00 FF"),
        (codec.zoom_direct(1, 0x7AC0), "81 01 04 47 07 0A 0C 00 FF"),
        (codec.focus_stop(1), "81 01 04 08 00 FF"),
        (codec.focus_far(1), "81 01 04 08 02 FF"),
        (codec.focus_near(1), "81 01 04 08 03 FF"),
        (codec.focus_far(1, 3), "81 01 04 08 23 FF"),
        (codec.focus_near(1, 3), "81 01 04 08 33 FF"),
        (codec.focus_direct(1, 0xC000), "81 01 04 48 0C 00 00 00 FF"),
        (codec.focus_auto(1), "81 01 04 38 02 FF"),
        (codec.focus_manual(1), "81 01 04 38 03 FF"),
        (codec.focus_one_push(1), "81 01 04 18 01 FF"),
        (codec.power(1, True), "81 01 04 00 02 FF"),
        (codec.power(1, False), "81 01 04 00 03 FF"),
        (codec.version_inquiry(1), "81 09 00 02 FF"),
        (codec.power_inquiry(1), "81 09 04 00 FF"),
        (codec.pan_tilt_position_inquiry(1), "81 09 06 12 FF"),
        (codec.pan_tilt_max_speed_inquiry(1), "81 09 06 11 FF"),
        (codec.zoom_position_inquiry(7), "87 09 04 47 FF"),
        (codec.focus_position_inquiry(1), "81 09 04 48 FF"),
        (codec.focus_mode_inquiry(1), "81 09 04 38 FF"),
    ],
)
def test_command_bytes_match_the_reference(packet, expected):
    assert packet == h(expected)


def test_signed_nibbles_are_twos_complement():
    assert codec.encode_nibbles(-100, 4) == h("0F 0F 09 0C")
    assert codec.decode_nibbles(h("0F 0F 09 0C")) == -100
    assert codec.decode_nibbles(h("0F 07 02 05")) == -2267  # EVI-D70 pan limit F725h = -170 deg
    assert codec.decode_nibbles(h("0F 07 05 0A 08")) == -35416  # BRC-H700 right end F75A8h (5 nibbles)
    assert codec.decode_nibbles(h("0F 0F 09 0C"), signed=False) == 65436


@given(
    st.integers(4, 5).flatmap(lambda n: st.tuples(st.just(n), st.integers(-(1 << (4 * n - 1)), (1 << (4 * n - 1)) - 1)))
)
def test_nibbles_round_trip(n_value):
    n, v = n_value
    b = codec.encode_nibbles(v, n)
    assert len(b) == n and all(x <= 0x0F for x in b)
    assert codec.decode_nibbles(b) == v


def test_encode_rejects_out_of_range_values():
    with pytest.raises(codec.ViscaEncodeError, match="4 signed nibbles"):
        codec.encode_nibbles(40000, 4)
    with pytest.raises(codec.ViscaEncodeError, match="address"):
        codec.version_inquiry(8)
    with pytest.raises(codec.ViscaEncodeError, match="zoom speed"):
        codec.zoom_tele(1, 8)
    with pytest.raises(codec.ViscaEncodeError, match="pan speed"):
        codec.pan_tilt_absolute(1, 0, 0, 0x19, 1)


def test_the_stop_encoder_clamps_speed_bytes_instead_of_refusing():
    assert codec.pan_tilt_stop(1, 0x00, 0x30) == h("81 01 06 01 01 17 03 03 FF")
    assert codec.pan_tilt_stop(1, 0x20, 0x20, max_pan_speed=0x18, max_tilt_speed=0x14) == h(
        "81 01 06 01 18 14 03 03 FF"
    )


ALL_COMMANDS = [
    (
        codec.pan_tilt_absolute(1, -2267, 1200, 0x18, 0x17),
        "pan_tilt_absolute",
        {"pan_units": -2267, "tilt_units": 1200, "pan_speed": 0x18, "tilt_speed": 0x17},
    ),
    (codec.pan_tilt_relative(3, 5, -7, 1, 2), "pan_tilt_relative", {"pan_units": 5, "tilt_units": -7}),
    (codec.pan_tilt_drive(1, 1, 2, 3, 4), "pan_tilt_drive", {"pan_dir": 1, "tilt_dir": 2, "pan_speed": 3}),
    (codec.zoom_direct(1, 0x1234), "zoom_direct", {"units": 0x1234}),
    (codec.zoom_tele(1, 5), "zoom_drive", {"dir": 1, "speed": 5}),
    (codec.zoom_wide(1), "zoom_drive", {"dir": -1, "speed": None}),
    (codec.focus_direct(1, 0xC000), "focus_direct", {"units": 0xC000}),
    (codec.cancel(1, 1), "cancel", {"socket": 1}),
    (codec.address_set(), "address_set", {"first": 1}),
    (codec.power(1, False), "power", {"on": False}),
    (codec.focus_manual(1), "focus_mode", {"mode": "manual"}),
]


@pytest.mark.parametrize("packet,name,args", ALL_COMMANDS)
def test_decode_command_inverts_the_encoders(packet, name, args):
    cmd = codec.decode_command(packet)
    assert cmd.name == name
    for k, v in args.items():
        assert cmd.args[k] == v


def test_decode_command_5_nibble_and_syntax_errors():
    pkt = codec.pan_tilt_absolute(1, -35416, 18749, 0x18, 0, pan_nibbles=5, single_speed=True)
    cmd = codec.decode_command(pkt, pan_nibbles=5, single_speed=True)
    assert (cmd.args["pan_units"], cmd.args["tilt_units"]) == (-35416, 18749)
    with pytest.raises(codec.ViscaSyntaxError, match="5-nibble"):
        codec.decode_command(codec.pan_tilt_absolute(1, 0, 0, 1, 1), pan_nibbles=5)
    with pytest.raises(codec.ViscaSyntaxError, match="unknown"):
        codec.decode_command(h("81 01 7F 01 FF"))
    with pytest.raises(codec.ViscaSyntaxError, match="nibble"):
        codec.decode_command(h("81 01 04 47 10 00 00 00 FF"))


# --- replies ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "raw,kind,socket,code",
    [
        ("90 41 FF", ReplyKind.ACK, 1, None),
        ("90 42 FF", ReplyKind.ACK, 2, None),
        ("90 51 FF", ReplyKind.COMPLETION, 1, None),
        ("90 52 FF", ReplyKind.COMPLETION, 2, None),
        ("90 60 01 FF", ReplyKind.ERROR, 0, codec.ERR_MESSAGE_LENGTH),
        ("90 60 02 FF", ReplyKind.ERROR, 0, codec.ERR_SYNTAX),
        ("90 60 03 FF", ReplyKind.ERROR, 0, codec.ERR_BUFFER_FULL),
        ("90 61 04 FF", ReplyKind.ERROR, 1, codec.ERR_CANCELLED),
        ("90 62 04 FF", ReplyKind.ERROR, 2, codec.ERR_CANCELLED),
        ("90 62 05 FF", ReplyKind.ERROR, 2, codec.ERR_NO_SOCKET),
        ("90 61 41 FF", ReplyKind.ERROR, 1, codec.ERR_NOT_EXECUTABLE),
        ("90 62 41 FF", ReplyKind.ERROR, 2, codec.ERR_NOT_EXECUTABLE),
        ("F0 61 41 FF", ReplyKind.ERROR, 1, codec.ERR_NOT_EXECUTABLE),  # camera 7
    ],
)
def test_every_reply_and_error_decodes_with_its_socket(raw, kind, socket, code):
    r = codec.decode_reply(h(raw))
    assert (r.kind, r.socket, r.error_code) == (kind, socket, code)
    assert r.address == (h(raw)[0] >> 4) - 8


def test_0x62_is_socket_2_not_syntax_error():
    r = codec.decode_reply(h("90 62 41 FF"))
    assert r.socket == 2 and r.error_code == codec.ERR_NOT_EXECUTABLE and r.error_name == "command not executable"


def test_broadcast_and_inquiry_replies():
    assert codec.decode_reply(h("88 30 02 FF")).kind is ReplyKind.ADDRESS_SET
    assert codec.decode_reply(h("88 30 02 FF")).data == b"\x02"
    assert codec.decode_reply(h("88 01 00 01 FF")).kind is ReplyKind.IF_CLEAR
    assert codec.decode_reply(h("90 38 FF")).kind is ReplyKind.NETWORK_CHANGE
    r = codec.decode_reply(h("90 50 0F 0F 09 0C 00 01 02 0C FF"))
    assert r.kind is ReplyKind.COMPLETION and r.socket == 0
    assert codec.decode_pan_tilt_answer(r.data) == (-100, 300)
    r5 = codec.decode_reply(h("90 50 0F 07 05 0A 08 04 09 03 0D FF"))
    assert codec.decode_pan_tilt_answer(r5.data, pan_nibbles=5) == (-35416, 18749)
    v = codec.decode_version_answer(codec.decode_reply(h("90 50 00 20 04 0E 01 00 02 FF")).data)
    assert (v.vendor_id, v.model_id, v.rom_version, v.max_socket) == (0x20, 0x040E, 0x0100, 2)
    with pytest.raises(codec.PtzProtocolError, match="expected 9"):
        codec.decode_pan_tilt_answer(r.data, pan_nibbles=5)  # a 4-nibble answer read as 5-nibble


# --- the streaming parser -----------------------------------------------------------------------------------
REPLIES = [
    "90 41 FF",
    "90 42 FF",
    "90 50 0F 0F 09 0C 00 01 02 0C FF",
    "90 52 FF",
    "90 60 03 FF",
    "90 51 FF",
    "90 61 04 FF",
    "88 30 02 FF",
    "90 50 02 FF",
    "90 50 00 20 04 0E 01 00 02 FF",
    "A0 62 41 FF",
    "90 50 01 02 03 04 FF",
    "88 01 00 01 FF",
    "90 50 FF",
]


def _kinds(rs):
    return [(r.kind, r.raw) for r in rs if r.kind is not ReplyKind.GARBAGE]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.sampled_from(REPLIES), min_size=1, max_size=20), st.data())
def test_parser_whole_bytewise_chunked_and_trailing_garbage_agree(seq, data):
    stream = b"".join(h(s) for s in seq)
    whole = codec.split_packets(stream)
    assert [r.raw for r in whole] == [h(s) for s in seq]
    assert all(r.kind is not ReplyKind.GARBAGE for r in whole)
    p = ReplyParser()
    bytewise = [r for b in stream for r in p.feed(bytes([b]))]
    assert bytewise == whole
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=8)))
    p = ReplyParser()
    chunked = [r for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True) for r in p.feed(stream[a:b])]
    assert chunked == whole
    tail = data.draw(st.binary(min_size=1, max_size=12).filter(lambda b: 0xFF not in b))
    p = ReplyParser()
    with_garbage = p.feed(stream + tail)
    assert _kinds(with_garbage) == _kinds(whole)  # trailing bytes without FF never become a reply
    assert p.pending or p.garbage_bytes  # ... and are held or counted, not lost silently


def test_parser_survives_garbage_and_truncation_between_replies():
    stream = (
        h("00 12 7F")
        + h("90 41 FF")
        + h("90 50 0F 0F")
        + h("90 51 FF")
        + h("33 FF")
        + h("90 42 FF")
        + h("90 01 02 03 04 05 06 07 08 09 0A 0B 0C 0D 0E 0F 10 FF")
        + h("90 52 FF")
    )
    p = ReplyParser()
    out = p.feed(stream)
    assert _kinds(out) == [
        (ReplyKind.ACK, h("90 41 FF")),
        (ReplyKind.COMPLETION, h("90 51 FF")),
        (ReplyKind.ACK, h("90 42 FF")),
        (ReplyKind.COMPLETION, h("90 52 FF")),
    ]
    garbage = [r.raw for r in out if r.kind is ReplyKind.GARBAGE]
    assert h("90 50 0F 0F") in garbage  # truncated answer cut off by the next header
    assert p.garbage_bytes >= 3 + 4 + 2 + 18


def test_interleaved_sockets_keep_their_pairing():
    # PTZOptics-style interleave (visca.md §1.6): ACK(1), ACK(2), Completion(2), Completion(1)
    rs = codec.split_packets(h("90 41 FF 90 42 FF 90 52 FF 90 51 FF"))
    assert [(r.kind.value, r.socket) for r in rs] == [
        ("ack", 1),
        ("ack", 2),
        ("completion", 2),
        ("completion", 1),
    ]
