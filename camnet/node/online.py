"""The online calibration node: the parts both approaches compose, and the flow between them.

A node is assembled from parts, each with one job and the one writer of its state (docs/p2p.md, "The node"):

| part | module | what it owns |
| --- | --- | --- |
| `cameras` | cameras.py | the neighbours' intrinsics |
| `pairs` | pairs.py | pair sets, evicted-frame priors, two-view fits |
| `edges` | edges.py | the edge table: own, peer and member estimates, fused |
| `frames` | frames.py | multi-view frames, neighbourhood adjustment, resection |
| `pose` | pose.py | the reference, the neighbours' poses, the own pose and its source |
| `factors` | factors.py | the factor solve (with `census`, p2p's frame ownership) |
| `publisher` | publish.py | what was sent and what is due |
| `moved` | moved.py | p2p: the watch for a moved camera (per-neighbour CUSUMs of the frames' residuals) |

`OnlineNode` routes events to them and carries their results from one to the next; the approaches (p2p.py,
cluster.py) add how sightings are collected and who estimates which edge, through the hooks declared here.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from camnet import wire
from camnet.brain import (
    EndOfData,
    MessageReceived,
    NeighbourDown,
    NeighbourUp,
    Output,
    RadioBudget,
    Tick,
)
from camnet.errors import ConfigError
from camnet.geometry.camera import PinholeCamera
from camnet.node.base import (
    ESTIMATE,
    SNAPSHOT_FORMAT,
    CalibrationBrain,
    CalibrationStatus,
    Counters,
    EdgeStatus,
    PoseEstimate,
    WandSighting,
    broadcast,
)
from camnet.node.cameras import PeerCameras, PeerCamerasState
from camnet.node.config import NodeConfig
from camnet.node.correspondences import MEAS_BYTES
from camnet.node.edges import EdgesState, EdgeTable, seq_newer
from camnet.node.factors import Census, CensusState, FactorSolve, FactorsState
from camnet.node.frames import Adjustment, FramesState, MultiView
from camnet.node.moved import MovedState, MoveWatch
from camnet.node.pairs import EdgeEstimator, PairsState, TwoView
from camnet.node.pose import GlobalPose, PoseState
from camnet.node.publish import Publisher, PublishState
from camnet.state import from_json, to_json

FACTORS_REJOIN = 1.5  # a node that left the factor solve for its budget rejoins above this × min_headroom
NBHD_SIGMA_RATIO = 2.0  # an adjustment whose σ exceeds this × the pairs' median σ disagrees with them
MOVED_REPEATS = 3  # a MovedMsg goes out this many times, broadcast.min_interval_s apart (a lost one is repaired)


@dataclass
class BudgetView:
    """The body's radio budget as last told (`RadioBudget`)."""

    limited: bool = False
    headroom: float = 1.0
    receivers_on: bool = True


@dataclass
class NodeState:
    counters: Counters = field(default_factory=Counters)
    cameras: PeerCamerasState = field(default_factory=PeerCamerasState)
    pairs: PairsState = field(default_factory=PairsState)
    edges: EdgesState = field(default_factory=EdgesState)
    frames: FramesState = field(default_factory=FramesState)
    pose: PoseState | None = None
    factors: FactorsState = field(default_factory=FactorsState)
    census: CensusState = field(default_factory=CensusState)
    publish: PublishState = field(default_factory=PublishState)
    moved: MovedState = field(default_factory=MovedState)
    t_capture_ms: int = -(2**62)  # the latest capture time seen: what has all its sightings is older than it
    budget: BudgetView = field(default_factory=BudgetView)
    ended: bool = False  # EndOfData came


class OnlineNode(CalibrationBrain):
    """The parts and their flow; subclasses collect sightings (`_on_sighting`, `_on_collection`) and say who
    estimates what (`_owns_adjusted`, `_peer_estimate_allowed`, `_send_edges`)."""

    state_class: ClassVar[type] = NodeState
    uses_census: ClassVar[bool] = False
    watches_moves: ClassVar[bool] = False  # the approach runs the watch for a moved camera (moved.py)
    # attributes a restored node starts afresh (not saved): the residual is the next adjustment's (status only)
    EPHEMERAL: ClassVar[tuple[str, ...]] = ("residual",)

    def __init__(self, node_id: int, camera: PinholeCamera, config: NodeConfig, rng: np.random.Generator,
                 state: NodeState | None = None) -> None:
        super().__init__(node_id)
        if config.approach != self.approach:
            raise ConfigError(f"a {self.approach} node needs a {self.approach} config, found {config.approach!r}")
        self.cam = camera
        self.config = config
        self.rng = rng
        self.state = st = state or self.state_class()
        if st.pose is None:
            st.pose = PoseState(node_id)
        self.counters = st.counters
        c = self.counters
        self.cameras = PeerCameras(node_id, camera, st.cameras)
        self.pairs = EdgeEstimator(camera, config, rng, c, st.pairs)
        self.edges = EdgeTable(node_id, c, self._edge_changed, st.edges)
        self.frames = MultiView(node_id, camera, config, rng, c, st.frames)
        self.pose = GlobalPose(node_id, c, self.edges, self.cameras, self.frames, self._reference_changed,
                               config.broadcast.heartbeat_s, st.pose)
        self.census = Census(node_id, config.factors.census_interval_s, st.census) if self.uses_census else None
        self.factors = (FactorSolve(node_id, camera, config, c, self.pose, self.cameras, self.frames, self.census,
                                    self._factor_moved, st.factors) if config.factors.enabled else None)
        if self.census is not None and self.factors is not None:
            self.frames.keep = self.census.owns_each  # a full set gives up the frames others count first
        self.publisher = Publisher(node_id, config.broadcast, self.edges, self.pose, st.publish)
        self.moved = (MoveWatch(node_id, camera, config.moved, config.wand_length_m, st.moved)
                      if self.watches_moves and config.moved.enabled else None)
        self.residual: dict | None = None  # the own camera's in the last adjustment (status)

    @property
    def tick_s(self) -> float:
        # the Chebyshev solve's pose steps come half an iteration after its factor steps
        return 0.5 if self.factors is None else min(0.5, 0.5 * self.config.factors.cheb_interval_s)

    # -- wiring between the parts -----------------------------------------------------------------------
    def _edge_changed(self, k: int) -> None:
        self.pose.mark_dirty()

    def _reference_changed(self) -> None:
        if self.factors is not None:
            self.factors.reset()

    def _factor_moved(self) -> None:
        self.publisher.pose_moved()  # the next epoch's factors are linearised at it

    # -- events -----------------------------------------------------------------------------------------
    def handle(self, event) -> list[Output]:
        out = self.cameras.first_event(event.t_s)
        if isinstance(event, WandSighting):
            out += self._on_sighting(event)
        elif isinstance(event, MessageReceived):
            msg = self.decode(event)
            if msg is not None:
                out += self._on_message(msg, event.src, event.t_s)
        elif isinstance(event, Tick):
            out += self._on_tick(event.t_s)
        elif isinstance(event, NeighbourUp):
            self._neighbour_up(event.peer)
        elif isinstance(event, NeighbourDown):
            self._neighbour_down(event.peer)
        elif isinstance(event, EndOfData):
            self.state.ended = True
            self._recompute(event.t_s)
        elif isinstance(event, RadioBudget):
            self._on_budget(event)
        return out + self._flush(event.t_s)

    def _on_message(self, msg, src: int, t_s: float) -> list[Output]:
        out = self._on_collection(msg, t_s)
        if out is not None:
            return out
        if isinstance(msg, wire.IntrinsicsMsg):
            return self.cameras.on_message(msg, t_s)
        if isinstance(msg, wire.PairEstimateMsg):
            self._on_pair(msg)
        elif isinstance(msg, wire.GlobalPoseMsg):
            floor = self.state.moved.pose_seq_floor.get(msg.sender)
            if floor is not None and msg.sender not in self.pose.state.neighbours and not seq_newer(msg.seq, floor):
                self.counters("stale_global_after_move")  # sent before the sender's camera moved
                return []
            if self.pose.on_neighbour_pose(msg, t_s) and self.factors is not None:
                self.factors.forget_pose(msg.sender)  # its messages start afresh in its new reference
        elif isinstance(msg, wire.MovedMsg):
            self._on_moved(msg)
        elif isinstance(msg, wire.FrameCensusMsg):
            if self.census is not None and self.factors is not None:
                self.census.on_message(msg, self.horizon_ms())
        elif isinstance(msg, (wire.FactorMsg, wire.SolveStepMsg, wire.GaugeMsg)):
            if self.factors is None:
                self.counters("factors_off_ignored")
            elif isinstance(msg, wire.FactorMsg):
                self.factors.on_factor(msg)
            elif isinstance(msg, wire.SolveStepMsg):
                return self.factors.on_solve_step(msg, src, t_s)
            else:
                return self.factors.on_gauge(msg)
        else:
            self.counters("ignored_type")
        return []

    def _on_pair(self, msg: wire.PairEstimateMsg) -> None:
        """The other end's own estimate of our edge."""
        k = msg.sender
        if msg.peer != self.id:
            return  # an edge between two other nodes
        if not self._peer_estimate_allowed(k):
            self.counters("pair_from_non_owner")
            return
        self.edges.set_peer(k, msg.seq, msg.n_frames, msg.T_sender_peer, msg.cov)

    def _neighbour_up(self, peer: int) -> None:
        """A new radio neighbour (nothing to do by default)."""

    def _neighbour_down(self, k: int) -> None:
        self.pose.drop_neighbour(k)
        self.edges.drop(k)
        if self.factors is not None:
            self.factors.drop_neighbour(k)

    def _on_budget(self, ev: RadioBudget) -> None:
        self.state.budget = BudgetView(ev.limited, ev.headroom, ev.receivers_on)
        if self.factors is not None:
            fc = self.config.factors
            st = self.factors.state
            if st.active and ev.limited and ev.headroom < fc.min_headroom:
                self.factors.set_active(False)
            elif not st.active and (not ev.limited or ev.headroom >= FACTORS_REJOIN * fc.min_headroom):
                self.factors.set_active(True)

    # -- the capture clock ------------------------------------------------------------------------------
    def note_capture(self, t_ms: int) -> None:
        self.state.t_capture_ms = max(self.state.t_capture_ms, t_ms)

    def horizon_ms(self) -> int:
        """Capture times older than this (ms) have all the sightings they will get. Windows expire by capture
        time, not by the event clock, so a body whose frames reach the node late still pairs them."""
        return int(self.state.t_capture_ms - 1000.0 * self.config.match_window_s)

    # -- edges --------------------------------------------------------------------------------------
    def _two_view(self, k: int, est: TwoView | None) -> None:
        """A new two-view estimate of an edge this node estimates."""
        if est is not None and self.edges.set_two_view(k, est.T_i_k, est.cov, est.n_frames):
            self.publisher.consider_edge(k)

    def _collect(self, k: int, t_ms: int, uv_i: np.ndarray, uv_k: np.ndarray, *, estimate: bool) -> None:
        """A correspondence with neighbour k into its pair set."""
        cam_k = self.cameras.get(k)
        if cam_k is None:
            self.counters("correspondence_without_intrinsics")
            return
        self._two_view(k, self.pairs.add(k, t_ms, uv_i, uv_k, cam_k, self.edges.T_now, estimate=estimate))

    def _maybe_estimate(self, k: int) -> None:
        cam_k = self.cameras.get(k)
        if cam_k is not None:
            self._two_view(k, self.pairs.maybe_estimate(k, cam_k, self.edges.T_now))

    def _adjust(self, t_s: float) -> None:
        """The neighbourhood adjustment of the edges this node owns, from the current edges. A node that owns none
        of them (p2p: every neighbour's id is lower) fits the wands at its edges as they are, for its residual
        alone (status)."""
        cams = self.cameras.state.cameras
        starts = {k: self.edges.get(k).T_i_k for k in self.edges if k in cams}
        if not starts:
            self.frames.started(t_s)
            return
        if not any(self._owns_adjusted(k) for k in starts):
            res = self.frames.adjust(t_s, starts, cams, False, held=True)
            if res is not None:
                self.counters("nbhd_ba_residual_only")
                self._note_residual(res, t_s, False)
            return
        starts = self._adjust_starts(starts)
        res = self.frames.adjust(t_s, starts, cams, self._wants_between())
        if res is None:
            return
        sigmas = [f.sigma_px for f in self.pairs.state.fits.values()]
        if sigmas and res.sigma_px > NBHD_SIGMA_RATIO * float(np.median(sigmas)):
            self.counters("nbhd_ba_rejected")  # the frames do not agree with the starting edges: keep the pairs
            self._note_residual(res, t_s, False)
            return
        self.counters("nbhd_ba")
        self._note_residual(res, t_s, True)
        for k, e in res.edges.items():
            if self._owns_adjusted(k):
                self.edges.set_adjusted(k, e.T_own_k, e.cov, e.n_frames)
                self.publisher.consider_edge(k)
        self._adjusted(res)

    def _note_residual(self, res: Adjustment, t_s: float, taken: bool) -> None:
        self.residual = {**res.residual, "t_s": t_s, "taken": taken}

    # -- the tick -------------------------------------------------------------------------------------
    def _on_tick(self, t_s: float) -> list[Output]:
        out: list[Output] = []
        if self.factors is not None:
            if self.census is not None:
                out += self.census.tick(t_s, self.horizon_ms(), self.frames.local.t_ms)
            out += self.factors.tick(t_s)
        if self.pose.state.dirty:
            self._recompute(t_s)
        if self.frames.adjustment_due(t_s):
            self._adjust(t_s)
        seen = self.frames.local.total_seen
        joined = self.frames.mature(self.horizon_ms())
        if self.census is not None and self.factors is not None:
            self.census.note(joined)
        if self.moved is not None:
            out += self._watch_moves(t_s)
        if self.frames.local.total_seen > seen and self.frames.resection_due(t_s):
            self.pose.mark_dirty()  # new frames for a resection or its refinement
        self._expire(t_s)
        self.publisher.heartbeat(t_s)
        return out

    # -- a moved camera (moved.py) ---------------------------------------------------------------------
    def _watch_moves(self, t_s: float) -> list[Output]:
        """Score the frames that just joined against the posed neighbours; on a move of the own camera, drop its
        evidence and announce it (`MOVED_REPEATS` times)."""
        mst = self.moved.state
        est = self.pose.estimate()
        if est is not None and mst.t_detected_s is not None and mst.t_recalibrated_s is None:
            mst.t_recalibrated_s = t_s
        if est is not None:
            posed = self.pose.posed(est.reference)
            cams = self.cameras.state.cameras
            t_ms = self.moved.score(self.frames.matured, est.T_world_cam, est.cov, est.reference, posed, cams)
            if t_ms is not None:
                self.counters("moved_detected")
                self.moved.moved(t_s, t_ms, MOVED_REPEATS)
                self._forget_own()
        if mst.announce_left > 0 and t_s - mst.t_announced_s >= self.config.broadcast.min_interval_s:
            mst.announce_left -= 1
            mst.t_announced_s = t_s
            return [broadcast(wire.MovedMsg(self.id, mst.moves), "moved", ESTIMATE)]
        return []

    def _forget_own(self) -> None:
        """The own camera moved: every correspondence, edge and frame, and the pose they gave, are of the pose
        before the move. The neighbours' poses and intrinsics stay; the node calibrates again from new frames (a
        resection into the network's frame first, docs/p2p.md step 9)."""
        st = self.edges.state
        for k in sorted(set(st.own) | set(st.peer) | set(st.member)):
            self.edges.drop(k, moved=True)
        self.pairs.drop_all()
        self.frames.forget()
        self._forget_own_collection()
        self.pose.forget_own_pose()
        self.publisher.forget()
        self.residual = None

    def _on_moved(self, msg: wire.MovedMsg) -> None:
        """A neighbour's camera moved: what this node holds of its sightings, its edge and its pose is of its pose
        before the move (its next pose message brings the moved one)."""
        k = msg.sender
        mst = self.state.moved
        if k in mst.heard and not seq_newer(msg.moves, mst.heard[k]):
            return  # a repeat
        mst.heard[k] = msg.moves
        self.counters("neighbour_moved")
        g = self.pose.state.neighbours.get(k)
        if g is not None:
            mst.pose_seq_floor[k] = g.seq
        self.edges.drop(k, moved=True)
        self._neighbour_down(k)
        self._neighbour_up(k)
        self.pairs.drop(k)
        self.frames.forget(k)
        self.publisher.forget(k)
        if self.moved is not None:
            self.moved.reset_pair(k)
        self.pose.mark_dirty()

    def _forget_own_collection(self) -> None:
        """Drop the own sightings waiting to be paired (p2p's windows)."""

    def _recompute(self, t_s: float) -> None:
        self.pose.recompute(t_s)
        self.publisher.consider_pose()

    def _flush(self, t_s: float) -> list[Output]:
        edges, pose = self.publisher.flush(t_s)
        out = self._send_edges(edges)
        if pose is not None:
            out.append(broadcast(pose, "global_pose"))
            if self.factors is not None:
                self.factors.note_published(pose.seq, pose.T_world_sender)
        return out

    # -- hooks of the approaches ----------------------------------------------------------------------
    @abc.abstractmethod
    def _on_sighting(self, ev: WandSighting) -> list[Output]:
        """The own camera's sighting."""

    @abc.abstractmethod
    def _on_collection(self, msg, t_s: float) -> list[Output] | None:
        """A message of the approach's collection (sightings, cluster control); None for the shared ones."""

    @abc.abstractmethod
    def _owns_adjusted(self, k: int) -> bool:
        """Does the neighbourhood adjustment give this node's estimate of the edge to k?"""

    @abc.abstractmethod
    def _peer_estimate_allowed(self, k: int) -> bool:
        """May neighbour k send its own estimate of our edge?"""

    @abc.abstractmethod
    def _send_edges(self, msgs: list[wire.PairEstimateMsg]) -> list[Output]:
        """The own edge estimates due, as outputs."""

    def _adjust_starts(self, starts: dict[int, np.ndarray]) -> dict[int, np.ndarray]:
        return starts

    def _wants_between(self) -> bool:
        return False

    def _adjusted(self, res: Adjustment) -> None:
        """After an adjustment was taken (the cluster head sends its members' edges)."""

    def _expire(self, t_s: float) -> None:
        """Drop collection data past the match window."""

    # -- reporting ------------------------------------------------------------------------------------
    def estimates(self) -> dict[int, PoseEstimate]:
        e = self.pose.estimate()
        return {} if e is None else {self.id: e}

    def _role(self) -> str:
        return "reference" if self.pose.is_reference else "peer"

    def status(self) -> CalibrationStatus:
        edges = {}
        nbrs = sorted(set(self.edges) | set(self.pairs.state.sets) | set(self.cameras.state.cameras))
        for k in nbrs:
            e = self.edges.get(k)
            edges[k] = EdgeStatus(owner=self._estimates_edge(k), correspondences=self.pairs.set_size(k),
                                  calibrated=e is not None, frames=None if e is None else int(e.n_frames))
        est = self.pose.estimate()
        if self.factors is None:
            solver = "pose graph"
        elif not self.factors.state.active:
            solver = "pose graph (radio budget)"
        else:
            solver = "factors"
        return CalibrationStatus(self.name, self.id, dict(self.counters), self.memory_bytes(), self.approach,
                                 self._role(), est, "" if est is None else self.pose.state.source, solver, edges,
                                 self.config.wand_length_m, residual=None if self.residual is None
                                 else dict(self.residual),
                                 moved=None if self.moved is None else self.moved.status())

    def _estimates_edge(self, k: int) -> bool:
        """Is this node the one that estimates the edge to k (status)?"""
        return self.edges.own(k) is not None

    def memory_bytes(self) -> int:
        n = self.pairs.n_measurements() + self.frames.n_measurements() + self._collection_measurements()
        extra = 0 if self.factors is None else self.factors.memory_bytes()
        if self.census is not None and self.factors is not None:
            extra += self.census.memory_bytes()
        return n * MEAS_BYTES + extra

    def _collection_measurements(self) -> int:
        return 0

    # -- persistence ----------------------------------------------------------------------------------
    def snapshot(self) -> dict:
        return {"format": SNAPSHOT_FORMAT, "approach": self.approach, "id": self.id, "camera": to_json(self.cam),
                "config": self.config.to_dict(), "rng": self.rng.bit_generator.state, "state": to_json(self.state)}

    @classmethod
    def _restore_snapshot(cls, d: dict) -> OnlineNode:
        cfg = NodeConfig.from_dict(d["config"])
        return cls(int(d["id"]), from_json(PinholeCamera, d["camera"]), cfg, rng_from_state(d["rng"]),
                   from_json(cls.state_class, d["state"]))


def rng_from_state(state: dict[str, Any]) -> np.random.Generator:
    bg = getattr(np.random, state["bit_generator"])()
    bg.state = state
    return np.random.Generator(bg)
