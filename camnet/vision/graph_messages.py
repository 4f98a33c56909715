"""Wire messages of the distributed vision-graph calibration after the digest (0x50, camnet/vision/digest.py):
what a node tells its vision neighbours so each can calibrate its cluster, its cluster's estimate, and the belief
propagation's messages (docs/wire.md, "Vision graph messages"; docs/feature_calibration.md).

* `FeatureMatchesMsg` (0x51): the sender's camera model (focal guess or known focal length, principal point,
  distortion: what a neighbour's cluster solve needs of it) and, per vision-graph edge it decided, its matches:
  (index into the peer's digest, the sender's own feature position). A feature is named on the wire by its
  pixel code (camnet/wire.py's u16 1/16-px codes): the digest's positions use the same codes, so a receiver joins
  a sender's feature matched against one digest with the same feature matched against another, and with the
  sender's own digest entries, by equal codes (no feature ids travel).
* `ClusterEstimateMsg` (0x52): a cluster's members and its estimate θ_k = (ω_k, C_k, f_k) in its own frame (so
  neighbours know which clusters share ≥ 2 cameras with theirs, the belief propagation's graph), with the
  adjustment's reprojection errors.
* `BeliefMsg` (0x53): one `camnet.vision.bp.BPMessage` (sender → receiver over their shared cameras): θ at the
  linearisation point, η and Λ (upper triangle for the full variant, the diagonal for the diagonal one) as f32.
  f32 keeps 7 digits: the receiver re-projects a full message off the gauge directions anyway (bp.take_message),
  and the round trip moves BP's fixed point by < 1e-6 of the scene (tests/vision/test_graph_pipeline.py).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from camnet.errors import WireError
from camnet.vision.bp import VARIANTS, BPMessage
from camnet.vision.cluster_types import THETA_DIM
from camnet.wire import HEADER_BYTES, register

_U16 = 0xFFFF
_F32_MAX = 3.0e38


def _arr(a, dtype, shape, what: str) -> np.ndarray:
    a = np.asarray(a)
    if a.shape != shape:
        raise WireError(f"{what} must have shape {shape}, found {a.shape}")
    if np.issubdtype(np.dtype(dtype), np.integer):
        if a.size and (not np.issubdtype(a.dtype, np.integer) or a.min() < 0 or a.max() > np.iinfo(dtype).max):
            raise WireError(f"{what} must hold integers in 0..{np.iinfo(dtype).max}")
    elif a.size and not np.all(np.abs(a.astype(np.float64)) < _F32_MAX):
        raise WireError(f"{what} holds a non-finite number or one beyond f32's range")
    out = a.astype(dtype)
    out.setflags(write=False)
    return out


def _id(v, what: str) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 0 <= int(v) <= _U16:
        raise WireError(f"{what} must be an integer in 0..{_U16}, found {v!r}")
    return int(v)


# ----------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class EdgeMatches:
    """The sender's matches with one peer: `peer_index[r]` indexes the peer's digest, `xy_code[r]` the sender's
    own feature (u16 pixel codes); `score` is the edge's score (camnet/vision/matching.py)."""

    peer: int
    score: int
    peer_index: np.ndarray  # (n,) uint16
    xy_code: np.ndarray  # (n, 2) uint16

    def __post_init__(self) -> None:
        object.__setattr__(self, "peer", _id(self.peer, "EdgeMatches.peer"))
        object.__setattr__(self, "score", _id(self.score, "EdgeMatches.score"))
        n = len(np.asarray(self.peer_index).reshape(-1))
        if n > _U16:
            raise WireError(f"EdgeMatches carries {n} matches, at most {_U16}")
        object.__setattr__(self, "peer_index", _arr(np.asarray(self.peer_index).reshape(-1), np.uint16, (n,),
                                                    "EdgeMatches.peer_index"))
        object.__setattr__(self, "xy_code", _arr(self.xy_code, np.uint16, (n, 2), "EdgeMatches.xy_code"))


_MHEAD = struct.Struct("<HfBff5fB")  # sender, f_px, f_known, cx, cy, dist[5], n_edges
_EHEAD = struct.Struct("<HHH")  # peer, score, n


@register
@dataclass(frozen=True, eq=False)
class FeatureMatchesMsg:
    """Body: sender u16, f_px f32 (the focal guess, or the focal length when `f_known`), f_known u8, cx cy f32,
    dist k1 k2 p1 p2 k3 5 × f32, n_edges u8, then per edge: peer u16, score u16, n u16, n × (peer digest index
    u16, own x, y u16 pixel codes). Length 2 + 36 + Σ (6 + 6 n) bytes."""

    TYPE_ID: ClassVar[int] = 0x51

    sender: int
    f_px: float
    f_known: bool
    principal_point_px: tuple[float, float]
    dist: tuple[float, float, float, float, float]
    edges: tuple[EdgeMatches, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "sender", _id(self.sender, "FeatureMatchesMsg.sender"))
        vals = [self.f_px, *self.principal_point_px, *self.dist]
        if len(self.principal_point_px) != 2 or len(self.dist) != 5 or not np.all(np.isfinite(vals)):
            raise WireError("FeatureMatchesMsg: f_px, principal point (2) and dist (5) must be finite numbers")
        if not self.f_px > 0:
            raise WireError(f"FeatureMatchesMsg.f_px must be > 0, found {self.f_px}")
        if len(self.edges) > 255:
            raise WireError(f"FeatureMatchesMsg carries {len(self.edges)} edges, at most 255")
        object.__setattr__(self, "edges", tuple(self.edges))

    @property
    def size_bits(self) -> int:
        return 8 * (HEADER_BYTES + _MHEAD.size + sum(_EHEAD.size + 6 * len(e.peer_index) for e in self.edges))

    def pack_body(self) -> bytes:
        parts = [_MHEAD.pack(self.sender, self.f_px, int(bool(self.f_known)), *self.principal_point_px, *self.dist,
                             len(self.edges))]
        for e in self.edges:
            parts.append(_EHEAD.pack(e.peer, e.score, len(e.peer_index)))
            parts.append(np.column_stack([e.peer_index, e.xy_code]).astype("<u2").tobytes())
        return b"".join(parts)

    @classmethod
    def unpack_body(cls, body: bytes) -> FeatureMatchesMsg:
        if len(body) < _MHEAD.size:
            raise WireError(f"FeatureMatchesMsg body must be at least {_MHEAD.size} bytes, found {len(body)}")
        sender, f, known, cx, cy, *rest = _MHEAD.unpack_from(body)
        dist, n_edges = tuple(rest[:5]), rest[5]
        if known not in (0, 1):
            raise WireError(f"FeatureMatchesMsg.f_known must be 0 or 1, found {known}")
        o = _MHEAD.size
        edges = []
        for _ in range(n_edges):
            if len(body) < o + _EHEAD.size:
                raise WireError("FeatureMatchesMsg is truncated inside an edge's header")
            peer, score, n = _EHEAD.unpack_from(body, o)
            o += _EHEAD.size
            if len(body) < o + 6 * n:
                raise WireError(f"FeatureMatchesMsg: edge to {peer} says {n} matches, the body is truncated")
            a = np.frombuffer(body, dtype="<u2", count=3 * n, offset=o).reshape(n, 3).astype(np.uint16)
            o += 6 * n
            edges.append(EdgeMatches(peer, score, a[:, 0], a[:, 1:]))
        if o != len(body):
            raise WireError(f"FeatureMatchesMsg has {len(body) - o} trailing bytes")
        return cls(sender, f, bool(known), (cx, cy), dist, tuple(edges))


# ----------------------------------------------------------------------------------------------------------------
_CHEAD = struct.Struct("<HffB")  # owner, rms, mean, n
_CCAM = struct.Struct("<H7f")


@register
@dataclass(frozen=True, eq=False)
class ClusterEstimateMsg:
    """Body: owner u16, rms_px f32, mean_px f32 (the adjustment's reprojection errors), n u8, then n × (camera
    u16, θ = ω (3), C (3), f 7 × f32) in the cluster's own frame. Length 2 + 11 + 30 n bytes."""

    TYPE_ID: ClassVar[int] = 0x52

    owner: int
    rms_px: float
    mean_px: float
    cameras: tuple[int, ...]
    theta: np.ndarray  # (n, 7)

    def __post_init__(self) -> None:
        object.__setattr__(self, "owner", _id(self.owner, "ClusterEstimateMsg.owner"))
        cams = tuple(_id(c, "ClusterEstimateMsg camera") for c in self.cameras)
        if not 1 <= len(cams) <= 255 or len(set(cams)) != len(cams):
            raise WireError(f"ClusterEstimateMsg needs 1..255 distinct cameras, found {cams}")
        if self.owner not in cams:
            raise WireError(f"ClusterEstimateMsg: owner {self.owner} is not among its cameras {cams}")
        if not (np.isfinite(self.rms_px) and np.isfinite(self.mean_px)):
            raise WireError("ClusterEstimateMsg: reprojection errors must be finite")
        object.__setattr__(self, "cameras", cams)
        object.__setattr__(self, "theta", _arr(self.theta, np.float64, (len(cams), THETA_DIM),
                                               "ClusterEstimateMsg.theta"))

    @property
    def size_bits(self) -> int:
        return 8 * (HEADER_BYTES + _CHEAD.size + _CCAM.size * len(self.cameras))

    def pack_body(self) -> bytes:
        return _CHEAD.pack(self.owner, self.rms_px, self.mean_px, len(self.cameras)) + b"".join(
            _CCAM.pack(c, *th) for c, th in zip(self.cameras, self.theta, strict=True))

    @classmethod
    def unpack_body(cls, body: bytes) -> ClusterEstimateMsg:
        if len(body) < _CHEAD.size:
            raise WireError(f"ClusterEstimateMsg body must be at least {_CHEAD.size} bytes, found {len(body)}")
        owner, rms, mean, n = _CHEAD.unpack_from(body)
        if len(body) != _CHEAD.size + n * _CCAM.size:
            raise WireError(f"ClusterEstimateMsg with {n} cameras must be {_CHEAD.size + n * _CCAM.size} bytes, "
                            f"found {len(body)}")
        rows = [_CCAM.unpack_from(body, _CHEAD.size + k * _CCAM.size) for k in range(n)]
        return cls(owner, rms, mean, tuple(r[0] for r in rows), np.array([r[1:] for r in rows]).reshape(n, 7))


# ----------------------------------------------------------------------------------------------------------------
_BHEAD = struct.Struct("<HHBB")  # sender, receiver, variant, n


@register
@dataclass(frozen=True, eq=False)
class BeliefMsg:
    """Body: sender u16, receiver u16, variant u8 (0 full, 1 diagonal), n u8 cameras, n × camera u16, θ 7n × f32,
    η 7n × f32, then Λ: its upper triangle row by row, 7n(7n+1)/2 × f32 (full), or its diagonal, 7n × f32.
    Length 2 + 6 + 2n + 4 (14n + 7n(7n+1)/2) bytes full, 2 + 6 + 2n + 84n diagonal."""

    TYPE_ID: ClassVar[int] = 0x53

    message: BPMessage

    def __post_init__(self) -> None:
        m = self.message
        if m.variant not in VARIANTS:
            raise WireError(f"BeliefMsg: variant {m.variant!r}, expected one of {VARIANTS}")
        _id(m.sender, "BeliefMsg.sender")
        _id(m.receiver, "BeliefMsg.receiver")
        n = len(m.cameras)
        if not 1 <= n <= 255:
            raise WireError(f"BeliefMsg needs 1..255 cameras, found {n}")
        for c in m.cameras:
            _id(c, "BeliefMsg camera")
        d = THETA_DIM * n
        _arr(m.theta, np.float64, (n, THETA_DIM), "BeliefMsg θ")
        _arr(m.info, np.float64, (d, d), "BeliefMsg Λ")
        _arr(m.eta, np.float64, (d,), "BeliefMsg η")

    @staticmethod
    def _n_info(variant: str, d: int) -> int:
        return d * (d + 1) // 2 if variant == "full" else d

    @property
    def size_bits(self) -> int:
        n = len(self.message.cameras)
        d = THETA_DIM * n
        return 8 * (HEADER_BYTES + _BHEAD.size + 2 * n + 4 * (2 * d + self._n_info(self.message.variant, d)))

    def pack_body(self) -> bytes:
        m = self.message
        d = THETA_DIM * len(m.cameras)
        L = np.asarray(m.info, dtype=np.float64)
        vals = L[np.triu_indices(d)] if m.variant == "full" else np.diag(L)
        return b"".join([_BHEAD.pack(m.sender, m.receiver, VARIANTS.index(m.variant), len(m.cameras)),
                         np.asarray(m.cameras, dtype="<u2").tobytes(),
                         np.asarray(m.theta, dtype="<f4").tobytes(), np.asarray(m.eta, dtype="<f4").tobytes(),
                         vals.astype("<f4").tobytes()])

    @classmethod
    def unpack_body(cls, body: bytes) -> BeliefMsg:
        if len(body) < _BHEAD.size:
            raise WireError(f"BeliefMsg body must be at least {_BHEAD.size} bytes, found {len(body)}")
        sender, receiver, v, n = _BHEAD.unpack_from(body)
        if v >= len(VARIANTS):
            raise WireError(f"BeliefMsg: variant code {v}, expected 0..{len(VARIANTS) - 1}")
        if n == 0:
            raise WireError("BeliefMsg carries no camera")
        variant = VARIANTS[v]
        d = THETA_DIM * n
        want = _BHEAD.size + 2 * n + 4 * (2 * d + cls._n_info(variant, d))
        if len(body) != want:
            raise WireError(f"BeliefMsg ({variant}, {n} cameras) must be {want} bytes, found {len(body)}")
        o = _BHEAD.size
        cams = tuple(int(c) for c in np.frombuffer(body, "<u2", n, o))
        o += 2 * n
        f = np.frombuffer(body, "<f4", offset=o).astype(np.float64)
        theta, eta, vals = f[:d].reshape(n, THETA_DIM), f[d:2 * d], f[2 * d:]
        if not np.all(np.isfinite(f)):
            raise WireError("BeliefMsg carries a non-finite number")
        if variant == "full":
            L = np.zeros((d, d))
            L[np.triu_indices(d)] = vals
            L = L + L.T - np.diag(np.diag(L))
        else:
            L = np.diag(vals)
        if len(set(cams)) != n:
            raise WireError(f"BeliefMsg names a camera twice: {cams}")
        return cls(BPMessage(sender, receiver, variant, cams, theta, L, eta))


__all__ = ["BeliefMsg", "ClusterEstimateMsg", "EdgeMatches", "FeatureMatchesMsg"]
