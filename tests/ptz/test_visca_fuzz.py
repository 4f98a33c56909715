"""Property tests of every VISCA parser: the reply stream parser, the reply and command decoders, the answer
decoders, and the VISCA-over-IP header parser and port. Arbitrary, truncated and concatenated input gives a
Reply (GARBAGE counted), a camnet error or a counted drop; never another exception, a hang, or a parser that
stays out of step (a valid packet after garbage still parses)."""

from __future__ import annotations

import contextlib
import itertools
import select
import socket

import pytest
import serial
from camnet.drivers.ptz import codec
from camnet.drivers.ptz.codec import PtzProtocolError, ReplyKind, ReplyParser, ViscaSyntaxError
from camnet.drivers.ptz.emulator import ViscaCameraModel
from camnet.drivers.ptz.profiles import load_profile
from hypothesis import given, settings
from hypothesis import strategies as st

FUZZ = settings(max_examples=150, deadline=None)

VALID_REPLIES = [
    bytes.fromhex(s)
    for s in (
        "90 41 FF",
        "90 52 FF",
        "90 60 02 FF",
        "A0 61 41 FF",
        "88 30 02 FF",
        "88 01 00 01 FF",
        "90 50 FF",
        "90 50 02 FF",
        "90 38 FF",
        "90 50 0F 0F 09 0C 00 01 02 0C FF",
        "90 50 00 20 04 0E 01 00 02 FF",
    )
]
valid_reply = st.sampled_from(VALID_REPLIES)
# pieces of a line: whole replies, replies cut short, and arbitrary bytes (headers, nibbles, FF, anything)
piece = st.one_of(
    valid_reply,
    valid_reply.flatmap(lambda r: st.integers(1, len(r) - 1).map(lambda k: r[:k])),
    st.binary(max_size=24),
)
stream = st.lists(piece, max_size=12).map(b"".join)


def _feed_in_chunks(p: ReplyParser, data: bytes, cuts: list[int]) -> list[codec.Reply]:
    bounds = [0, *sorted(c % (len(data) + 1) for c in cuts), len(data)]
    return [r for a, b in itertools.pairwise(bounds) for r in p.feed(data[a:b])]


@FUZZ
@given(stream, st.lists(st.integers(0, 10_000), max_size=6), valid_reply)
def test_reply_parser_accounts_for_every_byte_and_parses_a_valid_reply_after_any_input(data, cuts, reply):
    p = ReplyParser()
    out = _feed_in_chunks(p, data, cuts)
    assert all(isinstance(r, codec.Reply) for r in out)
    replies = [r for r in out if r.kind is not ReplyKind.GARBAGE]
    # nothing lost silently: each byte is in a reply, counted as garbage, or held for its FF
    assert sum(len(r.raw) for r in replies) + p.garbage_bytes + len(p.pending) == len(data)
    assert all(codec.decode_reply(r.raw) == r and r.raw[-1] == codec.TERMINATOR for r in replies)
    whole = ReplyParser()
    assert whole.feed(data) == out  # chunking never changes the result
    after = p.feed(reply)
    assert after[-1].raw == reply and after[-1].kind is not ReplyKind.GARBAGE


@FUZZ
@given(st.binary(max_size=20))
def test_decode_reply_gives_a_reply_for_any_bytes(packet):
    r = codec.decode_reply(packet)
    assert isinstance(r.kind, ReplyKind) and r.raw == packet
    assert str(r)  # printable in an error message, unknown error codes included
    if r.kind is not ReplyKind.GARBAGE:
        assert 3 <= len(packet) <= codec.MAX_PACKET_BYTES and packet[-1] == codec.TERMINATOR


@FUZZ
@given(st.binary(max_size=12))
def test_answer_decoders_give_a_value_or_a_protocol_error(data):
    decoders = [
        codec.decode_version_answer,
        lambda d: codec.decode_pan_tilt_answer(d, 4),
        lambda d: codec.decode_pan_tilt_answer(d, 5),
        lambda d: codec.decode_unsigned4_answer(d, "zoom position"),
        lambda d: codec.decode_one_byte_answer(d, "power", (0x02, 0x03)),
    ]
    for decode in decoders:
        with contextlib.suppress(PtzProtocolError):
            decode(data)


# controller packets: a header, often a known command prefix, then anything, then FF
command_packet = st.builds(
    lambda head, prefix, body: bytes([head]) + prefix + body + b"\xff",
    st.one_of(st.sampled_from([0x81, 0x88]), st.integers(0, 0xFE)),
    st.sampled_from(
        [
            b"",
            b"\x01\x06\x01",
            b"\x01\x06\x02",
            b"\x01\x06\x03",
            b"\x01\x04\x07",
            b"\x01\x04\x47",
            b"\x01\x04\x38",
            b"\x09\x06",
            b"\x09\x04",
            b"\x30",
            b"\x01\x00\x01",
            b"\x21",
        ]
    ),
    st.binary(max_size=14),
)


@FUZZ
@given(command_packet, st.integers(4, 5), st.booleans())
def test_decode_command_gives_a_command_or_a_syntax_error(packet, pan_nibbles, single_speed):
    try:
        cmd = codec.decode_command(packet, pan_nibbles=pan_nibbles, single_speed=single_speed)
    except ViscaSyntaxError:
        return
    assert isinstance(cmd, codec.Command) and (cmd.address is None or 1 <= cmd.address <= 7)


@FUZZ
@given(
    st.lists(st.one_of(command_packet, st.binary(max_size=20)), max_size=8), st.sampled_from(["evi-d70", "brc-h700"])
)
def test_the_emulated_camera_answers_any_packets_with_valid_replies_and_stays_in_step(packets, model):
    cam = ViscaCameraModel(load_profile(model))
    t_s = 0.0
    for packet in packets:
        t_s += 0.01
        for _, reply in cam.handle(packet, t_s):
            assert codec.decode_reply(reply).kind is not ReplyKind.GARBAGE, (packet.hex(" "), reply.hex(" "))
    answers = cam.handle(codec.version_inquiry(cam.address), t_s + 0.01)
    version = [codec.decode_reply(r) for _, r in answers if codec.decode_reply(r).socket == 0]
    assert [len(r.data) for r in version if r.kind is ReplyKind.COMPLETION][-1:] == [7]


# --- VISCA over IP ---------------------------------------------------------------------------------------------
@FUZZ
@given(st.binary(max_size=40))
def test_ip_header_parser_gives_none_or_a_consistent_message(datagram):
    msg = codec.ip_unwrap(datagram)
    if msg is not None:
        ptype, seq, payload = msg
        assert 1 <= len(payload) <= 16 and codec.ip_wrap(ptype, seq, payload) == datagram


@FUZZ
@given(
    st.sampled_from([codec.IP_TYPE_COMMAND, codec.IP_TYPE_INQUIRY, codec.IP_TYPE_REPLY, codec.IP_TYPE_CONTROL]),
    st.integers(0, 0xFFFFFFFF),
    st.binary(min_size=1, max_size=16),
    st.binary(min_size=1, max_size=16),
)
def test_ip_header_parser_round_trips_and_refuses_truncated_or_concatenated_datagrams(ptype, seq, payload, other):
    dgram = codec.ip_wrap(ptype, seq, payload)
    assert codec.ip_unwrap(dgram) == (ptype, seq, payload)
    assert all(codec.ip_unwrap(dgram[:k]) is None for k in range(len(dgram)))
    assert codec.ip_unwrap(dgram + codec.ip_wrap(ptype, seq + 1, other)) is None


@pytest.fixture(scope="module")
def viscaip_line():
    """A viscaip:// port and a fake camera's UDP socket connected to it (module scope: shared by examples)."""
    if "camnet.drivers.ptz" not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append("camnet.drivers.ptz")  # as ViscaPtz registers viscaip://
    cam = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    cam.bind(("127.0.0.1", 0))
    port = serial.serial_for_url(f"viscaip://127.0.0.1:{cam.getsockname()[1]}?reset=0", timeout=0.2)
    cam.connect(port._sock.getsockname())
    try:
        yield port, cam
    finally:
        port.close()
        cam.close()


@settings(max_examples=40, deadline=None)
@given(st.lists(st.binary(max_size=30), min_size=1, max_size=5), valid_reply)
def test_viscaip_port_drops_and_counts_malformed_datagrams_and_reads_the_next_reply(viscaip_line, junk, reply):
    port, cam = viscaip_line
    port.reset_input_buffer()
    dropped0 = port.dropped_datagrams
    malformed = [d for d in junk if codec.ip_unwrap(d) is None]
    for d in malformed:
        cam.send(d)
    cam.send(codec.ip_wrap(codec.IP_TYPE_REPLY, 1, reply))
    assert port.read(len(reply)) == reply
    assert port.dropped_datagrams - dropped0 == len(malformed)
    assert not select.select([cam], [], [], 0)[0]  # the port sent nothing back
