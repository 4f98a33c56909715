"""Cluster-based online calibration (paper 000, Sec. 4.2, Alg. 4-5) on the event-driven clustering protocol.

Cameras that see a wand form single-hop clusters around it (`clustering.ClusterProtocol` decides who is head and
who is member, one state machine per wand). docs/cluster_calibration.md states every choice; in short:

* A **member** unicasts each sighting to its head (`ClusterMeasurement`, 16 bytes, without the wand's id when
  the head has one cluster with it) and switches its receiver off: it hears only its heads' protocol broadcasts
  and unicasts addressed to it (`wants`).
* The **head** pairs its own sighting of a capture with each member's into that member's pair set, and keeps
  the multi-view frame (its own and every member's sighting). While head, every `HEAD_ESTIMATE_INTERVAL_S`, and
  when it leaves the role, it estimates the edges of its session's members on p2p's schedule; an edge whose
  frames are too few for an estimate of its own moves to the lower id (`PairFramesMsg`), where the edge's
  halves add up.
* **Ownership.** A frame enters only the set of the head that collected it, so each end of an edge owns the half
  it collected (`edges.EdgeTable`'s own part) and sends it by unicast to the other end, whose own half it fuses
  with. A head's neighbourhood adjustment gives its own half of every edge in its frames, whatever the ids, and
  the edges between its members (`MemberEdgeMsg`, unicast to both: members do not hear each other). A member
  with no edge and no pose enters the adjustment from a resection.
* The factor solve runs on the heads' frames (each collected once), without a census; epochs are twice p2p's.

`ClusterCollection` is the clustering glue both cluster approaches share (this one and the paper's
`cluster-faithful` baseline in the simulator).
"""

from __future__ import annotations

import copy
import math
import random
from dataclasses import dataclass, field
from typing import ClassVar, Protocol

import numpy as np

from camnet import wire
from camnet.brain import NeighbourDown, NeighbourUp, Output, Unicast
from camnet.geometry import se3
from camnet.node.base import CONTROL, Counters, WandSighting, broadcast
from camnet.node.cameras import PeerCameras
from camnet.node.cluster_messages import ALL_MESSAGES, ClusterMessage
from camnet.node.clustering import ClusterParams, ClusterProtocol, RoleChanged, Send, State, wand_criterion
from camnet.node.correspondences import MeasurementWindow, PairSet
from camnet.node.frames import Adjustment
from camnet.node.online import NodeState, OnlineNode

for _cls in ALL_MESSAGES:  # the clustering frames travel through the node's wire codec ([version][type][body])
    wire.register(_cls)

PROTOCOL_KIND = "protocol:"  # radio `kind` prefix of cluster-maintenance bits (the rest is data)
HEAD_ESTIMATE_INTERVAL_S = 10.0  # while head, the members' edges are estimated at most this often
LEAD_HEADROOM = 0.5  # below this fraction of its radio budget left a node declines the head role
_ACTIVE = (State.CANDIDATE, State.JOINING, State.HEAD, State.HANDING_OFF, State.MERGING)


class Collector(Protocol):
    """What a cluster approach does with what its clusters collect."""

    def captured(self, t_ms: int) -> None: ...

    def head_sighting(self, t_ms: int, target: int, uv: np.ndarray) -> None: ...

    def member_sighting(self, k: int, t_ms: int, target: int, uv_head: np.ndarray, uv_k: np.ndarray) -> None: ...

    def session_done(self, peers: list[int], t_s: float) -> None: ...


class ClusterCollection:
    """The clustering protocol, the members' uplink, the heads' collection, the receiver policy. Its state
    (roles, sessions, the head's recent sightings) is not saved: its timers are sub-second, and a restarted node
    starts idle and joins or elects again."""

    def __init__(self, node_id: int, cam, counters: Counters, cameras: PeerCameras, rng: np.random.Generator,
                 collector: Collector) -> None:
        self.node_id = node_id
        self.cam = cam
        self.count = counters
        self.cameras = cameras
        self.collector = collector
        # the election jitter's seed comes from a copy: the node's own stream stays as p2p's
        self.proto = ClusterProtocol(node_id, ClusterParams(),
                                     rng=random.Random(int(copy.deepcopy(rng).integers(2**62))),
                                     state_provider=lambda t: b"")
        self.head_own: dict[int, MeasurementWindow] = {}  # target -> the head's own recent sightings
        self.session: dict[int, set[int]] = {}  # target -> members that contributed while this node is head
        self.proto_now = -math.inf
        self.radio_nbrs: set[int] = set()  # from NeighbourUp (empty: unknown, send anyway)
        self.may_lead = True

    # -- the receiver -----------------------------------------------------------------------------------
    def wants(self, peer: int, channel: str) -> bool:
        """A node that is only a member (of one or more clusters) and does nothing else for any wand has its
        receiver off but for its heads' protocol broadcasts (beacons, HANDOFF, MERGE); everyone else listens."""
        heads = set()
        for t in self.proto.targets():
            st = self.proto.state(t)
            if st in _ACTIVE:
                return True
            if st is State.MEMBER:
                heads.add(self.proto.head_of(t))
        return not heads or (peer in heads and channel == CONTROL)

    def role(self) -> str:
        states = {self.proto.state(t).name.lower() for t in self.proto.targets()}
        for r in ("head", "candidate", "member"):
            if r in states:
                return f"cluster {r}"
        return "cluster idle"

    def heads(self) -> int:
        return sum(1 for t in self.proto.targets() if self.proto.state(t) is State.HEAD)

    def cluster_heads(self) -> dict[int, int]:
        """wand -> the head of this node's cluster for it (its own id where it is the head), for each wand it is a
        member or the head of (not while a candidate, joining or handing off: no cluster is settled then)."""
        out = {}
        for t in self.proto.targets():
            if self.proto.state(t) in (State.HEAD, State.MEMBER):
                h = self.proto.head_of(t)
                if h is not None:
                    out[int(t)] = int(h)
        return out

    def sessions(self) -> list[tuple[int, set[int]]]:
        """(wand, members that contributed) of each cluster this node heads now."""
        return [(t, self.session.get(t, set())) for t in self.proto.targets() if self.proto.state(t) is State.HEAD]

    # -- the protocol -------------------------------------------------------------------------------
    def _clock(self, t_s: float) -> float:
        self.proto_now = max(self.proto_now, t_s)
        return self.proto_now

    def _out(self, outs: list, t_s: float) -> list[Output]:
        res: list[Output] = []
        for o in outs:
            if isinstance(o, Send):
                kind = PROTOCOL_KIND + o.msg.NAME.lower()
                if o.to is not None and self.radio_nbrs and o.to not in self.radio_nbrs:
                    # e.g. JOIN to a successor named in a HANDOFF that is out of my range: a real radio loses it;
                    # the protocol's timeout then starts an election (fragmentation)
                    self.count("unicast_out_of_range")
                    continue
                res.append(broadcast(o.msg, kind, CONTROL) if o.to is None
                           else Unicast(o.to, wire.encode(o.msg), kind))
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
        peers = sorted(self.session.pop(target, set()))
        self.head_own.pop(target, None)
        self.count("head_sessions")
        self.collector.session_done(peers, t_s)

    def on_event(self, event) -> list[Output]:
        """Every event: the protocol's timers (and the radio neighbours it may unicast to)."""
        if isinstance(event, NeighbourUp):
            self.radio_nbrs.add(event.peer)
        elif isinstance(event, NeighbourDown):
            self.radio_nbrs.discard(event.peer)
        return self._out(self.proto.on_tick(self._clock(event.t_s)), event.t_s)

    # -- sightings --------------------------------------------------------------------------------------
    def on_sighting(self, ev: WandSighting) -> list[Output]:
        uv = np.asarray(ev.uv_px, dtype=float).reshape(2, 2)
        if not np.isfinite(uv).all():
            self.count("own_single_led")  # no wand-length constraint: no detection for the clustering either
            return []
        t_ms = round(ev.t_capture_s * 1000.0)
        try:
            for x in uv.ravel():
                wire._px_code(x)
        except wire.WireError:
            self.count("own_out_of_range")
            return []
        self.collector.captured(t_ms)
        now = self._clock(ev.t_s)
        crit = wand_criterion(*uv[0], *uv[1], self.cam.width, self.cam.height)
        if not self.may_lead:
            crit = 0.0  # declines the head role: ranks below every camera that sees the wand at all
        out = self._out(self.proto.on_detect(ev.target, crit, now), ev.t_s)
        st = self.proto.state(ev.target)
        if st is State.HEAD:
            self.head_own.setdefault(ev.target, MeasurementWindow()).add(t_ms, uv)
            self.collector.head_sighting(t_ms, ev.target, uv)
        elif st is State.MEMBER:
            head = self.proto.head_of(ev.target)
            same_head = [t for t in self.proto.targets() if t != ev.target and self.proto.head_of(t) == head]
            if same_head:  # the head could not tell my clusters apart: send the wand's id this time
                msg = wire.Measurement(self.node_id, t_ms, tuple(uv.ravel()), ev.target)
                self.count("member_tuples_with_descriptor")
            else:
                msg = wire.ClusterMeasurement(self.node_id, t_ms, tuple(uv.ravel()))
            out.append(Unicast(head, wire.encode(msg), "cluster_measurement"))
        else:
            self.count("own_outside_cluster")  # the paper collects only inside an active cluster
        return out

    def _member_sighting(self, k: int, t_ms: int, uv_k: np.ndarray, target: int | None, t_s: float
                         ) -> list[Output]:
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
        out = self.cameras.request(k, t_s)
        hit = self.head_own.get(target, MeasurementWindow()).get(t_ms)
        if hit is None:
            self.count("cluster_measurement_unmatched")
            return out
        if k not in self.cameras:
            self.count("correspondence_without_intrinsics")
            return out
        self.session.setdefault(target, set()).add(k)
        self.collector.member_sighting(k, t_ms, target, hit[1], uv_k)
        return out

    def on_message(self, msg, t_s: float) -> list[Output] | None:
        """Cluster traffic, or None for the node's other messages."""
        if isinstance(msg, ClusterMessage):
            return self._out(self.proto.on_message(msg, self._clock(t_s)), t_s)
        if isinstance(msg, wire.ClusterMeasurement):
            return self._member_sighting(msg.sender, msg.t_ms, np.asarray(msg.uv_px).reshape(2, 2), None, t_s)
        if isinstance(msg, wire.Measurement):  # only members send sightings in the cluster approaches
            uv = np.asarray(msg.uv_px, dtype=float).reshape(2, 2)
            if not np.isfinite(uv).all():
                return []
            return self._member_sighting(msg.sender, msg.t_ms, uv, msg.target, t_s)
        return None

    def expire(self, horizon_ms: int) -> None:
        for w in self.head_own.values():
            w.expire(horizon_ms)

    def n_measurements(self) -> int:
        return sum(len(w) for w in self.head_own.values())


# ------------------------------------------------------------------------------------------------
# The cluster node
# ------------------------------------------------------------------------------------------------
@dataclass
class ClusterState(NodeState):
    member_edges_sent: dict[tuple[int, int], tuple[int, int]] = field(default_factory=dict)  # (a, b) -> (seq, n)
    head_estimate_t_s: float = -math.inf  # the last periodic estimation while head


class ClusterNode(OnlineNode):
    approach: ClassVar[str] = "cluster"
    state_class: ClassVar[type] = ClusterState
    EPHEMERAL: ClassVar[tuple[str, ...]] = (*OnlineNode.EPHEMERAL, "collection")

    def __init__(self, node_id, camera, config, rng, state: ClusterState | None = None) -> None:
        super().__init__(node_id, camera, config, rng, state)
        self.collection = ClusterCollection(node_id, camera, self.counters, self.cameras, rng, self)
        self.collection.may_lead = self._may_lead()
        self._moves: list[Output] = []  # frames moved while handling one event, sent at its end

    @property
    def tick_s(self) -> float:
        return 0.05  # the protocol's timers are 0.1-0.7 s

    def wants(self, peer: int, channel: str) -> bool:
        if channel != CONTROL and not self.state.budget.receivers_on:
            return False
        return self.collection.wants(peer, channel)

    def _may_lead(self) -> bool:
        b = self.state.budget
        return not b.limited or b.headroom >= LEAD_HEADROOM

    def handle(self, event) -> list[Output]:
        out = self.collection.on_event(event)
        out += super().handle(event)
        moves, self._moves = self._moves, []
        return out + moves

    def _on_budget(self, ev) -> None:
        super()._on_budget(ev)
        self.collection.may_lead = self._may_lead()

    # -- collection (Collector) -------------------------------------------------------------------------
    def _on_sighting(self, ev: WandSighting) -> list[Output]:
        return self.collection.on_sighting(ev)

    def captured(self, t_ms: int) -> None:
        self.note_capture(t_ms)

    def head_sighting(self, t_ms: int, target: int, uv: np.ndarray) -> None:
        self.frames.add(t_ms, target, self.id, uv)

    def member_sighting(self, k: int, t_ms: int, target: int, uv_head: np.ndarray, uv_k: np.ndarray) -> None:
        self._collect(k, t_ms, uv_head, uv_k, estimate=False)
        self.frames.add(t_ms, target, k, uv_k)

    def session_done(self, peers: list[int], t_s: float) -> None:
        """The head role ended: its members' edges are estimated; frames too few for an estimate of its own move
        to the lower id (they leave this node's set, so each frame still lives in one set)."""
        for k in peers:
            if self.pairs.set_size(k) is None:
                continue  # its frames moved to k when this node's session for another wand ended
            self._maybe_estimate(k)
            n = self.pairs.set_size(k)
            if k < self.id and self.edges.own(k) is None and n:
                self._move_frames(k, self.pairs.take_frames(k))

    def _move_frames(self, k: int, ps: PairSet) -> None:
        uv_i, uv_k = ps.arrays()
        n = len(ps)
        for j0 in range(0, n, wire.PairFramesMsg.MAX_FRAMES):
            j1 = min(n, j0 + wire.PairFramesMsg.MAX_FRAMES)
            msg = wire.PairFramesMsg(self.id, k, tuple(ps.t_ms[j0:j1]), tuple(tuple(u.ravel()) for u in uv_i[j0:j1]),
                                     tuple(tuple(u.ravel()) for u in uv_k[j0:j1]))
            self._moves.append(Unicast(k, wire.encode(msg), "pair_frames"))
        self.counters("pair_frames_moved", n)

    def _on_collection(self, msg, t_s: float) -> list[Output] | None:
        if isinstance(msg, wire.PairFramesMsg):
            self._on_frames(msg)
            return []
        if isinstance(msg, wire.MemberEdgeMsg):
            self._on_member_edge(msg)
            return []
        return self.collection.on_message(msg, t_s)

    def _on_frames(self, msg: wire.PairFramesMsg) -> None:
        k = msg.sender
        if msg.peer != self.id or k < self.id or k not in self.cameras:
            self.counters("pair_frames_refused")  # frames move only toward the lower id, which must know k
            return
        for t_ms, a, b in zip(msg.t_ms, msg.uv_sender, msg.uv_peer, strict=True):
            self._collect(k, t_ms, np.asarray(b, dtype=float).reshape(2, 2), np.asarray(a, dtype=float).reshape(2, 2),
                          estimate=False)
        self.counters("pair_frames_adopted", len(msg.t_ms))
        self._maybe_estimate(k)

    def _on_member_edge(self, msg: wire.MemberEdgeMsg) -> None:
        if self.id not in (msg.a, msg.b) or msg.sender == self.id:
            return
        k = msg.b if self.id == msg.a else msg.a
        if self.collection.radio_nbrs and k not in self.collection.radio_nbrs:
            self.counters("member_edge_out_of_range")  # we cannot hear each other's poses: the edge is no use
            return
        if self.id == msg.a:
            T, cov = msg.T_a_b, msg.cov
        else:
            T, cov = se3.inverse(msg.T_a_b), se3.inverse_cov(msg.T_a_b, msg.cov)
        if self.edges.set_member(k, msg.sender, msg.seq, msg.n_frames, T, cov):
            self.counters("member_edges_adopted")

    def _on_tick(self, t_s: float) -> list[Output]:
        self.collection.expire(self.horizon_ms())
        if t_s - self.state.head_estimate_t_s >= HEAD_ESTIMATE_INTERVAL_S:
            # a long-lived cluster (a wand waved in one place, or a small network whose head keeps it) would
            # otherwise calibrate nothing until its head leaves: estimate on p2p's geometric schedule meanwhile
            self.state.head_estimate_t_s = t_s
            for _, members in self.collection.sessions():
                for k in sorted(members):
                    if self.pairs.set_size(k) is not None:
                        self._maybe_estimate(k)
        return super()._on_tick(t_s)

    # -- ownership --------------------------------------------------------------------------------------
    def _owns_adjusted(self, k: int) -> bool:
        return True  # a head's frames are its own: its adjustment gives its half of every edge in them

    def _peer_estimate_allowed(self, k: int) -> bool:
        return True

    def _adjust_starts(self, starts: dict[int, np.ndarray]) -> dict[int, np.ndarray]:
        exclude = {k for k, g in self.pose.state.neighbours.items() if g.reference == self.pose.reference}
        return self.frames.resect_members(starts, exclude, self.cameras.state.cameras)

    def _wants_between(self) -> bool:
        return self.config.frames.member_edges

    def _adjusted(self, res: Adjustment) -> None:
        """Edges between members from the adjustment: unicast to both members when the frames behind them
        changed. Each frame is collected by one head, so different heads' estimates of an edge share no
        frames."""
        for (a, b), e in sorted(res.between.items()):
            last = self.state.member_edges_sent.get((a, b))
            if last is not None and last[1] == e.n_frames:
                continue
            seq = 0 if last is None else (last[0] + 1) & 0xFFFF
            self.state.member_edges_sent[(a, b)] = (seq, e.n_frames)
            payload = wire.encode(wire.MemberEdgeMsg(self.id, a, b, seq, e.n_frames, e.T_own_k, e.cov))
            self._moves += [Unicast(a, payload, "member_edge"), Unicast(b, payload, "member_edge")]
            self.counters("member_edges_sent")

    def _send_edges(self, msgs: list[wire.PairEstimateMsg]) -> list[Output]:
        return [Unicast(m.peer, wire.encode(m), "pair_estimate") for m in msgs]  # only the peer uses it

    # -- reporting --------------------------------------------------------------------------------------
    def _role(self) -> str:
        return self.collection.role()

    def status(self):
        st = super().status()
        st.clusters_headed = self.collection.heads()
        st.cluster_heads = self.collection.cluster_heads()
        return st

    def _collection_measurements(self) -> int:
        return self.collection.n_measurements()

