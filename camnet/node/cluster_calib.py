"""Cluster-based online calibration (paper 000, §4.2, Alg. 4–5) on the event-driven clustering protocol.

Cameras that see a wand form single-hop clusters around it (`camnet/node/clustering.py` decides who is head and
who is member); docs/cluster_calibration.md states every choice. In short:

* A **member** sends each frame's measurement tuple by unicast to its head, without the target descriptor
  (`ClusterMeasurement`, 16 bytes), and switches its receiver off: it hears only its head's broadcasts of the
  protocol and unicasts addressed to it (`listens()`, which the simulated radio consults at delivery).
* The **head** pairs its own measurement of a frame with each member's (same capture ms) and stores the pair in
  that member's bounded, well-spread correspondence set (`correspondences.PairSet`, as in p2p) while the cluster
  is active.
* When the head **leaves** the role (it lost the wand and hands off, it yields in a merge, or it dissolves) it
  runs the local calibration against each member of that session: the p2p re-estimation of the edge from its
  whole set with `estimate_pair(method="ml")`, warm-started from the edge's current estimate. The estimate goes
  by unicast to the member; the p2p pose graph and reference propagation integrate it.
* **One owner per correspondence set**: the set of edge (i, k) collected while i was head lives with i, the one
  collected while k was head lives with k. A frame enters only the set of the head that collected it, so the
  two sets hold disjoint frames; each end fuses its own estimate with the other end's (information sum in the
  tangent space), and sends only its own, so no frame is counted twice.
* **Edges between members** (`member_edges`): members do not hear each other, but a head holds all its members'
  sightings of the frames it collected; its neighbourhood adjustment of them also gives each pair of members'
  edge (`MemberEdgeMsg`, unicast to both), one more part of that edge with frames no other head has.
* **Several wands**: the protocol runs one state machine per target id and the node keeps one collection per
  target; sets of an edge are geometric and take frames of any wand (same LED distance), nothing else is shared.

The `cluster-faithful` variant keeps the same clustering and radio behaviour but calibrates as the paper writes:
the head stores the raw correspondences of the session and, on leaving, runs the paper's local calibration
(8-point, Eq. 7–8, batches of `faithful_batch`) and WRLS fusion (`faithful.FaithfulNode`).
"""

from __future__ import annotations

import copy
import math
import random
import struct
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from camnet import wire
from camnet.errors import WireError
from camnet.geometry import se3
from camnet.node import fusion
from camnet.node.cluster_messages import ALL_MESSAGES, ClusterMessage
from camnet.node.clustering import ClusterParams, ClusterProtocol, RoleChanged, Send, State, wand_criterion
from camnet.node.correspondences import MEAS_BYTES, MeasurementWindow, PairSet
from camnet.node.events import NeighbourDown, NeighbourUp, OwnMeasurement
from camnet.node.faithful import FaithfulNode
from camnet.node.local_ba import LocalBAFailure, refine_own_pose, resect_own_pose
from camnet.node.node import mat
from camnet.node.outputs import Broadcast, Unicast
from camnet.node.p2p import EVICT_BATCH, Edge, P2PNode, _seq_newer

for _cls in ALL_MESSAGES:  # the clustering frames travel through the node's wire codec ([version][type][body])
    wire.register(_cls)

PROTOCOL_KIND = "protocol:"  # radio `kind` prefix of cluster-maintenance bits (the rest is data)
HEAD_ESTIMATE_INTERVAL_S = 10.0  # while head, the members' edges are estimated at most this often (p2p schedule)


@wire.register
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
        return self._FMT.pack(self.sender, self.t_ms, *(wire._px_code(x) for x in self.uv_px))

    @classmethod
    def unpack_body(cls, body: bytes) -> ClusterMeasurement:
        sender, t_ms, *codes = wire._exact(cls._FMT, body, "ClusterMeasurement")
        return cls(sender, t_ms, tuple(wire._px_value(c) for c in codes))


@wire.register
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
            out.append(self._FRAME.pack(t, *(wire._px_code(x) for x in (*a, *b))))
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
            px = [wire._px_value(c) for c in codes]
            ts.append(t)
            ua.append(tuple(px[:4]))
            ub.append(tuple(px[4:]))
        return cls(sender, peer, tuple(ts), tuple(ua), tuple(ub))


@wire.register
@dataclass(frozen=True)
class AssignedPoseMsg:
    """A head's local bundle adjustment of a member's global pose (the member's receiver is off: it cannot
    adjust itself), unicast to the member: T_world_member in the frame of camera `reference`, covariance over
    the left perturbation [ρ, φ], `seq` per head."""

    TYPE_ID: ClassVar[int] = 0x32
    _FMT: ClassVar[struct.Struct] = struct.Struct("<HHHHB6f21f")

    sender: int
    member: int
    reference: int
    seq: int
    hops: int
    T_world_member: np.ndarray
    cov: np.ndarray

    def pack_body(self) -> bytes:
        return self._FMT.pack(self.sender, self.member, self.reference, self.seq & 0xFFFF, min(self.hops, 255),
                              *wire.pack_pose(self.T_world_member), *wire.pack_cov(self.cov))

    @classmethod
    def unpack_body(cls, body: bytes) -> AssignedPoseMsg:
        v = wire._exact(cls._FMT, body, "AssignedPoseMsg")
        wire._finite(v[5:], "AssignedPoseMsg")
        return cls(v[0], v[1], v[2], v[3], v[4], wire.unpack_pose(v[5:11]), wire.unpack_cov(v[11:32]))


@wire.register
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
                              *wire.pack_pose(self.T_a_b), *wire.pack_cov(self.cov))

    @classmethod
    def unpack_body(cls, body: bytes) -> MemberEdgeMsg:
        v = wire._exact(cls._FMT, body, "MemberEdgeMsg")
        wire._finite(v[5:], "MemberEdgeMsg")
        if not v[1] < v[2]:
            raise WireError(f"MemberEdgeMsg: members must be ordered a < b, found {v[1]}, {v[2]}")
        return cls(v[0], v[1], v[2], v[3], v[4], wire.unpack_pose(v[5:11]), wire.unpack_cov(v[11:32]))


_MEMBER_LIKE = (State.MEMBER,)
_ACTIVE = (State.CANDIDATE, State.JOINING, State.HEAD, State.HANDING_OFF, State.MERGING)


class _ClusterGlue:
    """What both cluster variants share: the protocol, the members' uplink, the heads' collection, the
    receiver policy. The calibration itself is the base class's (`_collect`, `_session_done`)."""

    preferred_tick_s = 0.05  # the protocol's timers are 0.1–0.7 s: the body should tick at least this often

    def _init_cluster(self, rng: np.random.Generator) -> None:
        self.proto = ClusterProtocol(
            # the election jitter's seed comes from a copy: the node's own stream (and snapshots) stay as p2p's
            self.id, ClusterParams(), rng=random.Random(int(copy.deepcopy(rng).integers(2**62))),
            state_provider=lambda t: b"",
        )
        self.head_own: dict[int, MeasurementWindow] = {}  # target -> the head's own recent measurements
        self.session: dict[int, set[int]] = {}  # target -> members that contributed while I am head
        self.proto_now = -math.inf
        self.radio_nbrs: set[int] = set()  # from NeighbourUp (empty: unknown, send anyway)
        # set by the body (the daemon's radio-power budget): a node that may not lead declines the head role
        # unless no camera that ranks above it sees the wand (then a cluster with it as head is still better
        # than none)
        self.may_lead = True
        self.cluster_log: dict[str, int] = {}

    # -- the body asks -------------------------------------------------------------------------------
    def listens(self, src: int, kind: str, unicast: bool) -> bool:
        """Is the receiver on for this delivery? A node that is only a member (of one or more clusters) and
        does nothing else for any wand has its receiver off except for unicasts to it and its heads'
        protocol broadcasts (beacons, HANDOFF, MERGE); everyone else listens."""
        heads = set()
        for t in self.proto.targets():
            st = self.proto.state(t)
            if st in _ACTIVE:
                return True
            if st is State.MEMBER:
                heads.add(self.proto.head_of(t))
        if not heads or unicast:
            return True
        return src in heads and kind.startswith(PROTOCOL_KIND)

    def decode(self, ev):
        msg = super().decode(ev)
        if isinstance(msg, ClusterMessage) and msg.src_id != ev.src:
            self.count("inconsistent_sender")
            return None
        return msg

    def cluster_stats(self) -> dict:
        """For the simulator's timeline: clusters this node heads now, protocol messages it sent so far."""
        heads = sum(1 for t in self.proto.targets() if self.proto.state(t) is State.HEAD)
        return {"heads": heads, "protocol_msgs": self.counters.get("protocol_msgs", 0)}

    # -- protocol plumbing -----------------------------------------------------------------------------
    def _clock(self, t_s: float) -> float:
        self.proto_now = max(self.proto_now, t_s)
        return self.proto_now

    def _proto_out(self, outs: list, t_s: float) -> list:
        res = []
        for o in outs:
            if isinstance(o, Send):
                kind = PROTOCOL_KIND + o.msg.NAME.lower()
                if o.to is not None and self.radio_nbrs and o.to not in self.radio_nbrs:
                    # e.g. JOIN to a successor named in a HANDOFF that is out of my range: a real radio
                    # loses it; the protocol's timeout then starts an election (fragmentation)
                    self.count("unicast_out_of_range")
                    continue
                payload = wire.encode(o.msg)
                res.append(Broadcast(payload, kind) if o.to is None else Unicast(o.to, payload, kind))
                self.count("protocol_msgs")
            elif isinstance(o, RoleChanged):
                self.count(f"role_{o.new.value}")
                if o.old is State.HEAD and o.new is not State.HEAD:
                    self._leave_head(o.target_id, t_s)
                if o.new is State.HEAD:
                    self.session.setdefault(o.target_id, set())
                    self.head_own.setdefault(o.target_id, MeasurementWindow())
        return res

    def _leave_head(self, target: int, t_s: float) -> None:
        self.assign_due = True
        peers = sorted(self.session.pop(target, set()))
        self.head_own.pop(target, None)
        self.count("head_sessions")
        self._session_done(peers, t_s)

    def _cluster_tick(self, event) -> list:
        t_s = event.t_s
        if isinstance(event, NeighbourUp):
            self.radio_nbrs.add(event.peer)
        elif isinstance(event, NeighbourDown):
            self.radio_nbrs.discard(event.peer)
        return self._proto_out(self.proto.on_tick(self._clock(t_s)), t_s)

    # -- measurements ----------------------------------------------------------------------------------
    def _on_own(self, ev: OwnMeasurement) -> list:
        uv = np.asarray(ev.uv_px, dtype=float).reshape(2, 2)
        if not np.isfinite(uv).all():
            self.count("own_single_led")  # no wand-length constraint: no detection for the clustering either
            return []
        t_ms = round(ev.t_capture_s * 1000.0)
        try:
            codes = tuple(wire._px_code(x) for x in uv.ravel())
        except WireError:
            self.count("own_out_of_range")
            return []
        del codes
        if hasattr(self, "t_cap_ms"):  # the p2p machinery's capture-time horizon (docs/p2p.md)
            self.t_cap_ms = max(self.t_cap_ms, t_ms)
        now = self._clock(ev.t_s)
        crit = wand_criterion(*uv[0], *uv[1], self.cam.width, self.cam.height)
        if not self.may_lead:
            crit = 0.0  # declines the head role: ranks below every camera that sees the wand at all
        out = self._proto_out(self.proto.on_detect(ev.target, crit, now), ev.t_s)
        st = self.proto.state(ev.target)
        if st is State.HEAD:
            self.head_own.setdefault(ev.target, MeasurementWindow()).add(t_ms, uv)
            if getattr(self, "use_ba", False):  # the cluster variant's multi-view frames (not cluster-faithful)
                self.mv_pending.setdefault((t_ms, ev.target), {})[self.id] = uv
        elif st is State.MEMBER:
            head = self.proto.head_of(ev.target)
            same_head = [t for t in self.proto.targets() if t != ev.target and self.proto.head_of(t) == head]
            if same_head:  # the head could not tell my clusters apart: send the descriptor this time
                msg = wire.Measurement(self.id, t_ms, tuple(uv.ravel()), ev.target)
                self.count("member_tuples_with_descriptor")
            else:
                msg = ClusterMeasurement(self.id, t_ms, tuple(uv.ravel()))
            out.append(Unicast(head, wire.encode(msg), "cluster_measurement"))
        else:
            self.count("own_outside_cluster")  # the paper collects only inside an active cluster
        return out

    def _on_member_measurement(self, k: int, t_ms: int, uv_k: np.ndarray, target: int | None, t_s: float) -> list:
        if target is None:
            mine = [t for t in self.proto.targets() if k in self.proto.view(t).members
                    and self.proto.state(t) is State.HEAD]
            if len(mine) != 1:
                self.count("cluster_measurement_unplaced")
                return []
            target = mine[0]
        if self.proto.state(target) is not State.HEAD:
            self.count("cluster_measurement_not_head")
            return []
        self.proto.note_member_alive(target, k, self._clock(t_s))
        out = [] if k in self.intr else self.request_intrinsics(k, t_s)
        hit = self.head_own.get(target, MeasurementWindow()).get(t_ms)
        if hit is None:
            self.count("cluster_measurement_unmatched")
            return out
        if k not in self.intr:
            self.count("correspondence_without_intrinsics")
            return out
        self.session.setdefault(target, set()).add(k)
        self._collect(k, t_ms, hit[1], uv_k)
        if getattr(self, "use_ba", False):
            self.mv_pending.setdefault((t_ms, target), {})[k] = uv_k
        return out

    def _on_cluster_message(self, msg, t_s: float) -> list | None:
        """Cluster traffic, or None for the base class's messages."""
        if isinstance(msg, ClusterMessage):
            return self._proto_out(self.proto.on_message(msg, self._clock(t_s)), t_s)
        if isinstance(msg, ClusterMeasurement):
            return self._on_member_measurement(msg.sender, msg.t_ms, np.asarray(msg.uv_px).reshape(2, 2), None, t_s)
        if isinstance(msg, wire.Measurement):  # only members send measurements in the cluster approaches
            uv = np.asarray(msg.uv_px, dtype=float).reshape(2, 2)
            if not np.isfinite(uv).all():
                return []
            return self._on_member_measurement(msg.sender, msg.t_ms, uv, msg.target, t_s)
        return None

    def _expire_head_own(self, t_s: float) -> None:
        horizon_ms = self._horizon_ms() if hasattr(self, "t_cap_ms") else int(
            (t_s - self.config.match_window_s) * 1000.0)
        for w in self.head_own.values():
            w.expire(horizon_ms)

    def _glue_memory(self) -> int:
        return sum(len(w) for w in self.head_own.values()) * MEAS_BYTES


class ClusterNode(_ClusterGlue, P2PNode):
    """`cluster`: clustering + the statistically sound p2p machinery (bounded sets, ML, pose graph)."""

    approach = "cluster"
    gbp_census = False  # each multi-view frame is the head's that collected it: belief propagation needs no census

    def __init__(self, node_id, camera, config, rng):
        P2PNode.__init__(self, node_id, camera, config, rng)
        self.approach = "cluster"
        self.own_edges: dict[int, Edge] = {}  # estimated here from the set this node collected as head
        self.peer_edges: dict[int, Edge] = {}  # the other end's estimate from its own set (inverted)
        self.member_edges: dict[int, dict[int, Edge]] = {}  # k -> head -> that head's estimate of T_i_k
        self.member_edge_sent: dict[tuple[int, int], tuple[int, int]] = {}  # as head: (a, b) -> (seq, frames)
        self._init_cluster(rng)
        self._moves: list = []  # PairFramesMsg unicasts decided while handling the protocol
        self.head_est_t_s = -math.inf  # the last periodic estimation while head
        self.assign_t_s = -math.inf  # the last round of members' adjustments (as head)
        self.assign_due = False  # a head session ended: adjust its members once more
        self.assign_seq = 0
        self.assigned_seq: dict[int, int] = {}  # head -> last AssignedPoseMsg seq adopted from it

    def handle(self, event) -> list:
        out = self._cluster_tick(event)
        out += P2PNode.handle(self, event)
        moves, self._moves = self._moves, []
        return out + moves

    def _on_message(self, msg, t_s: float) -> list:
        if isinstance(msg, PairFramesMsg):
            self._on_frames(msg, t_s)
            return []
        if isinstance(msg, AssignedPoseMsg):
            self._on_assigned(msg, t_s)
            return []
        if isinstance(msg, MemberEdgeMsg):
            self._on_member_edge(msg, t_s)
            return []
        res = self._on_cluster_message(msg, t_s)
        return P2PNode._on_message(self, msg, t_s) if res is None else res

    def _on_frames(self, msg: PairFramesMsg, t_s: float) -> None:
        k = msg.sender
        if msg.peer != self.id or k < self.id or k not in self.intr:
            self.count("pair_frames_refused")  # frames move only toward the lower ID, which must know k
            return
        for t_ms, a, b in zip(msg.t_ms, msg.uv_sender, msg.uv_peer, strict=True):
            self._collect(k, t_ms, np.asarray(b, dtype=float).reshape(2, 2), np.asarray(a, dtype=float).reshape(2, 2))
        self.count("pair_frames_adopted", len(msg.t_ms))
        self._maybe_estimate(k, t_s)

    def _on_tick(self, t_s: float) -> list:
        self._expire_head_own(t_s)
        if t_s - self.head_est_t_s >= HEAD_ESTIMATE_INTERVAL_S:
            # a long-lived cluster (a wand waved in one place, or a small network whose head keeps it) would
            # otherwise calibrate nothing until its head leaves: estimate on p2p's geometric schedule meanwhile
            self.head_est_t_s = t_s
            for target in self.proto.targets():
                if self.proto.state(target) is State.HEAD:
                    for k in sorted(self.session.get(target, ())):
                        if k in self.pairs:
                            self._maybe_estimate(k, t_s)
        out = P2PNode._on_tick(self, t_s)
        if self.use_ba and self.config.local_ba:
            out += self._assign_members(t_s)
        return out

    # -- the head's local adjustment of its members ----------------------------------------------------
    def _assign_members(self, t_s: float) -> list:
        """As head (and once more when a session ends): for each member in the multi-view frames this node
        collected, the local bundle adjustment of the member's pose with this node and the other posed cameras
        held fixed; the result goes to the member by unicast. The member's receiver is off, so it cannot hear
        its neighbours' measurements to adjust itself; the head holds exactly those frames."""
        if t_s - self.assign_t_s < self.config.local_ba_interval_s:
            return []
        heading = any(self.proto.state(t) is State.HEAD for t in self.proto.targets())
        if not (heading or self.assign_due) or self.id not in self.estimates():
            return []
        self.assign_t_s = t_s
        self.assign_due = False
        ref = self.ref
        if ref == self.id and any(g.reference < ref for g in self.nbr_pose.values()):
            return []  # a lower reference exists: my own frame is about to be abandoned
        posed = {k: g for k, g in self.nbr_pose.items() if g.reference == ref and k in self.intr}
        members = sorted({k for d in self.local.nbr for k in d if k in self.intr})
        out = []
        for k in members:
            own_uv, nbr_uv = [], []
            for u, d in zip(self.local.own, self.local.nbr, strict=True):
                if k in d:
                    others = {j: v for j, v in d.items() if j != k and j in posed}
                    others[self.id] = u
                    own_uv.append(d[k])
                    nbr_uv.append(others)
            known = self.nbr_pose.get(k)
            if len(own_uv) < self.config.local_min_frames or (known is not None and known.reference < ref):
                continue
            fixed = {j: g for j, g in posed.items() if j != k}
            cams = {j: self.intr[j] for j in fixed} | {self.id: self.cam}
            T_fixed = {j: g.T_world for j, g in fixed.items()} | {self.id: self.T_world}
            cov_fixed = {j: g.cov for j, g in fixed.items()} | {self.id: self.cov_world}
            try:
                g = posed.get(k)
                T0 = g.T_world if g is not None else resect_own_pose(self.intr[k], own_uv, nbr_uv, cams, T_fixed)
                res = refine_own_pose(self.intr[k], T0, own_uv, nbr_uv, cams, T_fixed, cov_fixed,
                                      self.config.wand_length_m, sigma_px=self.config.sigma_px)
            except (LocalBAFailure, np.linalg.LinAlgError):
                self.count("member_ba_failures")
                continue
            if not res.rms_px < 3.0 * res.sigma_px:
                self.count("member_ba_rejected")
                continue
            hops = 1 + min([self.hops] + [g.hops for g in fixed.values()])
            self.assign_seq = (self.assign_seq + 1) & 0xFFFF
            msg = AssignedPoseMsg(self.id, k, ref, self.assign_seq, hops, res.T_world_cam, res.cov)
            out.append(Unicast(k, wire.encode(msg), "assigned_pose"))
            self.count("member_ba")
        return out

    def _nbhd_worth(self, starts: dict) -> bool:
        # a head replaces its own half of every edge, whatever the IDs (p2p's owner rule would skip a head whose
        # members all have lower IDs; docs/cluster_calibration.md, session 5)
        return bool(starts)

    def _nbhd_starts(self, starts: dict) -> dict:
        """A member with no edge to this head and no pose in its reference (a camera whose pairs never pass the
        two-view gate, as cube50's camera 19; it cannot resect itself, its receiver is off) enters the adjustment
        from a resection in the head's frame: PnP on the wand that the head and its started members triangulate."""
        posed = {k for k, g in self.nbr_pose.items() if g.reference == self.ref}
        members = sorted({k for d in self.local.nbr for k in d} & set(self.intr) - set(starts) - posed)
        if not members:
            return starts
        out = dict(starts)
        T_world = {self.id: np.eye(4)} | starts
        cams = {self.id: self.cam} | {k: self.intr[k] for k in starts}
        for k in members:
            uv_k, seen_by = [], []
            for u, d in zip(self.local.own, self.local.nbr, strict=True):
                if k in d:
                    others = {j: v for j, v in d.items() if j in starts} | {self.id: u}
                    if len(others) >= 2:
                        uv_k.append(d[k])
                        seen_by.append(others)
            if len(uv_k) < self.config.local_min_frames:
                continue
            try:
                out[k] = resect_own_pose(self.intr[k], uv_k, seen_by, cams, T_world)
            except LocalBAFailure:
                self.count("nbhd_resection_failures")
                continue
            self.count("nbhd_resected_members")
        return out

    def _between_sink(self):
        return self._adopt_between if self.config.member_edges else None

    def _adopt_between(self, between: dict) -> None:
        """Edges between members from the neighbourhood adjustment (`member_edges`): unicast to both members
        when the frames behind them changed. Each frame is collected by one head, so different heads' estimates
        of an edge share no frames (the head's own edges to the two members are from the same frames, as p2p's
        owner's edges are)."""
        for (a, b), e in sorted(between.items()):
            last = self.member_edge_sent.get((a, b))
            if last is not None and last[1] == e.n_frames:
                continue
            seq = 0 if last is None else (last[0] + 1) & 0xFFFF
            self.member_edge_sent[(a, b)] = (seq, e.n_frames)
            payload = wire.encode(MemberEdgeMsg(self.id, a, b, seq, e.n_frames, e.T_own_k, e.cov))
            self._moves += [Unicast(a, payload, "member_edge"), Unicast(b, payload, "member_edge")]
            self.count("member_edges_sent")

    def _on_member_edge(self, msg: MemberEdgeMsg, t_s: float) -> None:
        if self.id not in (msg.a, msg.b) or msg.sender == self.id:
            return
        k = msg.b if self.id == msg.a else msg.a
        if self.radio_nbrs and k not in self.radio_nbrs:
            self.count("member_edge_out_of_range")  # we cannot hear each other's poses: the edge is no use
            return
        parts = self.member_edges.setdefault(k, {})
        cur = parts.get(msg.sender)
        if cur is not None and not _seq_newer(msg.seq, cur.seq):
            self.count("stale_member_edge")
            return
        if self.id == msg.a:
            T, cov = msg.T_a_b, msg.cov
        else:
            T, cov = se3.inverse(msg.T_a_b), se3.inverse_cov(msg.T_a_b, msg.cov)
        parts[msg.sender] = Edge(T, cov, msg.n_frames, msg.seq, False)
        self.count("member_edges_adopted")
        self._fuse_edge(k)
        self._update_global(t_s)

    def _adopt_nb_edge(self, k: int, e) -> None:
        """The neighbourhood adjustment on the frames collected as head (own + members', disjoint from every
        other head's) replaces this node's own half of each edge, whatever the IDs; the halves then fuse."""
        prev = self.own_edges.get(k)
        edge = Edge(e.T_own_k, e.cov, e.n_frames, 0 if prev is None else prev.seq + 1, True)
        self.nb_edges[k] = edge
        self.own_edges[k] = edge
        self._fuse_edge(k)
        self._consider_edge_broadcast(k)

    def _on_assigned(self, msg: AssignedPoseMsg, t_s: float) -> None:
        if msg.member != self.id:
            return
        last = self.assigned_seq.get(msg.sender)
        if last is not None and not _seq_newer(msg.seq, last):
            self.count("stale_assigned_pose")
            return
        has_pose = self.id in self.estimates()
        if has_pose and msg.reference > self.ref:
            self.count("assigned_pose_other_reference")  # I already hold a pose in a lower reference
            return
        self.assigned_seq[msg.sender] = msg.seq
        if msg.reference != self.ref:
            self.count("reference_changes")
        self.ref, self.T_world, self.cov_world, self.hops = msg.reference, msg.T_world_member, msg.cov, msg.hops
        self.cov_info = msg.cov
        self.ba_ok = True  # an adjusted pose: the pose graph does not overwrite it
        self.count("assigned_poses")
        sent = self.global_sent
        if sent is None or sent[0] != self.ref or fusion.mahalanobis2(self.T_world, sent[1], self.cov_world) > (
            self.config.global_kappa**2
        ):
            self.pending_global = True

    # -- collection and local calibration ----------------------------------------------------------------
    def _collect(self, k: int, t_ms: int, uv_i, uv_k) -> None:
        if self._short_wand(uv_i, uv_k):
            return
        ps = self.pairs.get(k)
        if ps is None:
            cam_k = self.intr[k]
            ps = self.pairs[k] = PairSet(self.config.pair_capacity, (self.cam.width, self.cam.height),
                                         (cam_k.width, cam_k.height))
        evicted = ps.add(t_ms, uv_i, uv_k, self.rng)
        if evicted is None:
            return
        # p2p's bounded sufficient statistics: evicted frames' information is folded into the edge's prior,
        # here only into the estimate this node makes from its own set
        pend = self.pending_evict.setdefault(k, [])
        pend.append(evicted)
        if len(pend) >= EVICT_BATCH:
            if k in self.set_est and k in self.own_edges:
                self._fold_evicted(k)
                self._recombine(k)
            else:
                del pend[0]
                self.count("evicted_without_estimate")

    def _recombine(self, k: int) -> None:
        # p2p's recombination (set estimate + prior) acts on this node's own estimate, then the halves fuse
        own = self.own_edges.get(k)
        if own is not None:
            self.edges[k] = own
        P2PNode._recombine(self, k)
        self.own_edges[k] = self.edges[k]
        self._fuse_edge(k)

    def _session_done(self, peers: list[int], t_s: float) -> None:
        for k in peers:
            ps = self.pairs.get(k)
            if ps is None:
                continue  # its frames moved to k when my session for another wand ended
            self._maybe_estimate(k, t_s)  # p2p's schedule: geometric in the frames seen, cold restarts
            if k < self.id and k not in self.own_edges and ps is not None and len(ps) > 0:
                # no estimate of my own from them (too few or too clustered frames): move them to the lower ID
                # (they leave my set, so each frame still lives in one set), where the edge's halves add up
                self._move_frames(k, ps)

    def _move_frames(self, k: int, ps: PairSet) -> None:
        uv_i, uv_k = ps.arrays()
        n = len(ps)
        for j0 in range(0, n, PairFramesMsg.MAX_FRAMES):
            j1 = min(n, j0 + PairFramesMsg.MAX_FRAMES)
            msg = PairFramesMsg(self.id, k, tuple(ps.t_ms[j0:j1]),
                                tuple(tuple(u.ravel()) for u in uv_i[j0:j1]),
                                tuple(tuple(u.ravel()) for u in uv_k[j0:j1]))
            self._moves.append(Unicast(k, wire.encode(msg), "pair_frames"))
        self.count("pair_frames_moved", n)
        del self.pairs[k]

    def _estimate(self, k: int, t_s: float) -> None:
        fused, own = self.edges.get(k), self.own_edges.get(k)
        if fused is not None:  # warm start from everything known about the edge, with my own sequence number
            self.edges[k] = Edge(fused.T_i_k, fused.cov, fused.n_frames, own.seq if own else 0xFFFF, True)
        P2PNode._estimate(self, k, t_s)  # on success it ends in _recombine (below): own_edges, then fusion
        self._fuse_edge(k)

    def _fuse_edge(self, k: int) -> None:
        parts = [e for e in (self.own_edges.get(k), self.peer_edges.get(k)) if e is not None]
        parts += [self.member_edges[k][h] for h in sorted(self.member_edges.get(k, {}))]
        if not parts:
            self.edges.pop(k, None)
            return
        owner, seq = k in self.own_edges, parts[0].seq
        # disjoint frames: independent estimates, information adds. A part in a wrong basin (few frames) would
        # pull the sum: parts join in order of frames, each only if it agrees with the sum so far
        order = sorted(parts, key=lambda p: -p.n_frames)
        Ts, infos, n = [order[0].T_i_k], [fusion.safe_inv(order[0].cov)], order[0].n_frames
        T, cov = order[0].T_i_k, order[0].cov
        for p in order[1:]:
            if fusion.mahalanobis2(T, p.T_i_k, cov + p.cov) > fusion.CHI2_6DOF_999:
                self.count("edge_halves_disagree")
                continue
            Ts.append(p.T_i_k)
            infos.append(fusion.safe_inv(p.cov))
            n += p.n_frames
            T, cov = fusion.fuse_se3(Ts, infos, Ts[0])
        self.edges[k] = Edge(T, cov, n, seq, owner)

    def _on_pair(self, msg: wire.PairEstimateMsg, t_s: float) -> None:
        k = msg.sender
        if msg.peer != self.id:
            return
        cur = self.peer_edges.get(k)
        if cur is not None and not _seq_newer(msg.seq, cur.seq):
            self.count("stale_pair")
            return
        T_k_i = msg.T_sender_peer
        self.peer_edges[k] = Edge(se3.inverse(T_k_i), se3.inverse_cov(T_k_i, msg.cov), msg.n_frames, msg.seq,
                                  False)
        self._fuse_edge(k)
        self._update_global(t_s)

    def _drop_neighbour(self, k: int, t_s: float) -> None:
        self.own_edges.pop(k, None)
        self.peer_edges.pop(k, None)
        self.member_edges.pop(k, None)
        P2PNode._drop_neighbour(self, k, t_s)

    def _flush(self, t_s: float) -> list:
        # p2p's flush sends self.edges[k]; send only what this node estimated from its own set
        fused = self.edges
        self.edges = {**fused, **self.own_edges}
        try:
            out = P2PNode._flush(self, t_s)
        finally:
            self.edges = fused
        res = []
        for o in out:
            if isinstance(o, Broadcast) and o.kind == "pair_estimate":  # only the peer uses it
                res.append(Unicast(wire.decode(o.payload).peer, o.payload, o.kind))
            else:
                res.append(o)
        return res

    def memory_bytes(self) -> int:
        return P2PNode.memory_bytes(self) + self._glue_memory()

    def snapshot(self) -> dict:
        d = P2PNode.snapshot(self)

        def ej(e: Edge) -> dict:
            return {"T": e.T_i_k.tolist(), "cov": e.cov.tolist(), "n": e.n_frames, "seq": e.seq}

        d["head_est_t_s"] = None if not math.isfinite(self.head_est_t_s) else self.head_est_t_s
        d["assign"] = {"t_s": None if not math.isfinite(self.assign_t_s) else self.assign_t_s,
                       "due": self.assign_due, "seq": self.assign_seq,
                       "adopted": {str(k): v for k, v in self.assigned_seq.items()}}
        d["own_edges"] = {str(k): ej(e) for k, e in self.own_edges.items()}
        d["peer_edges"] = {str(k): ej(e) for k, e in self.peer_edges.items()}
        d["member_edges"] = {str(k): {str(h): ej(e) for h, e in parts.items()}
                             for k, parts in self.member_edges.items()}
        d["member_edge_sent"] = [[a, b, seq, n] for (a, b), (seq, n) in sorted(self.member_edge_sent.items())]
        return d

    def _restore(self, d: dict) -> None:
        P2PNode._restore(self, d)

        def je(e: dict, owner: bool) -> Edge:
            return Edge(mat(e["T"]), mat(e["cov"]), int(e["n"]), int(e["seq"]), owner)

        self.head_est_t_s = -math.inf if d.get("head_est_t_s") is None else float(d["head_est_t_s"])
        a = d.get("assign", {})
        self.assign_t_s = -math.inf if a.get("t_s") is None else float(a["t_s"])
        self.assign_due = bool(a.get("due", False))
        self.assign_seq = int(a.get("seq", 0))
        self.assigned_seq = {int(k): int(v) for k, v in a.get("adopted", {}).items()}
        self.own_edges = {int(k): je(e, True) for k, e in d.get("own_edges", {}).items()}
        self.peer_edges = {int(k): je(e, False) for k, e in d.get("peer_edges", {}).items()}
        self.member_edges = {int(k): {int(h): je(e, False) for h, e in parts.items()}
                             for k, parts in d.get("member_edges", {}).items()}
        self.member_edge_sent = {(int(a), int(b)): (int(q), int(n)) for a, b, q, n in d.get("member_edge_sent", [])}


class ClusterFaithfulNode(_ClusterGlue, FaithfulNode):
    """`cluster-faithful`: the clustering with the paper's local calibration and WRLS fusion."""

    approach = "cluster-faithful"

    def __init__(self, node_id, camera, config, rng):
        FaithfulNode.__init__(self, node_id, camera, config, rng)
        self.approach = "cluster-faithful"
        self.stored: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}  # member -> this session's pairs
        self._init_cluster(rng)

    def handle(self, event) -> list:
        out = self._cluster_tick(event)
        self._expire_head_own(event.t_s)
        return out + FaithfulNode.handle(self, event)

    def _on_message(self, msg, t_s: float) -> list:
        res = self._on_cluster_message(msg, t_s)
        return FaithfulNode._on_message(self, msg, t_s) if res is None else res

    def _collect(self, k: int, t_ms: int, uv_i, uv_k) -> None:
        self.stored.setdefault(k, []).append((np.asarray(uv_i, float), np.asarray(uv_k, float)))

    def _session_done(self, peers: list[int], t_s: float) -> None:
        b = self.config.faithful_batch
        for k in peers:
            lst = self.unused.setdefault(k, [])
            for pair in self.stored.pop(k, []):
                lst.append(pair)
                if len(lst) >= b:
                    self._calibrate_one(k)
            del lst[: max(0, len(lst) - 4 * b)]  # as p2p-faithful: a failing pair keeps its newest batches

    def _calibrate_one(self, k: int) -> None:
        """The paper's local calibration (faithful.FaithfulNode) on this member's batch only."""
        saved, self.unused = self.unused, {k: self.unused[k]}
        try:
            self._local_calibration()
        except np.linalg.LinAlgError:
            # the paper's Eq. 8 normal matrix can be singular on a degenerate batch (twoview raises
            # LinAlgError, not PairFailure): a failed estimate; the batch is dropped
            self.count("pair_failures")
            saved[k].clear()
        finally:
            self.unused = saved

    def memory_bytes(self) -> int:
        n = 2 * sum(len(v) for v in self.stored.values())
        return FaithfulNode.memory_bytes(self) + n * MEAS_BYTES + self._glue_memory()

    def snapshot(self) -> dict:
        d = FaithfulNode.snapshot(self)
        d["stored"] = {str(k): [[a.ravel().tolist(), b.ravel().tolist()] for a, b in v]
                       for k, v in self.stored.items()}
        return d

    def _restore(self, d: dict) -> None:
        FaithfulNode._restore(self, d)
        self.stored = {int(k): [(mat(a).reshape(2, 2), mat(b).reshape(2, 2)) for a, b in v]
                       for k, v in d.get("stored", {}).items()}
