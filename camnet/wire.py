"""Wire messages: dataclasses and a compact, versioned binary codec (docs/wire.md has the byte layouts).

Every message is ``[version u8][type id u8][body]``, little-endian. Message types live in a registry keyed by
the one-byte type id, so other modules register their own (the clustering protocol uses 0x20–0x2F):

    @register
    @dataclass(frozen=True)
    class MyMessage:
        TYPE_ID: ClassVar[int] = 0x30
        ...
        def pack_body(self) -> bytes: ...
        @classmethod
        def unpack_body(cls, body: bytes) -> MyMessage: ...   # raise WireError (or struct.error) on bad input

`decode` never raises anything but `WireError` for bad bytes, so a neighbour's garbage is counted and dropped.
Sizes are in bits (`size_bits`) because the radio budget and the paper's Fig. 8 count bits.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import struct
from dataclasses import dataclass, field
from typing import ClassVar, Protocol

import numpy as np

from camnet.errors import WireError
from camnet.geometry import se3, so3

WIRE_VERSION = 1
HEADER_BYTES = 2

# Pixels travel as u16 in 1/16 px with a 64 px offset: [-64, 4032) px; quantisation σ = 0.018 px ≪ 0.5 px noise
PX_SCALE = 16.0
PX_OFFSET = 64.0
_PX_MAX_CODE = 0xFFFF


class WireMessage(Protocol):
    TYPE_ID: ClassVar[int]

    def pack_body(self) -> bytes: ...

    @classmethod
    def unpack_body(cls, body: bytes) -> WireMessage: ...


_REGISTRY: dict[int, type] = {}


def register(cls: type) -> type:
    """Register a message class under its TYPE_ID (0x01–0xFF). Usable as a class decorator."""
    tid = getattr(cls, "TYPE_ID", None)
    if not isinstance(tid, int) or not 0 < tid <= 0xFF:
        raise WireError(f"{cls.__name__}.TYPE_ID must be an int in 1..255, found {tid!r}")
    other = _REGISTRY.get(tid)
    if other is not None and other is not cls and other.__qualname__ != cls.__qualname__:
        raise WireError(
            f"type id 0x{tid:02x} is already registered to {other.__module__}.{other.__qualname__}; "
            f"cannot register {cls.__module__}.{cls.__qualname__}"
        )
    _REGISTRY[tid] = cls
    return cls


def registered_types() -> dict[int, type]:
    return dict(_REGISTRY)


def encode(msg) -> bytes:
    tid = getattr(type(msg), "TYPE_ID", None)
    if tid is None or _REGISTRY.get(tid) is not type(msg):
        raise WireError(f"{type(msg).__name__} is not a registered wire message")
    return bytes((WIRE_VERSION, tid)) + msg.pack_body()


def decode(data: bytes):
    """bytes -> message; raises WireError (only) for anything malformed.

    The small messages (sightings, estimates: up to `SHARED_DECODE_BYTES`) are decoded once for every receiver of
    the same bytes (an LRU of recent payloads; the simulator hands one broadcast's payload to each of a node's
    neighbours), and are then immutable: frozen dataclasses whose arrays are read-only."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise WireError(f"expected bytes, found {type(data).__name__}")
    data = bytes(data)
    if len(data) <= SHARED_DECODE_BYTES:
        return _decode_shared(data)
    return _decode(data)


SHARED_DECODE_BYTES = 1024  # larger messages (digests, beliefs) are rare and not worth holding


def _decode(data: bytes):
    if len(data) < HEADER_BYTES:
        raise WireError(f"message of {len(data)} byte(s) is shorter than the {HEADER_BYTES}-byte header")
    if data[0] != WIRE_VERSION:
        raise WireError(f"wire version {data[0]} is not supported (expected {WIRE_VERSION})")
    cls = _REGISTRY.get(data[1])
    if cls is None:
        raise WireError(f"unknown message type id 0x{data[1]:02x}")
    try:
        msg = cls.unpack_body(data[HEADER_BYTES:])
    except WireError:
        raise
    except (struct.error, ValueError, IndexError, OverflowError) as e:
        raise WireError(f"{cls.__name__} (type 0x{data[1]:02x}) did not decode: {e}") from None
    return msg


@functools.lru_cache(maxsize=512)  # an error is raised anew each time, never held
def _decode_shared(data: bytes):
    msg = _decode(data)
    _read_only(msg)
    return msg


def _read_only(value) -> None:
    """Make the arrays a decoded message holds read-only (in nested messages and tuples too): its receivers share
    it, so one that changed it in place would change it for the others."""
    if isinstance(value, np.ndarray):
        value.setflags(write=False)
    elif isinstance(value, tuple):
        if value and not isinstance(value[0], (int, float, str, bytes)):  # a tuple of numbers holds no array
            for v in value:
                _read_only(v)
    elif dataclasses.is_dataclass(value):
        names = _FIELDS.get(type(value))
        if names is None:
            names = _FIELDS[type(value)] = tuple(f.name for f in dataclasses.fields(value))
        for name in names:
            _read_only(getattr(value, name))


_FIELDS: dict[type, tuple[str, ...]] = {}  # a message class's field names (dataclasses.fields() costs per call)


def size_bits(msg) -> int:
    return 8 * len(encode(msg))


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------
def _exact(fmt: struct.Struct, body: bytes, name: str) -> tuple:
    if len(body) != fmt.size:
        raise WireError(f"{name} body must be {fmt.size} bytes, found {len(body)}")
    return fmt.unpack(body)


def _finite(values, name: str) -> None:
    # a sum with an inf or a NaN in it is not finite; a finite sum settles it in one pass (f32 values cannot
    # overflow it), and only a non-finite one needs the check value by value
    if math.isfinite(sum(values)):
        return
    if not all(math.isfinite(v) for v in values):
        raise WireError(f"{name} carries a non-finite number")


def _px_code(v: float) -> int:
    c = round((v + PX_OFFSET) * PX_SCALE)
    if not 0 <= c <= _PX_MAX_CODE:
        raise WireError(
            f"pixel coordinate {v} is outside the wire range "
            f"[{-PX_OFFSET}, {(_PX_MAX_CODE / PX_SCALE) - PX_OFFSET}) px"
        )
    return c


def _px_value(c: int) -> float:
    return c / PX_SCALE - PX_OFFSET


def pack_pose(T: np.ndarray) -> tuple[float, ...]:
    """4x4 -> (t, rotation vector): a full rotation parameterisation (angles up to π)."""
    return (*map(float, T[:3, 3]), *map(float, so3.log(T[:3, :3])))


def unpack_pose(v) -> np.ndarray:
    return se3.make(so3.exp(np.asarray(v[3:6], dtype=float)), np.asarray(v[0:3], dtype=float))


_TRIU = np.triu_indices(6)


_COV_MAX = 1e30  # float32 holds 3.4e38; a variance beyond 1e30 means "unknown" and saturates there


def pack_cov(S: np.ndarray) -> tuple[float, ...]:
    v = np.asarray(S, dtype=float)[_TRIU]
    if not np.isfinite(v).all():
        raise WireError("covariance has non-finite entries")
    return tuple(float(x) for x in np.clip(v, -_COV_MAX, _COV_MAX))


# The factor solve's iterations carry 6-vectors [ρ, φ] as two halves, each a power-of-two exponent and three
# signed 8-bit mantissas (block floating point): every entry within 1/127 of its half's largest (or 2⁻¹²⁸). The
# halves are scaled apart because translation and rotation differ by orders of magnitude. The iteration tolerates
# the error (each epoch relinearises at full precision; docs/p2p.md, "The factor solve"): 8 bytes instead of 24.
_Q6_FMT = "b3bb3b"
_Q6 = struct.Struct("<" + _Q6_FMT)
_Q6_MAX = 127


def _q6_codes(v) -> tuple[int, ...]:
    """A finite 6-vector's 8 codes (exponent, mantissas of [ρ], then of [φ])."""
    codes: list[int] = []
    x = v if isinstance(v, list) else [float(c) for c in v]  # plain floats cost less than NumPy's per-call overhead
    for half in (x[:3], x[3:]):
        a = max(abs(c) for c in half)
        # log2(a) - log2(127), not log2(a / 127): a subnormal a divides to 0
        e = -128 if a == 0.0 else min(127, max(-128, math.ceil(math.log2(a) - math.log2(_Q6_MAX))))
        codes.append(e)
        scale = 2.0 ** e
        codes += [min(_Q6_MAX, max(-_Q6_MAX, round(c / scale))) for c in half]  # round half to even, as np.round
    return tuple(codes)


def _q6_vector(c) -> np.ndarray:
    return np.array([m * 2.0 ** c[0] for m in c[1:4]] + [m * 2.0 ** c[4] for m in c[5:8]])


def pack_q6(v) -> bytes:
    """A finite 6-vector (array or list of floats) as 8 bytes (see _Q6)."""
    return _Q6.pack(*_q6_codes(v))


def unpack_q6(b: bytes) -> np.ndarray:
    return _q6_vector(_Q6.unpack(b))


def _vec6(v, what: str) -> list[float]:
    """A 6-vector to pack, as plain floats: finite, saturated as covariances are."""
    x = np.asarray(v, dtype=float).tolist() if np.ndim(v) == 1 else []
    if len(x) != 6 or not math.isfinite(sum(x)):  # a sum with an inf or a NaN in it is not finite
        raise WireError(f"{what} carries a 6-vector of finite numbers")
    return [min(_COV_MAX, max(-_COV_MAX, c)) for c in x]


_SYM_FROM_TRIU = np.zeros((6, 6), dtype=np.intp)  # entry (i, j) of the symmetric matrix: its upper-triangle index
_SYM_FROM_TRIU[_TRIU] = np.arange(21)
_SYM_FROM_TRIU.T[_TRIU] = np.arange(21)


def unpack_cov(v) -> np.ndarray:
    return np.array(v, dtype=float)[_SYM_FROM_TRIU] + 0.0  # + 0.0: each entry as a sum with the zero triangle


# --------------------------------------------------------------------------------------------
# Core messages (type ids 0x01–0x1F)
# --------------------------------------------------------------------------------------------
@register
@dataclass(frozen=True)
class Measurement:
    """The paper's measurement tuple z = (m, d, t): both LEDs' distorted pixels, target id, capture time."""

    TYPE_ID: ClassVar[int] = 0x01
    _FMT: ClassVar[struct.Struct] = struct.Struct("<HIBB4H")  # sender, t_ms, target, led mask, 4 px codes

    sender: int  # node id (u16)
    t_ms: int  # capture time, ms on the shared clock (u32)
    uv_px: tuple[float, float, float, float]  # u1, v1, u2, v2; NaN where an LED was not seen
    target: int = 0  # the target description d (u8): which wand

    def pack_body(self) -> bytes:
        u1, _, u2, _ = self.uv_px
        mask = (0 if math.isnan(u1) else 1) | (0 if math.isnan(u2) else 2)
        codes = [_px_code(x) if (mask & (1 if i < 2 else 2)) else 0 for i, x in enumerate(self.uv_px)]
        return self._FMT.pack(self.sender, self.t_ms, self.target, mask, *codes)

    @classmethod
    def unpack_body(cls, body: bytes) -> Measurement:
        sender, t_ms, target, mask, *codes = _exact(cls._FMT, body, "Measurement")
        if mask == 3:  # both LEDs, the common case: _px_value of each code
            c0, c1, c2, c3 = codes
            uv = (c0 / PX_SCALE - PX_OFFSET, c1 / PX_SCALE - PX_OFFSET, c2 / PX_SCALE - PX_OFFSET,
                  c3 / PX_SCALE - PX_OFFSET)
            return cls(sender, t_ms, uv, target)
        if mask & ~3 or mask == 0:
            raise WireError(f"Measurement LED mask must be 1, 2 or 3, found {mask}")
        uv = tuple(_px_value(c) if (mask & (1 if i < 2 else 2)) else math.nan for i, c in enumerate(codes))
        return cls(sender, t_ms, uv, target)


@register
@dataclass(frozen=True)
class PairEstimateMsg:
    """An edge estimate T_sender_peer (maps the peer's camera frame into the sender's) with its covariance.

    `cov` is 6x6 over the left perturbation [ρ, φ] (docs/conventions.md); `seq` increases per edge."""

    TYPE_ID: ClassVar[int] = 0x02
    _FMT: ClassVar[struct.Struct] = struct.Struct("<HHHH6f21f")

    sender: int
    peer: int
    seq: int
    n_frames: int
    T_sender_peer: np.ndarray = field(compare=False)
    cov: np.ndarray = field(compare=False)

    def pack_body(self) -> bytes:
        return self._FMT.pack(
            self.sender,
            self.peer,
            self.seq & 0xFFFF,
            min(self.n_frames, 0xFFFF),
            *pack_pose(self.T_sender_peer),
            *pack_cov(self.cov),
        )

    @classmethod
    def unpack_body(cls, body: bytes) -> PairEstimateMsg:
        v = _exact(cls._FMT, body, "PairEstimateMsg")
        _finite(v[4:], "PairEstimateMsg")
        return cls(v[0], v[1], v[2], v[3], unpack_pose(v[4:10]), unpack_cov(v[10:31]))


@register
@dataclass(frozen=True)
class GlobalPoseMsg:
    """A node's global pose T_world_sender in the frame of camera `reference`, covariance left-perturbation
    [ρ, φ]. `hops` is the sender's distance (in pose-graph edges) from the reference; `ref_seq` the newest number
    of the reference's own messages the sender has heard (the reference: its count), which keeps the reference
    loop-free (camnet/node/pose.py)."""

    TYPE_ID: ClassVar[int] = 0x03
    _FMT: ClassVar[struct.Struct] = struct.Struct("<HHHBH6f21f")

    sender: int
    reference: int
    seq: int
    hops: int
    ref_seq: int
    T_world_sender: np.ndarray = field(compare=False)
    cov: np.ndarray = field(compare=False)

    def pack_body(self) -> bytes:
        return self._FMT.pack(
            self.sender,
            self.reference,
            self.seq & 0xFFFF,
            min(self.hops, 255),
            self.ref_seq & 0xFFFF,
            *pack_pose(self.T_world_sender),
            *pack_cov(self.cov),
        )

    @classmethod
    def unpack_body(cls, body: bytes) -> GlobalPoseMsg:
        v = _exact(cls._FMT, body, "GlobalPoseMsg")
        _finite(v[5:], "GlobalPoseMsg")
        return cls(v[0], v[1], v[2], v[3], v[4], unpack_pose(v[5:11]), unpack_cov(v[11:32]))


@register
@dataclass(frozen=True)
class RouteBeacon:
    """Centralized baseline: a flood from the base station; each node's parent is the neighbour it first
    heard with the fewest hops."""

    TYPE_ID: ClassVar[int] = 0x04
    _FMT: ClassVar[struct.Struct] = struct.Struct("<HHB")

    sender: int
    sink: int
    hops: int

    def pack_body(self) -> bytes:
        return self._FMT.pack(self.sender, self.sink, min(self.hops, 255))

    @classmethod
    def unpack_body(cls, body: bytes) -> RouteBeacon:
        return cls(*_exact(cls._FMT, body, "RouteBeacon"))


@register
@dataclass(frozen=True)
class RoutedMeasurement:
    """Centralized baseline: a measurement forwarded hop by hop to the base station `sink`.
    `origin` is the camera that made it."""

    TYPE_ID: ClassVar[int] = 0x05
    _FMT: ClassVar[struct.Struct] = struct.Struct("<HHIBB4H")

    sink: int
    origin: int
    t_ms: int
    uv_px: tuple[float, float, float, float]
    target: int = 0

    def pack_body(self) -> bytes:
        m = Measurement(self.origin, self.t_ms, self.uv_px, self.target).pack_body()
        return struct.pack("<H", self.sink) + m

    @classmethod
    def unpack_body(cls, body: bytes) -> RoutedMeasurement:
        if len(body) != cls._FMT.size:
            raise WireError(f"RoutedMeasurement body must be {cls._FMT.size} bytes, found {len(body)}")
        (sink,) = struct.unpack_from("<H", body)
        m = Measurement.unpack_body(body[2:])
        return cls(sink, m.sender, m.t_ms, m.uv_px, m.target)


@dataclass(frozen=True)
class FaithfulPair:
    peer: int
    p: tuple[float, ...]  # the paper's p = [q_x, q_y, q_z, t_x, t_y, t_z] of T_sender_peer (q_w ≥ 0 implied)
    cov: np.ndarray = field(compare=False)  # 6x6 over p


@register
@dataclass(frozen=True)
class FaithfulState:
    """The paper's m1 = (i, P^i): the sender's global pose p^{w,i} and all its pairwise estimates, in the
    paper's 6-vector [q_x, q_y, q_z, t] with covariances over that vector (the `faithful` variant only)."""

    TYPE_ID: ClassVar[int] = 0x06
    _HEAD: ClassVar[struct.Struct] = struct.Struct("<HHB6f21fB")
    _PAIR: ClassVar[struct.Struct] = struct.Struct("<H6f21f")

    sender: int
    reference: int
    has_global: bool
    p_world: tuple[float, ...]  # p^{w,i} of T_world_sender
    cov_world: np.ndarray = field(compare=False)
    pairs: tuple[FaithfulPair, ...] = ()

    def pack_body(self) -> bytes:
        if len(self.pairs) > 255:
            raise WireError(f"FaithfulState carries at most 255 pairs, found {len(self.pairs)}")
        out = [
            self._HEAD.pack(
                self.sender,
                self.reference,
                int(self.has_global),
                *map(float, self.p_world),
                *pack_cov(self.cov_world),
                len(self.pairs),
            )
        ]
        for pr in self.pairs:
            out.append(self._PAIR.pack(pr.peer, *map(float, pr.p), *pack_cov(pr.cov)))
        return b"".join(out)

    @classmethod
    def unpack_body(cls, body: bytes) -> FaithfulState:
        if len(body) < cls._HEAD.size:
            raise WireError(f"FaithfulState body must be at least {cls._HEAD.size} bytes, found {len(body)}")
        h = cls._HEAD.unpack_from(body)
        n = h[-1]
        if len(body) != cls._HEAD.size + n * cls._PAIR.size:
            raise WireError(
                f"FaithfulState with {n} pairs must be {cls._HEAD.size + n * cls._PAIR.size} "
                f"bytes, found {len(body)}"
            )
        _finite(h[3:-1], "FaithfulState")
        pairs = []
        for j in range(n):
            v = cls._PAIR.unpack_from(body, cls._HEAD.size + j * cls._PAIR.size)
            _finite(v[1:], "FaithfulState pair")
            pairs.append(FaithfulPair(v[0], tuple(v[1:7]), unpack_cov(v[7:28])))
        return cls(h[0], h[1], bool(h[2]), tuple(h[3:9]), unpack_cov(h[9:30]), tuple(pairs))


NO_NODE = 0xFFFF


@register
@dataclass(frozen=True)
class IntrinsicsMsg:
    """A camera's intrinsics (a pairwise estimate needs both cameras'). `request` names a node whose
    intrinsics the sender lacks (NO_NODE = none): that node answers with its own."""

    TYPE_ID: ClassVar[int] = 0x07
    _FMT: ClassVar[struct.Struct] = struct.Struct("<HHHH4f5f")

    sender: int
    request: int
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    dist: tuple[float, float, float, float, float]

    def pack_body(self) -> bytes:
        return self._FMT.pack(
            self.sender, self.request, self.width, self.height, self.fx, self.fy, self.cx, self.cy, *self.dist
        )

    @classmethod
    def unpack_body(cls, body: bytes) -> IntrinsicsMsg:
        v = _exact(cls._FMT, body, "IntrinsicsMsg")
        _finite(v[4:], "IntrinsicsMsg")
        if v[2] == 0 or v[3] == 0 or not (v[4] > 0 and v[5] > 0):
            raise WireError("IntrinsicsMsg needs width, height, fx, fy > 0")
        return cls(v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], tuple(v[8:13]))

    @classmethod
    def from_camera(cls, sender: int, cam, request: int = NO_NODE) -> IntrinsicsMsg:
        return cls(
            sender,
            request,
            cam.width,
            cam.height,
            cam.fx,
            cam.fy,
            cam.cx,
            cam.cy,
            tuple(float(d) for d in cam.dist),
        )

    def camera(self):
        from camnet.geometry.camera import PinholeCamera

        return PinholeCamera(self.width, self.height, self.fx, self.fy, self.cx, self.cy, tuple(self.dist))


def _head_and_entries(head: struct.Struct, entry: struct.Struct, body: bytes, name: str):
    """A fixed header whose last field is the entry count, then that many fixed-size entries."""
    if len(body) < head.size:
        raise WireError(f"{name} body is {len(body)} bytes, needs ≥ {head.size}")
    h = head.unpack(body[:head.size])
    if len(body) != head.size + h[-1] * entry.size:
        raise WireError(f"{name} announces {h[-1]} entries but has {len(body) - head.size} bytes for them")
    return h, entry.iter_unpack(body[head.size:])


@register
@dataclass(frozen=True)
class FrameCensusMsg:
    """How many cameras took part in each of the sender's recent multi-view frames (its own sighting and every
    neighbour's of one capture): the frame's sightings are counted once, by the observer that holds most of them
    (docs/p2p.md, "The factor solve"). Entries are (capture time t_ms, count), within 65.5 s after `t0_ms`."""

    TYPE_ID: ClassVar[int] = 0x08
    _HEAD: ClassVar[struct.Struct] = struct.Struct("<HIH")
    _ENTRY: ClassVar[struct.Struct] = struct.Struct("<HB")

    sender: int
    t0_ms: int
    entries: tuple[tuple[int, int], ...]  # (t_ms, count)

    def pack_body(self) -> bytes:
        parts = [self._HEAD.pack(self.sender, self.t0_ms & 0xFFFFFFFF, len(self.entries))]
        for t, n in self.entries:
            dt = t - self.t0_ms
            if not 0 <= dt <= 0xFFFF:
                raise WireError(f"FrameCensusMsg entry {t} ms is not within 65.5 s after t0 {self.t0_ms} ms")
            parts.append(self._ENTRY.pack(dt, min(n, 255)))
        return b"".join(parts)

    @classmethod
    def unpack_body(cls, body: bytes) -> FrameCensusMsg:
        (sender, t0, _), rows = _head_and_entries(cls._HEAD, cls._ENTRY, body, "FrameCensusMsg")
        return cls(sender, t0, tuple((t0 + dt, c) for dt, c in rows))


@dataclass(frozen=True)
class FactorEntry:
    """One Gaussian message of the sender's neighbourhood factor to `target`'s pose T_cam_world (information
    form, left perturbation), linearised at the pose `target` broadcast with sequence number `seq`."""

    target: int
    seq: int
    info: np.ndarray = field(compare=False)  # 6×6
    eta: np.ndarray = field(compare=False)  # 6


@register
@dataclass(frozen=True)
class FactorMsg:
    """The factor solve's first message of an epoch (docs/p2p.md, "The factor solve"): the sender's factor's
    diagonal block on each target's pose (`info`, float32) and its gradient there at the epoch's start (`eta`, in
    8 bytes as `SolveStepMsg`'s vectors), linearised at the pose the target broadcast with `seq`, in the frame of
    camera `reference`."""

    TYPE_ID: ClassVar[int] = 0x09
    _HEAD: ClassVar[struct.Struct] = struct.Struct("<HHB")
    _ENTRY: ClassVar[struct.Struct] = struct.Struct("<HH21f" + _Q6_FMT)

    sender: int
    reference: int
    entries: tuple[FactorEntry, ...]

    def pack_body(self) -> bytes:
        if len(self.entries) > 255:
            raise WireError("FactorMsg holds at most 255 entries")
        parts = [self._HEAD.pack(self.sender, self.reference, len(self.entries))]
        for e in self.entries:
            eta = np.asarray(e.eta, dtype=float)
            if not np.isfinite(eta).all():
                raise WireError("FactorMsg entry has a non-finite information vector")
            parts.append(self._ENTRY.pack(e.target, e.seq & 0xFFFF, *pack_cov(e.info), *_q6_codes(eta)))
        return b"".join(parts)

    @classmethod
    def unpack_body(cls, body: bytes) -> FactorMsg:
        (sender, ref, _), rows = _head_and_entries(cls._HEAD, cls._ENTRY, body, cls.__name__)
        entries = []
        for v in rows:
            _finite(v[2:23], "FactorMsg")
            entries.append(FactorEntry(v[0], v[1], unpack_cov(v[2:23]), _q6_vector(v[23:31])))
        return cls(sender, ref, tuple(entries))


@register
@dataclass(frozen=True)
class SolveStepMsg:
    """The factor solve's iterations (docs/p2p.md, "The factor solve"): iteration `iteration` of the
    epoch, one 6-vector on a pose T_cam_world (left perturbation [ρ, φ]) at that pose's broadcast with sequence
    number `seq`. Unicast only: the link's two ends are the sender and the receiver (the transport's source and
    destination: the radio's addresses, the Zenoh key's segments), so neither travels in the body. From a pose to
    a factor (`kind` 0): the sender's trial point, displaced by `vec` from its broadcast pose `seq`. From a factor
    to a pose (`kind` 1): the factor's gradient (information vector) on the receiver's pose `seq`, at the trial
    points of its scope. `iteration` (7 bits) and `kind` (1 bit) share a byte; `vec` travels in 8 bytes
    (`pack_q6`)."""

    TYPE_ID: ClassVar[int] = 0x0B
    _FMT: ClassVar[struct.Struct] = struct.Struct("<HHB")
    MAX_ITERATION: ClassVar[int] = 127

    reference: int
    seq: int
    iteration: int
    kind: int  # 0: the pose's trial displacement, 1: the factor's gradient
    vec: np.ndarray = field(compare=False)  # 6

    def pack_body(self) -> bytes:
        v = _vec6(self.vec, "SolveStepMsg")
        if self.kind not in (0, 1) or not 0 <= self.iteration <= self.MAX_ITERATION:
            raise WireError(f"SolveStepMsg kind {self.kind} / iteration {self.iteration} out of range")
        return self._FMT.pack(self.reference, self.seq & 0xFFFF, self.iteration | self.kind << 7) + pack_q6(v)

    @classmethod
    def unpack_body(cls, body: bytes) -> SolveStepMsg:
        if len(body) != cls._FMT.size + _Q6.size:
            raise WireError(f"SolveStepMsg body is {len(body)} bytes, expected {cls._FMT.size + _Q6.size}")
        ref, seq, step = cls._FMT.unpack(body[:cls._FMT.size])
        return cls(ref, seq, step & 0x7F, step >> 7, unpack_q6(body[cls._FMT.size:]))


@register
@dataclass(frozen=True)
class GaugeMsg:
    """The factor solve's free gauge (docs/p2p.md, "The factor solve"): at the end of epoch `epoch`
    (its index on the shared clock, mod 2¹⁶), the rigid motion of the world that takes the reference camera
    `reference` back to where it was, as the 6-vector w ([ρ, φ]) of W = exp(w): every pose's new T_cam_world is
    right-multiplied by W. Sent by the reference to its links of the solve and relayed once
    by every node that hears it."""

    TYPE_ID: ClassVar[int] = 0x0C
    _FMT: ClassVar[struct.Struct] = struct.Struct("<HHH6f")

    sender: int
    reference: int
    epoch: int
    w: np.ndarray = field(compare=False)  # 6

    def pack_body(self) -> bytes:
        return self._FMT.pack(self.sender, self.reference, self.epoch & 0xFFFF, *_vec6(self.w, "GaugeMsg"))

    @classmethod
    def unpack_body(cls, body: bytes) -> GaugeMsg:
        if len(body) != cls._FMT.size:
            raise WireError(f"GaugeMsg body is {len(body)} bytes, expected {cls._FMT.size}")
        v = cls._FMT.unpack(body)
        _finite(v[3:], "GaugeMsg")
        return cls(*v[:3], np.asarray(v[3:], dtype=float))


@register
@dataclass(frozen=True)
class MovedMsg:
    """The sender's camera moved (docs/p2p.md, "A moved camera"): `moves` counts its detected moves (mod 2¹⁶);
    a neighbour that hears a newer count drops what it holds of the sender's sightings, edges and pose."""

    TYPE_ID: ClassVar[int] = 0x0E
    _FMT: ClassVar[struct.Struct] = struct.Struct("<HH")

    sender: int
    moves: int

    def pack_body(self) -> bytes:
        return self._FMT.pack(self.sender, self.moves & 0xFFFF)

    @classmethod
    def unpack_body(cls, body: bytes) -> MovedMsg:
        return cls(*_exact(cls._FMT, body, "MovedMsg"))


@register
@dataclass(frozen=True)
class SightingDigestMsg:
    """When the sender's camera saw the wand (docs/daemon.md, "Neighbours on a LAN"): bit j of `bitmap` is set
    when it saw it in capture slot `slot0 + j` (slots of `SLOT_MS` ms on the shared clock). Daemons learn from
    these which cameras share the wand with them, without hearing each other's sightings."""

    TYPE_ID: ClassVar[int] = 0x0D
    SLOT_MS: ClassVar[int] = 100
    _HEAD: ClassVar[struct.Struct] = struct.Struct("<HIB")
    MAX_BYTES: ClassVar[int] = 255

    sender: int
    slot0: int
    bitmap: bytes

    def pack_body(self) -> bytes:
        if not len(self.bitmap) <= self.MAX_BYTES:
            raise WireError(f"SightingDigestMsg bitmap holds at most {self.MAX_BYTES} bytes, found {len(self.bitmap)}")
        return self._HEAD.pack(self.sender, self.slot0 & 0xFFFFFFFF, len(self.bitmap)) + bytes(self.bitmap)

    @classmethod
    def unpack_body(cls, body: bytes) -> SightingDigestMsg:
        if len(body) < cls._HEAD.size:
            raise WireError(f"SightingDigestMsg body must be at least {cls._HEAD.size} bytes, found {len(body)}")
        sender, slot0, n = cls._HEAD.unpack_from(body)
        if len(body) != cls._HEAD.size + n:
            raise WireError(f"SightingDigestMsg with {n} bitmap bytes must be {cls._HEAD.size + n} bytes, "
                            f"found {len(body)}")
        return cls(sender, slot0, bytes(body[cls._HEAD.size:]))

    @classmethod
    def from_slots(cls, sender: int, slots: list[int]) -> SightingDigestMsg:
        s0 = min(slots)
        bits = bytearray((max(slots) - s0) // 8 + 1)
        for s in slots:
            bits[(s - s0) // 8] |= 1 << ((s - s0) % 8)
        return cls(sender, s0, bytes(bits))

    def slots(self) -> list[int]:
        return [self.slot0 + 8 * j + b for j, byte in enumerate(self.bitmap) for b in range(8) if byte >> b & 1]


# --------------------------------------------------------------------------------------------
# Cluster calibration (type ids 0x30–0x3F; the clustering protocol is 0x20–0x2F, camnet/node/cluster_messages.py)
# --------------------------------------------------------------------------------------------
@register
@dataclass(frozen=True)
class ClusterMeasurement:
    """A member's measurement tuple for its head, without the target descriptor (the head knows which of its
    clusters the member is in): sender u16, capture ms u32, u1 v1 u2 v2 as 4 pixel codes (both LEDs seen)."""

    TYPE_ID: ClassVar[int] = 0x30
    _FMT: ClassVar[struct.Struct] = struct.Struct("<HI4H")

    sender: int
    t_ms: int
    uv_px: tuple[float, float, float, float]

    def pack_body(self) -> bytes:
        return self._FMT.pack(self.sender, self.t_ms, *(_px_code(x) for x in self.uv_px))

    @classmethod
    def unpack_body(cls, body: bytes) -> ClusterMeasurement:
        sender, t_ms, *codes = _exact(cls._FMT, body, "ClusterMeasurement")
        return cls(sender, t_ms, tuple(_px_value(c) for c in codes))


@register
@dataclass(frozen=True)
class PairFramesMsg:
    """Frames of edge (sender, peer) that the sender collected as head but cannot estimate from (fewer than
    `min_frames`): they move to the peer, the lower ID, which adds them to its own set for that edge. Each frame:
    t_ms u32, the sender's u1 v1 u2 v2 then the peer's, as pixel codes."""

    TYPE_ID: ClassVar[int] = 0x31
    _HEAD: ClassVar[struct.Struct] = struct.Struct("<HHB")
    _FRAME: ClassVar[struct.Struct] = struct.Struct("<I8H")
    MAX_FRAMES: ClassVar[int] = 255

    sender: int
    peer: int
    t_ms: tuple[int, ...]
    uv_sender: tuple[tuple[float, ...], ...]  # per frame (u1, v1, u2, v2)
    uv_peer: tuple[tuple[float, ...], ...]

    def pack_body(self) -> bytes:
        n = len(self.t_ms)
        if not n <= self.MAX_FRAMES or len(self.uv_sender) != n or len(self.uv_peer) != n:
            raise WireError(f"PairFramesMsg carries 0..{self.MAX_FRAMES} frames with both cameras' pixels")
        out = [self._HEAD.pack(self.sender, self.peer, n)]
        for t, a, b in zip(self.t_ms, self.uv_sender, self.uv_peer, strict=True):
            out.append(self._FRAME.pack(t, *(_px_code(x) for x in (*a, *b))))
        return b"".join(out)

    @classmethod
    def unpack_body(cls, body: bytes) -> PairFramesMsg:
        if len(body) < cls._HEAD.size:
            raise WireError(f"PairFramesMsg body must be at least {cls._HEAD.size} bytes, found {len(body)}")
        sender, peer, n = cls._HEAD.unpack_from(body)
        if len(body) != cls._HEAD.size + n * cls._FRAME.size:
            raise WireError(f"PairFramesMsg with {n} frames must be {cls._HEAD.size + n * cls._FRAME.size} "
                            f"bytes, found {len(body)}")
        ts, ua, ub = [], [], []
        for j in range(n):
            t, *codes = cls._FRAME.unpack_from(body, cls._HEAD.size + j * cls._FRAME.size)
            px = [_px_value(c) for c in codes]
            ts.append(t)
            ua.append(tuple(px[:4]))
            ub.append(tuple(px[4:]))
        return cls(sender, peer, tuple(ts), tuple(ua), tuple(ub))


@register
@dataclass(frozen=True)
class MemberEdgeMsg:
    """A head's estimate of the edge between two of its members, T_cam_a_cam_b (a < b), from its neighbourhood
    adjustment on the multi-view frames it collected; unicast to both members. Covariance over the left
    perturbation [ρ, φ]; `seq` per head and pair; `n_frames` the frames in which both saw the wand."""

    TYPE_ID: ClassVar[int] = 0x33
    _FMT: ClassVar[struct.Struct] = struct.Struct("<HHHHH6f21f")

    sender: int
    a: int
    b: int
    seq: int
    n_frames: int
    T_a_b: np.ndarray
    cov: np.ndarray

    def pack_body(self) -> bytes:
        return self._FMT.pack(self.sender, self.a, self.b, self.seq & 0xFFFF, min(self.n_frames, 0xFFFF),
                              *pack_pose(self.T_a_b), *pack_cov(self.cov))

    @classmethod
    def unpack_body(cls, body: bytes) -> MemberEdgeMsg:
        v = _exact(cls._FMT, body, "MemberEdgeMsg")
        _finite(v[5:], "MemberEdgeMsg")
        if not v[1] < v[2]:
            raise WireError(f"MemberEdgeMsg: members must be ordered a < b, found {v[1]}, {v[2]}")
        return cls(v[0], v[1], v[2], v[3], v[4], unpack_pose(v[5:11]), unpack_cov(v[11:32]))
