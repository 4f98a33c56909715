"""Pure VISCA codec: command encoders, a command decoder (for the emulator) and a streaming reply parser.

No I/O here. Byte layouts follow /work/shared/reference/visca.md §1 (Sony EVI-D70, BRC-H700, SRG-X400 command
lists). A packet is header + 1..14 message bytes + FF; no data byte exceeds 0x7F, so FF is always the
terminator and any other byte >= 0x80 can only be a header, which lets the parser resynchronise.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

from camnet.errors import CamnetError

TERMINATOR = 0xFF
BROADCAST = 0x88
MAX_PACKET_BYTES = 16  # header + 14 message bytes + terminator

# Error codes: the byte after `6y` (the low nibble of `6y` is the socket, not part of the code).
ERR_MESSAGE_LENGTH = 0x01
ERR_SYNTAX = 0x02
ERR_BUFFER_FULL = 0x03
ERR_CANCELLED = 0x04
ERR_NO_SOCKET = 0x05
ERR_NOT_EXECUTABLE = 0x41
ERROR_NAMES = {
    ERR_MESSAGE_LENGTH: "message length error",
    ERR_SYNTAX: "syntax error",
    ERR_BUFFER_FULL: "command buffer full",
    ERR_CANCELLED: "command cancelled",
    ERR_NO_SOCKET: "no socket",
    ERR_NOT_EXECUTABLE: "command not executable",
}


class PtzError(CamnetError, RuntimeError):
    """A VISCA head refused or failed a command. ``code``: the VISCA error code (0x02 syntax, ...) or None."""

    def __init__(self, message: str, *, code: int | None = None, socket: int | None = None) -> None:
        self.code = code
        self.socket = socket
        super().__init__(message)


class PtzTimeoutError(PtzError, TimeoutError):
    """No reply (ACK, completion or inquiry answer) arrived in time."""


class PtzProtocolError(PtzError):
    """A reply arrived but does not have the shape the command expects (garbled or truncated)."""


class ViscaEncodeError(CamnetError, ValueError):
    """A value cannot be encoded (out of range for its field)."""


# --------------------------------------------------------------------------------------------------
# Nibbles and headers
# --------------------------------------------------------------------------------------------------


def encode_nibbles(value: int, n: int, *, signed: bool = True) -> bytes:
    """``value`` as ``n`` nibble bytes (0p 0q ...), most significant first; signed: two's complement."""
    bits = 4 * n
    lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
    if not lo <= value <= hi:
        raise ViscaEncodeError(
            f"value {value} does not fit {n} {'signed' if signed else 'unsigned'} nibbles (expected {lo}..{hi})"
        )
    u = value & ((1 << bits) - 1)
    return bytes((u >> (4 * (n - 1 - i))) & 0x0F for i in range(n))


def decode_nibbles(data: bytes, *, signed: bool = True) -> int:
    """Inverse of :func:`encode_nibbles`. Raises PtzProtocolError if a byte is not a nibble (0x00..0x0F)."""
    u = 0
    for b in data:
        if b > 0x0F:
            raise PtzProtocolError(f"expected nibble bytes 00..0F, got {data.hex(' ')}")
        u = (u << 4) | b
    bits = 4 * len(data)
    if signed and bits and u >= 1 << (bits - 1):
        u -= 1 << bits
    return u


def _check_address(address: int) -> int:
    if not 1 <= address <= 7:
        raise ViscaEncodeError(f"camera address must be 1..7, got {address}")
    return 0x80 | address


def reply_header(address: int) -> int:
    """Header of replies from camera ``address``: 0x90 for camera 1 ... 0xF0 for camera 7."""
    return 0x80 | (address << 4)


def _speed(value: int, name: str, lo: int = 0x01, hi: int = 0x18) -> int:
    if not lo <= value <= hi:
        raise ViscaEncodeError(f"{name} must be {lo:#04x}..{hi:#04x}, got {value:#04x}")
    return value


# --------------------------------------------------------------------------------------------------
# Command encoders. `address` is the camera address 1..7.
# --------------------------------------------------------------------------------------------------

PAN_LEFT, PAN_RIGHT, PAN_STOP = 0x01, 0x02, 0x03
TILT_UP, TILT_DOWN, TILT_STOP = 0x01, 0x02, 0x03


def address_set() -> bytes:
    return bytes([BROADCAST, 0x30, 0x01, TERMINATOR])


def if_clear(address: int | None = None) -> bytes:
    """IF_Clear: broadcast (``address=None``, echoed back) or to one camera (answered ``z0 50 FF``)."""
    head = BROADCAST if address is None else _check_address(address)
    return bytes([head, 0x01, 0x00, 0x01, TERMINATOR])


def cancel(address: int, socket: int) -> bytes:
    if socket not in (1, 2):
        raise ViscaEncodeError(f"socket must be 1 or 2, got {socket}")
    return bytes([_check_address(address), 0x20 | socket, TERMINATOR])


def pan_tilt_drive(
    address: int,
    pan_dir: int,
    tilt_dir: int,
    pan_speed: int,
    tilt_speed: int,
    *,
    max_pan_speed: int = 0x18,
    max_tilt_speed: int = 0x17,
) -> bytes:
    """Continuous drive: pan_dir PAN_LEFT/PAN_RIGHT/PAN_STOP, tilt_dir TILT_UP/TILT_DOWN/TILT_STOP."""
    if pan_dir not in (1, 2, 3) or tilt_dir not in (1, 2, 3):
        raise ViscaEncodeError(f"drive directions must be 1..3, got pan {pan_dir}, tilt {tilt_dir}")
    return bytes(
        [
            _check_address(address),
            0x01,
            0x06,
            0x01,
            _speed(pan_speed, "pan speed", hi=max_pan_speed),
            _speed(tilt_speed, "tilt speed", hi=max_tilt_speed),
            pan_dir,
            tilt_dir,
            TERMINATOR,
        ]
    )


def pan_tilt_stop(
    address: int,
    pan_speed: int = 0x01,
    tilt_speed: int = 0x01,
    *,
    max_pan_speed: int = 0x18,
    max_tilt_speed: int = 0x17,
) -> bytes:
    """Pan-tiltDrive Stop. A stop is never refused: its speed bytes are clamped to 01..max (non-zero, as BRC-300
    answers a syntax error to a stop with speed 00, obs-ptz #40)."""
    vv = min(max(pan_speed, 0x01), max_pan_speed)
    ww = min(max(tilt_speed, 0x01), max_tilt_speed)
    return pan_tilt_drive(
        address, PAN_STOP, TILT_STOP, vv, ww, max_pan_speed=max_pan_speed, max_tilt_speed=max_tilt_speed
    )


def _pan_tilt_position(
    op: int,
    address: int,
    pan_units: int,
    tilt_units: int,
    pan_speed: int,
    tilt_speed: int,
    pan_nibbles: int,
    single_speed: bool,
    max_pan_speed: int,
    max_tilt_speed: int,
) -> bytes:
    if pan_nibbles not in (4, 5):
        raise ViscaEncodeError(f"pan_nibbles must be 4 or 5, got {pan_nibbles}")
    vv = _speed(pan_speed, "pan speed", hi=max_pan_speed)
    ww = 0x00 if single_speed else _speed(tilt_speed, "tilt speed", hi=max_tilt_speed)
    return (
        bytes([_check_address(address), 0x01, 0x06, op, vv, ww])
        + encode_nibbles(pan_units, pan_nibbles)
        + encode_nibbles(tilt_units, 4)
        + bytes([TERMINATOR])
    )


def pan_tilt_absolute(
    address: int,
    pan_units: int,
    tilt_units: int,
    pan_speed: int,
    tilt_speed: int,
    *,
    pan_nibbles: int = 4,
    single_speed: bool = False,
    max_pan_speed: int = 0x18,
    max_tilt_speed: int = 0x17,
) -> bytes:
    """AbsolutePosition ``8x 01 06 02 VV WW 0Y.. 0Z.. FF`` (single_speed: ``VV 00``; pan_nibbles 4 or 5)."""
    return _pan_tilt_position(
        0x02,
        address,
        pan_units,
        tilt_units,
        pan_speed,
        tilt_speed,
        pan_nibbles,
        single_speed,
        max_pan_speed,
        max_tilt_speed,
    )


def pan_tilt_relative(
    address: int,
    pan_units: int,
    tilt_units: int,
    pan_speed: int,
    tilt_speed: int,
    *,
    pan_nibbles: int = 4,
    single_speed: bool = False,
    max_pan_speed: int = 0x18,
    max_tilt_speed: int = 0x17,
) -> bytes:
    return _pan_tilt_position(
        0x03,
        address,
        pan_units,
        tilt_units,
        pan_speed,
        tilt_speed,
        pan_nibbles,
        single_speed,
        max_pan_speed,
        max_tilt_speed,
    )


def pan_tilt_home(address: int) -> bytes:
    return bytes([_check_address(address), 0x01, 0x06, 0x04, TERMINATOR])


def pan_tilt_reset(address: int) -> bytes:
    return bytes([_check_address(address), 0x01, 0x06, 0x05, TERMINATOR])


def zoom_stop(address: int) -> bytes:
    return bytes([_check_address(address), 0x01, 0x04, 0x07, 0x00, TERMINATOR])


def zoom_tele(address: int, speed: int | None = None) -> bytes:
    """Tele at standard speed (``speed=None``) or variable speed 0 (slow) .. 7 (fast)."""
    p = 0x02 if speed is None else 0x20 | _speed(speed, "zoom speed", 0, 7)
    return bytes([_check_address(address), 0x01, 0x04, 0x07, p, TERMINATOR])


def zoom_wide(address: int, speed: int | None = None) -> bytes:
    p = 0x03 if speed is None else 0x30 | _speed(speed, "zoom speed", 0, 7)
    return bytes([_check_address(address), 0x01, 0x04, 0x07, p, TERMINATOR])


def zoom_direct(address: int, zoom_units: int) -> bytes:
    return (
        bytes([_check_address(address), 0x01, 0x04, 0x47])
        + encode_nibbles(zoom_units, 4, signed=False)
        + bytes([TERMINATOR])
    )


def focus_stop(address: int) -> bytes:
    return bytes([_check_address(address), 0x01, 0x04, 0x08, 0x00, TERMINATOR])


def focus_far(address: int, speed: int | None = None) -> bytes:
    p = 0x02 if speed is None else 0x20 | _speed(speed, "focus speed", 0, 7)
    return bytes([_check_address(address), 0x01, 0x04, 0x08, p, TERMINATOR])


def focus_near(address: int, speed: int | None = None) -> bytes:
    p = 0x03 if speed is None else 0x30 | _speed(speed, "focus speed", 0, 7)
    return bytes([_check_address(address), 0x01, 0x04, 0x08, p, TERMINATOR])


def focus_direct(address: int, focus_units: int) -> bytes:
    return (
        bytes([_check_address(address), 0x01, 0x04, 0x48])
        + encode_nibbles(focus_units, 4, signed=False)
        + bytes([TERMINATOR])
    )


def focus_auto(address: int) -> bytes:
    return bytes([_check_address(address), 0x01, 0x04, 0x38, 0x02, TERMINATOR])


def focus_manual(address: int) -> bytes:
    return bytes([_check_address(address), 0x01, 0x04, 0x38, 0x03, TERMINATOR])


def focus_one_push(address: int) -> bytes:
    return bytes([_check_address(address), 0x01, 0x04, 0x18, 0x01, TERMINATOR])


def power(address: int, on: bool) -> bytes:
    return bytes([_check_address(address), 0x01, 0x04, 0x00, 0x02 if on else 0x03, TERMINATOR])


def version_inquiry(address: int) -> bytes:
    return bytes([_check_address(address), 0x09, 0x00, 0x02, TERMINATOR])


def power_inquiry(address: int) -> bytes:
    return bytes([_check_address(address), 0x09, 0x04, 0x00, TERMINATOR])


def pan_tilt_position_inquiry(address: int) -> bytes:
    return bytes([_check_address(address), 0x09, 0x06, 0x12, TERMINATOR])


def pan_tilt_max_speed_inquiry(address: int) -> bytes:
    return bytes([_check_address(address), 0x09, 0x06, 0x11, TERMINATOR])


def zoom_position_inquiry(address: int) -> bytes:
    return bytes([_check_address(address), 0x09, 0x04, 0x47, TERMINATOR])


def focus_position_inquiry(address: int) -> bytes:
    return bytes([_check_address(address), 0x09, 0x04, 0x48, TERMINATOR])


def focus_mode_inquiry(address: int) -> bytes:
    return bytes([_check_address(address), 0x09, 0x04, 0x38, TERMINATOR])


# --------------------------------------------------------------------------------------------------
# Replies
# --------------------------------------------------------------------------------------------------


class ReplyKind(Enum):
    ACK = "ack"  # z0 4y FF
    COMPLETION = "completion"  # z0 5y FF (socket 1/2) or z0 50 <data> FF (socket 0: inquiry answer)
    ERROR = "error"  # z0 6y ee FF
    ADDRESS_SET = "address_set"  # 88 30 0w FF
    IF_CLEAR = "if_clear"  # 88 01 00 01 FF (broadcast echo)
    NETWORK_CHANGE = "network_change"  # z0 38 FF
    GARBAGE = "garbage"  # bytes that do not form a reply (kept so callers can count them)


@dataclass(frozen=True)
class Reply:
    kind: ReplyKind
    raw: bytes
    address: int | None = None  # replying camera (1..7), None for broadcast replies and garbage
    socket: int = 0
    data: bytes = b""  # inquiry answer payload (after `z0 50`), or 0w of AddressSet
    error_code: int | None = None

    @property
    def error_name(self) -> str:
        return (
            ERROR_NAMES.get(self.error_code, f"unknown error {self.error_code:#04x}")
            if self.error_code is not None
            else ""
        )

    def __str__(self) -> str:
        extra = f" socket {self.socket}" if self.kind in (ReplyKind.ACK, ReplyKind.COMPLETION, ReplyKind.ERROR) else ""
        err = f" {self.error_name}" if self.kind is ReplyKind.ERROR else ""
        return f"{self.kind.value}{extra}{err} [{self.raw.hex(' ')}]"


def decode_reply(packet: bytes) -> Reply:
    """Decode one complete packet (ending with FF). Anything not a valid reply is a GARBAGE reply."""
    n = len(packet)
    if n < 3 or packet[-1] != TERMINATOR or n > MAX_PACKET_BYTES or any(b > 0x7F for b in packet[1:-1]):
        return Reply(ReplyKind.GARBAGE, packet)
    head, body = packet[0], packet[1:-1]
    if head == BROADCAST:
        if body[:1] == b"\x30" and len(body) == 2:
            return Reply(ReplyKind.ADDRESS_SET, packet, data=body[1:])
        if body == b"\x01\x00\x01":
            return Reply(ReplyKind.IF_CLEAR, packet)
        if body == b"\x38":
            return Reply(ReplyKind.NETWORK_CHANGE, packet)
        return Reply(ReplyKind.GARBAGE, packet)
    if head & 0x8F != 0x80 or not 1 <= (head >> 4) & 0x07 <= 7:
        return Reply(ReplyKind.GARBAGE, packet)
    address = (head >> 4) & 0x07
    b1 = body[0]
    kind_nibble, socket = b1 >> 4, b1 & 0x0F
    if body == b"\x38":
        return Reply(ReplyKind.NETWORK_CHANGE, packet, address=address)
    if kind_nibble == 0x4 and len(body) == 1 and socket in (1, 2):
        return Reply(ReplyKind.ACK, packet, address=address, socket=socket)
    if kind_nibble == 0x5 and (socket == 0 or len(body) == 1) and socket <= 2:
        return Reply(ReplyKind.COMPLETION, packet, address=address, socket=socket, data=body[1:])
    if kind_nibble == 0x6 and len(body) == 2 and socket <= 2:
        return Reply(ReplyKind.ERROR, packet, address=address, socket=socket, error_code=body[1])
    return Reply(ReplyKind.GARBAGE, packet)


@dataclass
class ReplyParser:
    """Streaming reply parser: feed bytes as they arrive (whole packets, one byte at a time, with garbage).

    A header byte (>= 0x80, not FF) in the middle of a packet means the packet before it was truncated: that
    part is emitted as GARBAGE and parsing restarts at the header. Runs of more than 16 bytes without FF are
    garbage too.
    """

    _buf: bytearray = field(default_factory=bytearray)
    garbage_bytes: int = 0

    def feed(self, data: bytes) -> list[Reply]:
        out: list[Reply] = []
        for b in data:
            if b == TERMINATOR:
                self._buf.append(b)
                r = decode_reply(bytes(self._buf))
                self._buf.clear()
                self._emit(r, out)
            elif b & 0x80:
                if self._buf:
                    self._emit(Reply(ReplyKind.GARBAGE, bytes(self._buf)), out)
                    self._buf.clear()
                self._buf.append(b)
            else:
                if not self._buf or len(self._buf) >= MAX_PACKET_BYTES - 1:
                    # a data byte with no header before it, or an over-long packet: drop it as garbage
                    if self._buf:
                        self._emit(Reply(ReplyKind.GARBAGE, bytes(self._buf)), out)
                        self._buf.clear()
                    self.garbage_bytes += 1
                    continue
                self._buf.append(b)
        return out

    def _emit(self, r: Reply, out: list[Reply]) -> None:
        if r.kind is ReplyKind.GARBAGE:
            self.garbage_bytes += len(r.raw)
        out.append(r)

    @property
    def pending(self) -> bytes:
        """Bytes of an unfinished packet held until its FF (or the next header) arrives."""
        return bytes(self._buf)


def split_packets(stream: bytes) -> list[Reply]:
    """Parse a whole byte string at once (convenience for tests and tools)."""
    return ReplyParser().feed(stream)


# --------------------------------------------------------------------------------------------------
# Reply encoders (for the emulator) and payload decoders (for the driver)
# --------------------------------------------------------------------------------------------------


def ack(address: int, socket: int) -> bytes:
    return bytes([reply_header(address), 0x40 | socket, TERMINATOR])


def completion(address: int, socket: int, data: bytes = b"") -> bytes:
    return bytes([reply_header(address), 0x50 | socket]) + data + bytes([TERMINATOR])


def error(address: int, socket: int, code: int) -> bytes:
    return bytes([reply_header(address), 0x60 | socket, code, TERMINATOR])


@dataclass(frozen=True)
class VersionInfo:
    vendor_id: int
    model_id: int
    rom_version: int
    max_socket: int

    def __str__(self) -> str:
        return (
            f"vendor {self.vendor_id:04X} model {self.model_id:04X} ROM {self.rom_version:04X} "
            f"max socket {self.max_socket}"
        )


def encode_version_answer(info: VersionInfo) -> bytes:
    return bytes(
        [
            info.vendor_id >> 8,
            info.vendor_id & 0xFF,
            info.model_id >> 8,
            info.model_id & 0xFF,
            info.rom_version >> 8,
            info.rom_version & 0xFF,
            info.max_socket,
        ]
    )


def decode_version_answer(data: bytes) -> VersionInfo:
    # Version bytes are whole bytes (GG GG HH HH JJ JJ KK); the parser already guarantees each is <= 0x7F.
    if len(data) != 7:
        raise PtzProtocolError(f"version inquiry answer: expected 7 data bytes, got {len(data)} ({data.hex(' ')})")
    return VersionInfo((data[0] << 8) | data[1], (data[2] << 8) | data[3], (data[4] << 8) | data[5], data[6])


def encode_pan_tilt_answer(pan_units: int, tilt_units: int, pan_nibbles: int = 4) -> bytes:
    return encode_nibbles(pan_units, pan_nibbles) + encode_nibbles(tilt_units, 4)


def decode_pan_tilt_answer(data: bytes, pan_nibbles: int = 4) -> tuple[int, int]:
    """(pan_units, tilt_units) from a Pan-tiltPosInq answer: 8 nibbles (4-nibble pan) or 9 (5-nibble pan)."""
    if len(data) != pan_nibbles + 4:
        raise PtzProtocolError(
            f"pan-tilt position answer: expected {pan_nibbles + 4} nibble bytes "
            f"({pan_nibbles}-nibble pan), got {len(data)} ({data.hex(' ')})"
        )
    return decode_nibbles(data[:pan_nibbles]), decode_nibbles(data[pan_nibbles:])


def decode_unsigned4_answer(data: bytes, what: str) -> int:
    if len(data) != 4:
        raise PtzProtocolError(f"{what} answer: expected 4 nibble bytes, got {len(data)} ({data.hex(' ')})")
    return decode_nibbles(data, signed=False)


def decode_one_byte_answer(data: bytes, what: str, allowed: tuple[int, ...]) -> int:
    if len(data) != 1 or data[0] not in allowed:
        raise PtzProtocolError(
            f"{what} answer: expected one byte in {[hex(a) for a in allowed]}, got {data.hex(' ') or 'nothing'}"
        )
    return data[0]


# --------------------------------------------------------------------------------------------------
# Command decoder (the emulator's side)
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Command:
    """A decoded controller packet. ``name`` is one of the names below; ``args`` its fields."""

    name: str
    address: int | None  # 1..7, None for broadcast
    args: dict = field(default_factory=dict)
    inquiry: bool = False


class ViscaSyntaxError(CamnetError, ValueError):
    """The packet is not a command this codec knows, or has illegal parameters (a camera answers 60 02)."""


def _nib(data: bytes, signed: bool = True) -> int:
    try:
        return decode_nibbles(data, signed=signed)
    except PtzProtocolError as e:
        raise ViscaSyntaxError(str(e)) from None


def decode_command(packet: bytes, *, pan_nibbles: int = 4, single_speed: bool = False) -> Command:
    """Decode one controller packet (ending in FF). Raises ViscaSyntaxError for unknown/illegal packets."""
    if len(packet) < 3 or packet[-1] != TERMINATOR:
        raise ViscaSyntaxError(f"not a packet: {packet.hex(' ')}")
    head, body = packet[0], packet[1:-1]
    if head == BROADCAST:
        if len(body) == 2 and body[0] == 0x30 and 1 <= body[1] <= 7:
            return Command("address_set", None, {"first": body[1]})
        if body == b"\x01\x00\x01":
            return Command("if_clear", None)
        raise ViscaSyntaxError(f"unknown broadcast {packet.hex(' ')}")
    if head & 0xF8 != 0x80 or not 1 <= head & 0x07 <= 7:
        raise ViscaSyntaxError(f"bad header {head:#04x}")
    a = head & 0x07
    if len(body) == 1 and body[0] & 0xF0 == 0x20:
        return Command("cancel", a, {"socket": body[0] & 0x0F})
    b = bytes(body)
    if b == b"\x01\x00\x01":
        return Command("if_clear", a)
    if b[:1] == b"\x09":
        inq = {
            b"\x09\x00\x02": "version_inq",
            b"\x09\x04\x00": "power_inq",
            b"\x09\x06\x12": "pan_tilt_pos_inq",
            b"\x09\x06\x11": "pan_tilt_max_speed_inq",
            b"\x09\x04\x47": "zoom_pos_inq",
            b"\x09\x04\x48": "focus_pos_inq",
            b"\x09\x04\x38": "focus_mode_inq",
        }.get(b)
        if inq is None:
            raise ViscaSyntaxError(f"unknown inquiry {packet.hex(' ')}")
        return Command(inq, a, inquiry=True)
    if b[:2] == b"\x01\x06":
        op, rest = b[2:3], b[3:]
        if op == b"\x01" and len(rest) == 4:
            vv, ww, pd, td = rest
            if pd not in (1, 2, 3) or td not in (1, 2, 3):
                raise ViscaSyntaxError(f"drive directions {pd:02x} {td:02x} not in 01..03")
            return Command("pan_tilt_drive", a, {"pan_speed": vv, "tilt_speed": ww, "pan_dir": pd, "tilt_dir": td})
        if op in (b"\x02", b"\x03"):
            name = "pan_tilt_absolute" if op == b"\x02" else "pan_tilt_relative"
            if len(rest) != 2 + pan_nibbles + 4:
                raise ViscaSyntaxError(
                    f"{name}: expected {2 + pan_nibbles + 4} parameter bytes "
                    f"({pan_nibbles}-nibble pan), got {len(rest)}"
                )
            vv, ww = rest[0], rest[1]
            if single_speed and ww != 0:
                raise ViscaSyntaxError(f"{name}: this model takes one speed byte (VV 00), got WW={ww:02x}")
            return Command(
                name,
                a,
                {
                    "pan_speed": vv,
                    "tilt_speed": vv if single_speed else ww,
                    "pan_units": _nib(rest[2 : 2 + pan_nibbles]),
                    "tilt_units": _nib(rest[2 + pan_nibbles :]),
                },
            )
        if op == b"\x04" and not rest:
            return Command("pan_tilt_home", a)
        if op == b"\x05" and not rest:
            return Command("pan_tilt_reset", a)
        raise ViscaSyntaxError(f"unknown pan-tilt command {packet.hex(' ')}")
    if b[:2] == b"\x01\x04":
        op, rest = b[2:3], b[3:]
        if op == b"\x00" and rest in (b"\x02", b"\x03"):
            return Command("power", a, {"on": rest == b"\x02"})
        if op in (b"\x07", b"\x08") and len(rest) == 1:
            what, p = ("zoom" if op == b"\x07" else "focus"), rest[0]
            if p == 0x00:
                return Command(f"{what}_stop", a)
            # standard speed: tele/far = 02, wide/near = 03; variable: 2p / 3p with p = 0..7
            if p in (0x02, 0x03):
                return Command(f"{what}_drive", a, {"dir": +1 if p == 0x02 else -1, "speed": None})
            if p & 0xF0 in (0x20, 0x30) and p & 0x0F <= 7:
                return Command(f"{what}_drive", a, {"dir": +1 if p & 0xF0 == 0x20 else -1, "speed": p & 0x0F})
            raise ViscaSyntaxError(f"{what} parameter {p:02x} not in 00, 02, 03, 2p, 3p (p = 0..7)")
        if op in (b"\x47", b"\x48") and len(rest) == 4:
            return Command("zoom_direct" if op == b"\x47" else "focus_direct", a, {"units": _nib(rest, signed=False)})
        if op == b"\x38" and rest in (b"\x02", b"\x03", b"\x10"):
            return Command("focus_mode", a, {"mode": {2: "auto", 3: "manual", 0x10: "toggle"}[rest[0]]})
        if op == b"\x18" and rest in (b"\x01", b"\x02"):
            return Command("focus_one_push" if rest == b"\x01" else "focus_infinity", a)
        raise ViscaSyntaxError(f"unknown camera command {packet.hex(' ')}")
    raise ViscaSyntaxError(f"unknown command {packet.hex(' ')}")


# --------------------------------------------------------------------------------------------------
# Sony VISCA over IP (UDP 52381): an 8-byte header before each message (visca.md §1.7)
# --------------------------------------------------------------------------------------------------

IP_TYPE_COMMAND = 0x0100
IP_TYPE_INQUIRY = 0x0110
IP_TYPE_REPLY = 0x0111
IP_TYPE_DEVICE_SETTING = 0x0120
IP_TYPE_CONTROL = 0x0200
IP_TYPE_CONTROL_REPLY = 0x0201


def ip_wrap(payload_type: int, seq: int, payload: bytes) -> bytes:
    """Header (payload type 2 B, payload length 2 B, sequence number 4 B, big-endian) + payload."""
    return (
        bytes([payload_type >> 8, payload_type & 0xFF, 0, len(payload)])
        + (seq & 0xFFFFFFFF).to_bytes(4, "big")
        + payload
    )


def ip_unwrap(datagram: bytes) -> tuple[int, int, bytes] | None:
    """(payload type, sequence number, payload), or None if the header is malformed (length 1..16)."""
    if len(datagram) < 8:
        return None
    ptype = int.from_bytes(datagram[0:2], "big")
    n = int.from_bytes(datagram[2:4], "big")
    seq = int.from_bytes(datagram[4:8], "big")
    payload = datagram[8:]
    if n != len(payload) or not 1 <= n <= 16:
        return None
    return ptype, seq, payload
