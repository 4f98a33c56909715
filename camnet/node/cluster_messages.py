"""Messages of the event-driven clustering protocol and their compact binary encoding.

Every message is a frozen dataclass with ``encode() -> bytes``, ``decode(bytes)`` (classmethod),
``size_bits`` and a ``TYPE_ID`` in 0x20–0x2F. ``MESSAGE_TYPES`` maps type id → class so the wire
codec (``camnet/wire.py``) can register them; ``decode_cluster_message`` dispatches on the first byte.

Layout (little-endian like camnet/wire.py, no padding; docs/clustering.md has the tables):
every message starts with the same 4-byte header ``type_id:u8, target_id:u8, src_id:u16``, followed
by the type's own fields. ``encode()`` includes the header, so a frame is self-describing.
For ``camnet.wire.register`` (which writes ``[version][type id]`` itself) the classes also have
``pack_body()`` = ``encode()[1:]`` and ``unpack_body(body)``.

Criteria travel as float32: ``quantize_criterion`` rounds a value the same way, so a node compares
its own criterion with its neighbours' at the precision they see (election ranks stay consistent).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from typing import ClassVar

from camnet.errors import WireError

_HEADER = struct.Struct("<BBH")  # type_id, target_id, src_id
HEADER_BYTES = _HEADER.size

MAX_NODE_ID = 0xFFFF
MAX_TARGET_ID = 0xFF
MAX_EPOCH = 0xFFFF
MAX_MEMBERS_LISTED = 0xFF
MAX_PAYLOAD_BYTES = 0xFFFFFFFF

_F32 = struct.Struct("<f")


def quantize_criterion(value: float) -> float:
    """Round ``value`` to float32 as it is sent; raises WireError for NaN or a value float32 cannot hold."""
    if not math.isfinite(value):
        raise WireError(f"criterion must be a finite number, got {value!r}")
    try:
        return _F32.unpack(_F32.pack(value))[0]
    except (OverflowError, struct.error) as exc:
        raise WireError(f"criterion {value!r} does not fit in float32") from exc


def _check_range(name: str, value: int, hi: int, cls_name: str) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value <= hi:
        raise WireError(f"{cls_name}.{name}: expected an integer in 0..{hi}, got {value!r}")


@dataclass(frozen=True)
class ClusterMessage:
    """Base of all clustering messages: who sent it and for which target (wand)."""

    TYPE_ID: ClassVar[int] = -1
    NAME: ClassVar[str] = "?"
    BROADCAST: ClassVar[bool] = True  # how the protocol sends it (unicast types carry dst_id)
    _BODY: ClassVar[struct.Struct] = struct.Struct("<")

    src_id: int
    target_id: int

    # ---- fixed-layout body (override _body_values/_from_values for variable parts)
    def _body_values(self) -> tuple:
        return ()

    @classmethod
    def _from_values(cls, src_id: int, target_id: int, values: tuple, rest: bytes) -> ClusterMessage:
        if rest:
            raise WireError(f"{cls.NAME} (0x{cls.TYPE_ID:02X}): {len(rest)} trailing byte(s) after the body")
        return cls(src_id, target_id, *values)

    def _tail(self) -> bytes:
        return b""

    def _validate(self) -> None:
        _check_range("src_id", self.src_id, MAX_NODE_ID, self.NAME)
        _check_range("target_id", self.target_id, MAX_TARGET_ID, self.NAME)

    def encode(self) -> bytes:
        """The whole frame: header, fixed body, variable tail."""
        self._validate()
        try:
            body = self._BODY.pack(*self._body_values())
        except (struct.error, OverflowError) as exc:
            raise WireError(f"{self.NAME}: cannot encode {self!r} (float32 or integer range): {exc}") from exc
        return _HEADER.pack(self.TYPE_ID, self.target_id, self.src_id) + body + self._tail()

    @classmethod
    def decode(cls, data: bytes) -> ClusterMessage:
        """Parse a frame made by ``encode``; raises WireError naming the type and the problem."""
        data = bytes(data)
        if cls is ClusterMessage:
            return decode_cluster_message(data)
        need = HEADER_BYTES + cls._BODY.size
        if len(data) < need:
            raise WireError(f"{cls.NAME} (0x{cls.TYPE_ID:02X}): expected at least {need} bytes, "
                            f"got {len(data)}")
        type_id, target_id, src_id = _HEADER.unpack_from(data, 0)
        if type_id != cls.TYPE_ID:
            raise WireError(f"{cls.NAME}: expected type id 0x{cls.TYPE_ID:02X}, got 0x{type_id:02X}")
        values = cls._BODY.unpack_from(data, HEADER_BYTES)
        msg = cls._from_values(src_id, target_id, values, data[need:])
        msg._validate()
        return msg

    def pack_body(self) -> bytes:
        """Everything after the type byte (for camnet.wire's registry, which writes the type id itself)."""
        return self.encode()[1:]

    @classmethod
    def unpack_body(cls, body: bytes) -> ClusterMessage:
        return cls.decode(bytes((cls.TYPE_ID,)) + bytes(body))

    @property
    def size_bits(self) -> int:
        """Size of the encoded frame in bits (what the radio accounting charges)."""
        return 8 * (HEADER_BYTES + self._BODY.size + len(self._tail()))


def _check_criterion(msg: ClusterMessage, value: float) -> None:
    if not isinstance(value, float | int) or not math.isfinite(value):
        raise WireError(f"{msg.NAME}.criterion: expected a finite number, got {value!r}")


@dataclass(frozen=True)
class Elect(ClusterMessage):
    """A node that sees the target and knows no head opens (or re-asserts) an election: its criterion."""

    TYPE_ID: ClassVar[int] = 0x20
    NAME: ClassVar[str] = "ELECT"
    _BODY: ClassVar[struct.Struct] = struct.Struct("<f")

    criterion: float = 0.0

    def _body_values(self) -> tuple:
        return (self.criterion,)

    def _validate(self) -> None:
        super()._validate()
        _check_criterion(self, self.criterion)


@dataclass(frozen=True)
class HeadAnnounce(ClusterMessage):
    """A head claims the role (on election, takeover, or in answer to an ELECT / rival beacon).

    ``criterion`` is the head's rank criterion, fixed when it became head (merges compare it).
    """

    TYPE_ID: ClassVar[int] = 0x21
    NAME: ClassVar[str] = "HEAD_ANNOUNCE"
    _BODY: ClassVar[struct.Struct] = struct.Struct("<HfB")

    epoch: int = 0
    criterion: float = 0.0
    n_members: int = 0

    def _body_values(self) -> tuple:
        return (self.epoch, self.criterion, self.n_members)

    def _validate(self) -> None:
        super()._validate()
        _check_range("epoch", self.epoch, MAX_EPOCH, self.NAME)
        _check_criterion(self, self.criterion)
        _check_range("n_members", self.n_members, MAX_MEMBERS_LISTED, self.NAME)


@dataclass(frozen=True)
class Join(ClusterMessage):
    """Ask ``dst_id`` (a head heard directly) for membership; with ``refresh`` set, renew the lease."""

    TYPE_ID: ClassVar[int] = 0x22
    NAME: ClassVar[str] = "JOIN"
    BROADCAST: ClassVar[bool] = False
    _BODY: ClassVar[struct.Struct] = struct.Struct("<HfB")

    dst_id: int = 0
    criterion: float = 0.0
    refresh: bool = False  # a member's lease refresh: the head does not answer it

    def _body_values(self) -> tuple:
        return (self.dst_id, self.criterion, int(self.refresh))

    @classmethod
    def _from_values(cls, src_id: int, target_id: int, values: tuple, rest: bytes) -> ClusterMessage:
        dst_id, criterion, flags = values
        if flags not in (0, 1):
            raise WireError(f"{cls.NAME} (0x{cls.TYPE_ID:02X}): flags byte must be 0 or 1, got {flags}")
        return super()._from_values(src_id, target_id, (dst_id, criterion, bool(flags)), rest)

    def _validate(self) -> None:
        super()._validate()
        _check_range("dst_id", self.dst_id, MAX_NODE_ID, self.NAME)
        _check_criterion(self, self.criterion)
        if not isinstance(self.refresh, bool):
            raise WireError(f"{self.NAME}.refresh: expected a bool, got {self.refresh!r}")


@dataclass(frozen=True)
class JoinAck(ClusterMessage):
    """The head accepts ``dst_id`` as a member of its cluster ``(src_id, epoch)``."""

    TYPE_ID: ClassVar[int] = 0x23
    NAME: ClassVar[str] = "JOIN_ACK"
    BROADCAST: ClassVar[bool] = False
    _BODY: ClassVar[struct.Struct] = struct.Struct("<HH")

    dst_id: int = 0
    epoch: int = 0

    def _body_values(self) -> tuple:
        return (self.dst_id, self.epoch)

    def _validate(self) -> None:
        super()._validate()
        _check_range("dst_id", self.dst_id, MAX_NODE_ID, self.NAME)
        _check_range("epoch", self.epoch, MAX_EPOCH, self.NAME)


NACK_FULL = 1  # the cluster has max_members members


@dataclass(frozen=True)
class JoinNack(ClusterMessage):
    """The head refuses ``dst_id``; ``reason`` is NACK_FULL."""

    TYPE_ID: ClassVar[int] = 0x24
    NAME: ClassVar[str] = "JOIN_NACK"
    BROADCAST: ClassVar[bool] = False
    _BODY: ClassVar[struct.Struct] = struct.Struct("<HB")

    dst_id: int = 0
    reason: int = NACK_FULL

    def _body_values(self) -> tuple:
        return (self.dst_id, self.reason)

    def _validate(self) -> None:
        super()._validate()
        _check_range("dst_id", self.dst_id, MAX_NODE_ID, self.NAME)
        _check_range("reason", self.reason, 0xFF, self.NAME)


@dataclass(frozen=True)
class Leave(ClusterMessage):
    """``src_id`` is not (or no longer) a member of ``dst_id``'s cluster; also refuses a stale handoff."""

    TYPE_ID: ClassVar[int] = 0x25
    NAME: ClassVar[str] = "LEAVE"
    BROADCAST: ClassVar[bool] = False
    _BODY: ClassVar[struct.Struct] = struct.Struct("<H")

    dst_id: int = 0

    def _body_values(self) -> tuple:
        return (self.dst_id,)

    def _validate(self) -> None:
        super()._validate()
        _check_range("dst_id", self.dst_id, MAX_NODE_ID, self.NAME)


@dataclass(frozen=True)
class Heartbeat(ClusterMessage):
    """Periodic head beacon: cluster ``(src_id, epoch)``, rank criterion, and the member list."""

    TYPE_ID: ClassVar[int] = 0x26
    NAME: ClassVar[str] = "HEARTBEAT"
    _BODY: ClassVar[struct.Struct] = struct.Struct("<HfB")

    epoch: int = 0
    criterion: float = 0.0
    members: tuple[int, ...] = field(default_factory=tuple)

    def _body_values(self) -> tuple:
        return (self.epoch, self.criterion, len(self.members))

    def _tail(self) -> bytes:
        return struct.pack(f"<{len(self.members)}H", *self.members)

    def _validate(self) -> None:
        super()._validate()
        _check_range("epoch", self.epoch, MAX_EPOCH, self.NAME)
        _check_criterion(self, self.criterion)
        if len(self.members) > MAX_MEMBERS_LISTED:
            raise WireError(f"{self.NAME}.members: at most {MAX_MEMBERS_LISTED} ids, got {len(self.members)}")
        for m in self.members:
            _check_range("members[]", m, MAX_NODE_ID, self.NAME)

    @classmethod
    def _from_values(cls, src_id: int, target_id: int, values: tuple, rest: bytes) -> ClusterMessage:
        epoch, criterion, n = values
        if len(rest) != 2 * n:
            raise WireError(f"{cls.NAME} (0x{cls.TYPE_ID:02X}): member count {n} needs {2 * n} bytes, "
                            f"got {len(rest)}")
        return cls(src_id, target_id, epoch, criterion, struct.unpack(f"<{n}H", rest))


class _WithPayload(ClusterMessage):
    """Shared tail for messages carrying an opaque state payload: ``len:u32`` then the bytes."""

    payload: bytes

    def _tail(self) -> bytes:
        return struct.pack("<I", len(self.payload)) + bytes(self.payload)

    def _validate(self) -> None:
        super()._validate()
        if not isinstance(self.payload, bytes | bytearray | memoryview):
            raise WireError(f"{self.NAME}.payload: expected bytes, got {type(self.payload).__name__}")
        if len(self.payload) > MAX_PAYLOAD_BYTES:
            raise WireError(f"{self.NAME}.payload: at most {MAX_PAYLOAD_BYTES} bytes, "
                            f"got {len(self.payload)}")

    @classmethod
    def _from_values(cls, src_id: int, target_id: int, values: tuple, rest: bytes) -> ClusterMessage:
        if len(rest) < 4:
            raise WireError(f"{cls.NAME} (0x{cls.TYPE_ID:02X}): payload length field truncated "
                            f"({len(rest)} of 4 bytes)")
        (n,) = struct.unpack_from("<I", rest, 0)
        if len(rest) - 4 != n:
            raise WireError(f"{cls.NAME} (0x{cls.TYPE_ID:02X}): payload length says {n} bytes, "
                            f"got {len(rest) - 4}")
        return cls(src_id, target_id, *values, payload=bytes(rest[4:]))


@dataclass(frozen=True)
class Handoff(_WithPayload):
    """The head lost the target: ``dst_id`` becomes head of epoch ``epoch`` and receives ``payload``.

    ``transfer_id`` (the sender's own counter) pairs the HANDOFF_ACK with this transfer and lets the
    receiver ignore retransmissions. Broadcast, so the other members learn the new head and re-join it.
    """

    TYPE_ID: ClassVar[int] = 0x27
    NAME: ClassVar[str] = "HANDOFF"
    _BODY: ClassVar[struct.Struct] = struct.Struct("<HHH")

    dst_id: int = 0
    epoch: int = 0
    transfer_id: int = 0
    payload: bytes = b""

    def _body_values(self) -> tuple:
        return (self.dst_id, self.epoch, self.transfer_id)

    def _validate(self) -> None:
        super()._validate()
        _check_range("dst_id", self.dst_id, MAX_NODE_ID, self.NAME)
        _check_range("epoch", self.epoch, MAX_EPOCH, self.NAME)
        _check_range("transfer_id", self.transfer_id, 0xFFFF, self.NAME)


@dataclass(frozen=True)
class HandoffAck(ClusterMessage):
    """The receiver of HANDOFF or MERGE ``transfer_id`` from ``dst_id`` got its payload and took it on
    (for a MERGE: the yielding head is now its member)."""

    TYPE_ID: ClassVar[int] = 0x28
    NAME: ClassVar[str] = "HANDOFF_ACK"
    BROADCAST: ClassVar[bool] = False
    _BODY: ClassVar[struct.Struct] = struct.Struct("<HH")

    dst_id: int = 0
    transfer_id: int = 0

    def _body_values(self) -> tuple:
        return (self.dst_id, self.transfer_id)

    def _validate(self) -> None:
        super()._validate()
        _check_range("dst_id", self.dst_id, MAX_NODE_ID, self.NAME)
        _check_range("transfer_id", self.transfer_id, 0xFFFF, self.NAME)


@dataclass(frozen=True)
class Merge(_WithPayload):
    """A head yields to a better-ranked head ``dst_id`` it hears: joins it and hands over ``payload``.

    ``criterion`` is the yielding node's own (it becomes a member); ``transfer_id`` as in HANDOFF.
    Broadcast, so the yielding head's members re-join ``dst_id`` (if they can hear it).
    """

    TYPE_ID: ClassVar[int] = 0x29
    NAME: ClassVar[str] = "MERGE"
    _BODY: ClassVar[struct.Struct] = struct.Struct("<HHf")

    dst_id: int = 0
    transfer_id: int = 0
    criterion: float = 0.0
    payload: bytes = b""

    def _body_values(self) -> tuple:
        return (self.dst_id, self.transfer_id, self.criterion)

    def _validate(self) -> None:
        super()._validate()
        _check_range("dst_id", self.dst_id, MAX_NODE_ID, self.NAME)
        _check_range("transfer_id", self.transfer_id, 0xFFFF, self.NAME)
        _check_criterion(self, self.criterion)


ALL_MESSAGES: tuple[type[ClusterMessage], ...] = (
    Elect, HeadAnnounce, Join, JoinAck, JoinNack, Leave, Heartbeat, Handoff, HandoffAck, Merge,
)

MESSAGE_TYPES: dict[int, type[ClusterMessage]] = {cls.TYPE_ID: cls for cls in ALL_MESSAGES}
assert all(0x20 <= t <= 0x2F for t in MESSAGE_TYPES), "clustering type ids live in 0x20-0x2F"
assert len(MESSAGE_TYPES) == len(ALL_MESSAGES), "type ids must be unique"


def decode_cluster_message(data: bytes) -> ClusterMessage:
    """Decode any clustering frame by its first byte; raises WireError for unknown or malformed bytes."""
    data = bytes(data)
    if not data:
        raise WireError("clustering message: empty frame")
    cls = MESSAGE_TYPES.get(data[0])
    if cls is None:
        known = ", ".join(f"0x{t:02X}" for t in sorted(MESSAGE_TYPES))
        raise WireError(f"clustering message: unknown type id 0x{data[0]:02X} (known: {known})")
    return cls.decode(data)
