"""The global pose: the reference frame (a min-id flood with loop freedom) and the node's pose in it.

* **Reference.** The lowest id reachable over edges is the reference (the paper's reference index, Alg. 2), with
  one exception: a camera that nobody is posed in the frame of yet, and that has edges into a settled frame (its
  reference has numbered `SETTLED_REF_SEQ` messages), joins that frame instead of founding its own. A camera the
  wand reaches late would otherwise move every camera into a frame whose only anchor is its few frames, and restart
  the factor solve from the pose graph there; the network's frame is the lowest id's among the cameras that
  calibrate before a frame has settled, and it does not move under its users afterwards. The
  reference numbers its pose messages (`ref_seq`), and every node's pose messages carry the newest number it
  heard from a neighbour in its reference. A node keeps its reference while a neighbour in it remains and what
  they say carries a newer number within `REF_EXPIRY_HEARTBEATS` heartbeats (silence keeps it: a cluster
  member's receiver is off most of the time); otherwise it has lost it, and takes it back only with a number
  newer than the one it lost it at. Numbers start only at the reference and travel only over real paths to it,
  so nodes cut off from it cannot hold each other in it past the expiry (count-to-infinity, as in
  distance-vector routing, is what destination sequence numbers prevent in DSDV and Babel). Why numbers rather
  than hop counts alone: a rule "only a neighbour closer than me carries my reference" drops a whole subtree
  whenever one path high in it grows longer, and in a large network paths change all the time.
* **Pose graph.** Each neighbour k with an edge and a pose in the reference gives a candidate
  T_world_i = T_world_k T_cam_k_cam_i with covariance Σ_edge ⊕ Σ_k. The parents (the neighbours closest to the
  reference) decide: their candidates are fused after a χ² gate that drops one disagreeing with the others; every
  other candidate joins only if it agrees with that fusion (χ² 99.9 %). With every candidate equal in the gate, a
  group of nodes sharing an error (from an early edge or a resection) outvotes its one correct parent and keeps
  the error for good. The pose minimises Σ ‖log(C_k T⁻¹)‖² over the kept candidates, weighted by each one's full
  information. Its reported covariance is the covariance intersection of the kept candidates (consistent for any
  correlation between neighbours' poses, which share paths); the information sum (`cov_info`) sets only the
  broadcast threshold.
* **Sources.** The pose comes from the pose graph unless a source that knows more holds it: the factor solve
  (`factors.FactorSolve`, which writes through `take_factor_pose`), or a resection for a node with no edge into a
  reference its neighbours are posed in (`frames.MultiView`), refined while no edge gives a candidate.

The one writer of the pose, the reference and the neighbours' poses as heard.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from camnet import wire
from camnet.geometry import se3
from camnet.node import factor_math, fusion
from camnet.node.base import Counters, PoseEstimate
from camnet.node.cameras import PeerCameras
from camnet.node.edges import EdgeTable, seq_newer
from camnet.node.frames import MultiView

REF_EXPIRY_HEARTBEATS = 3  # neighbours still without a newer number this many heartbeats after it last
#                             advanced: the reference is lost (two of its messages may be lost on the way)
GRAPH, RESECTION, FACTORS = "pose graph", "resection", "factors"
SETTLED_REF_SEQ = 4  # a frame whose reference has numbered this many messages (≥ 4 heartbeats, a minute by default)
#                      is settled: a camera arriving with no one in its own frame joins it instead of founding one


@dataclass
class NeighbourPose:
    reference: int
    T_world: np.ndarray
    cov: np.ndarray
    hops: int
    seq: int
    ref_seq: int
    t_heard_s: float


@dataclass
class PoseState:
    reference: int
    T_world_cam: np.ndarray = field(default_factory=lambda: np.eye(4))
    cov: np.ndarray = field(default_factory=lambda: np.zeros((6, 6)))  # reported (covariance intersection)
    cov_info: np.ndarray = field(default_factory=lambda: np.zeros((6, 6)))  # what the inputs resolve
    hops: int = 0
    source: str = GRAPH
    neighbours: dict[int, NeighbourPose] = field(default_factory=dict)
    ref_seq: int = 0  # the reference's newest message number heard (the reference: its own count)
    t_ref_seq_s: float = 0.0  # when ref_seq last advanced
    own_ref_seq: int = 0  # this node's count of its messages while it is the reference (never restarts)
    lost_ref: tuple[int, int, float] | None = None  # (reference, its ref_seq, t_s) when it was lost
    dirty: bool = False  # inputs changed since the last recomputation
    published: tuple[np.ndarray, np.ndarray] | None = None  # the factor solve's pose as last published


class GlobalPose:
    """`on_reference_change()` is called when the reference changes (the factor solve starts afresh)."""

    def __init__(self, node_id: int, counters: Counters, edges: EdgeTable, cameras: PeerCameras,
                 frames: MultiView | None, on_reference_change: Callable[[], None], heartbeat_s: float,
                 state: PoseState | None = None) -> None:
        self.node_id = node_id
        self.ref_expiry_s = REF_EXPIRY_HEARTBEATS * heartbeat_s
        self.count = counters
        self.edges = edges
        self.cameras = cameras
        self.frames = frames  # None: no multi-view frames (the offline baseline), so no resection
        self.on_reference_change = on_reference_change
        self.state = state or PoseState(node_id)

    # -- reading ----------------------------------------------------------------------------------------
    @property
    def reference(self) -> int:
        return self.state.reference

    @property
    def is_reference(self) -> bool:
        return self.state.reference == self.node_id

    def has_pose(self) -> bool:
        """Something gives this node a pose (an edge, or a source that holds it)."""
        return bool(self.edges.fused) or self.state.source != GRAPH

    def estimate(self) -> PoseEstimate | None:
        """The published pose, or None (no pose; or the own frame while no neighbour is posed)."""
        st = self.state
        if not self.has_pose() or (self.is_reference and not st.neighbours):
            return None
        T, C = st.published if (st.source == FACTORS and st.published is not None) else (st.T_world_cam, st.cov)
        return PoseEstimate(st.reference, T.copy(), C.copy(), st.hops)

    def posed(self, reference: int | None = None) -> dict[int, NeighbourPose]:
        """The neighbours posed in `reference` (default: mine) whose camera models are known."""
        ref = self.state.reference if reference is None else reference
        return {k: g for k, g in self.state.neighbours.items() if g.reference == ref and k in self.cameras}

    # -- inputs -----------------------------------------------------------------------------------------
    def on_neighbour_pose(self, msg: wire.GlobalPoseMsg, t_s: float) -> bool:
        """A neighbour's pose. Returns True when it moved to another reference than the one it had."""
        cur = self.state.neighbours.get(msg.sender)
        if cur is not None and cur.reference == msg.reference and not seq_newer(msg.seq, cur.seq):
            self.count("stale_global")
            return False
        self.state.neighbours[msg.sender] = NeighbourPose(msg.reference, msg.T_world_sender, msg.cov, msg.hops,
                                                          msg.seq, msg.ref_seq, t_s)
        self.state.dirty = True  # the resection and the refinement use every posed neighbour
        return cur is not None and cur.reference != msg.reference

    def mark_dirty(self) -> None:
        self.state.dirty = True  # recomputed at the next tick: many inputs change between two ticks

    def drop_neighbour(self, k: int) -> None:
        self.state.neighbours.pop(k, None)

    # -- the pose ---------------------------------------------------------------------------------------
    def recompute(self, t_s: float) -> None:
        st = self.state
        st.dirty = False
        if st.lost_ref is not None and t_s - st.lost_ref[2] > 2.0 * self.ref_expiry_s:
            st.lost_ref = None  # every node that held it at that number has lost it too by now
        linked = [k for k in self.edges if k in st.neighbours]
        old_ref = st.reference
        kept, lost_now = [], False
        if st.reference != self.node_id:
            if not self._reference_alive(t_s):
                st.lost_ref, lost_now = (st.reference, st.ref_seq, t_s), True
                self.count("reference_lost")
            elif st.source != GRAPH or any(st.neighbours[k].reference == st.reference for k in linked):
                kept = [st.reference]
            # else alive, but no edge into it: a resection (below) may keep the node in it
        new_ref = min([self.node_id] + kept + [st.neighbours[k].reference for k in linked if self._may_join(k)])
        if new_ref == self.node_id and not self._frame_in_use():
            settled = self._settled_frames(linked)
            if settled:  # a late camera joins the network's frame rather than move everyone into its own
                new_ref = min(settled)
        if self.frames is not None:
            # posed neighbours in a lower reference than any edge reaches: resect into it
            lower = [g.reference for k, g in st.neighbours.items()
                     if k in self.cameras and g.reference < new_ref and self._may_join(k)]
            if lower and self._resect(t_s, min(lower)):
                new_ref = st.reference
        if new_ref != old_ref:
            self.on_reference_change()  # the solve's messages are in the old reference's frame
            if st.source == FACTORS:
                st.source = GRAPH
            st.published = None
        if new_ref == self.node_id:
            st.source = GRAPH
            st.reference, st.T_world_cam, st.hops = self.node_id, np.eye(4), 0
            st.cov = np.zeros((6, 6))
            st.cov_info = np.zeros((6, 6))
        elif new_ref != st.reference or (st.source != FACTORS and (
                st.source != RESECTION or any(st.neighbours[k].reference == new_ref for k in linked))):
            self._pose_graph(linked, new_ref)
        if self.frames is not None and st.reference != self.node_id and st.source == RESECTION:
            self._refine(t_s)  # a resected pose, while no edge gives a candidate
        if st.reference != old_ref:
            self.count("reference_changes")
        if st.reference != self.node_id and (st.reference != old_ref or lost_now):
            st.ref_seq = self._newest_ref_seq(self._in_reference())  # joined, or resected back with a newer one
            st.t_ref_seq_s = t_s
        if st.lost_ref is not None and st.reference <= st.lost_ref[0]:
            st.lost_ref = None
        if st.reference != self.node_id and st.source != GRAPH:
            # a held pose's distance from the reference follows its neighbours' (the pose graph sets its own)
            hops = [st.neighbours[k].hops for k in self._in_reference()]
            if hops:
                st.hops = 1 + min(hops)

    def _frame_in_use(self) -> bool:
        """Is a neighbour posed in this node's own frame?"""
        return any(g.reference == self.node_id for k, g in self.state.neighbours.items() if k != self.node_id)

    def _settled_frames(self, linked: list[int]) -> list[int]:
        """The other frames my linked neighbours are posed in whose reference has numbered at least
        `SETTLED_REF_SEQ` messages (one per heartbeat at least: the frame has lived about a minute)."""
        st = self.state
        return [g.reference for k in linked if (g := st.neighbours[k]).reference != self.node_id
                and self._may_join(k) and g.ref_seq >= SETTLED_REF_SEQ]

    def _in_reference(self) -> list[int]:
        """The neighbours posed in my reference."""
        return [k for k, g in self.state.neighbours.items() if g.reference == self.state.reference]

    def _newest_ref_seq(self, ks: list[int]) -> int:
        """The newest of the reference's numbers neighbours `ks` carry (the current one if none)."""
        newest = None
        for k in ks:
            s = self.state.neighbours[k].ref_seq
            if newest is None or seq_newer(s, newest):
                newest = s
        return self.state.ref_seq if newest is None else newest

    def _reference_alive(self, t_s: float) -> bool:
        """Advance the reference's number from the neighbours in it; False when none remains or what they said
        more than the expiry after the number last advanced still has no newer one (the reference is cut off from
        me). A node that hears nothing (a cluster member with its receiver off) keeps its reference. Any neighbour
        in the reference may carry its number, whether or not this node has an edge to it: the number proves a
        path to the reference."""
        st = self.state
        ks = self._in_reference()
        if not ks:
            return False
        newest = self._newest_ref_seq(ks)
        if seq_newer(newest, st.ref_seq):
            st.ref_seq, st.t_ref_seq_s = newest, t_s
        return max(st.neighbours[k].t_heard_s for k in ks) - st.t_ref_seq_s <= self.ref_expiry_s

    def stamp_ref_seq(self) -> int:
        """The reference's number for a pose message going out: the reference counts its own messages."""
        st = self.state
        if self.is_reference:
            st.own_ref_seq = (st.own_ref_seq + 1) & 0xFFFF
            return st.own_ref_seq
        return st.ref_seq

    def _pose_graph(self, linked: list[int], new_ref: int) -> None:
        st = self.state
        Cs, fulls, hops = [], [], []
        for k in linked:
            g = st.neighbours[k]
            if g.reference != new_ref:
                continue
            e = self.edges.get(k)
            C, _, cov_full = fusion.candidate_from_neighbour(g.T_world, g.cov, e.T_i_k, e.cov)
            Cs.append(C)
            fulls.append(cov_full)
            hops.append(g.hops)
        # the neighbours closest to the reference (the parents) decide; the others refine the pose only where they
        # agree with the parents: a group of nodes that share an error cannot outvote a correct parent
        h_parent = min(hops)
        parents = [j for j in range(len(Cs)) if hops[j] == h_parent]
        T_first = Cs[parents[int(np.argmin([np.trace(fulls[j]) for j in parents]))]]
        keep = [parents[j] for j in fusion.gate_candidates([Cs[j] for j in parents], [fulls[j] for j in parents],
                                                           T_first)]
        infos = [fusion.safe_inv(F) for F in fulls]
        T0, cov_parents = fusion.fuse_se3([Cs[j] for j in keep], [infos[j] for j in keep], T_first)
        keep += [j for j in range(len(Cs)) if hops[j] != h_parent
                 and fusion.mahalanobis2(Cs[j], T0, fulls[j] + cov_parents) <= fusion.CHI2_6DOF_999]
        # weights: each candidate's full information (edge ⊕ the neighbour's own uncertainty), so a neighbour close
        # to the reference outweighs one far from it; weighting by the edge alone is the Jacobi iteration of the
        # pose graph, whose slow modes (the network bending about the reference) outlive a run
        st.T_world_cam, st.cov_info = fusion.fuse_se3([Cs[j] for j in keep], [infos[j] for j in keep], T0)
        st.cov = fusion.covariance_intersection([fulls[j] for j in keep])
        st.source = GRAPH
        st.reference = new_ref
        st.hops = 1 + h_parent  # a parent is always kept

    def _may_join(self, k: int) -> bool:
        """May neighbour k bring me into its reference? Not into one I lost, unless with a newer number."""
        g = self.state.neighbours[k]
        lost = self.state.lost_ref
        return lost is None or g.reference != lost[0] or seq_newer(g.ref_seq, lost[1])

    def _resect(self, t_s: float, ref: int) -> bool:
        """A pose in reference `ref` from the neighbours posed in it, then refined. True when this node now holds
        a pose in `ref`."""
        st = self.state
        if not self.frames.resection_due(t_s):
            return False
        posed = self.posed(ref)
        cams = {k: self.cameras.get(k) for k in posed}
        T0 = self.frames.resect(t_s, cams, {k: g.T_world for k, g in posed.items()})
        if T0 is None:
            return False
        prev = (st.reference, st.T_world_cam, st.hops, st.source)
        st.reference, st.T_world_cam = ref, T0
        st.hops = 1 + min(g.hops for g in posed.values())
        st.source = GRAPH
        self._refine(t_s)
        if st.source != RESECTION:
            st.reference, st.T_world_cam, st.hops, st.source = prev
            return False
        self.count("resections")
        return True

    def _refine(self, t_s: float) -> None:
        """The own pose refined with the posed neighbours held fixed; a failure gives the pose back to the
        pose graph."""
        st = self.state
        posed = {k: g for k, g in self.posed().items() if k != self.node_id}
        res = self.frames.refine(t_s, st.T_world_cam, {k: self.cameras.get(k) for k in posed},
                                 {k: g.T_world for k, g in posed.items()}, {k: g.cov for k, g in posed.items()})
        if res is None:
            return
        if res is False:
            st.source = GRAPH
            return
        st.T_world_cam, st.cov, st.cov_info = res.T_world_cam, res.cov, res.cov_conditional
        st.source = RESECTION

    def forget_own_pose(self) -> None:
        """The own camera moved (camnet/node/moved.py): no pose until new edges or a resection give one; the
        neighbours' poses stay."""
        st = self.state
        st.reference, st.T_world_cam, st.hops, st.source = self.node_id, np.eye(4), 0, GRAPH
        st.cov, st.cov_info = np.zeros((6, 6)), np.zeros((6, 6))
        st.published, st.lost_ref, st.dirty = None, None, True
        self.on_reference_change()

    def take_factor_pose(self, T_cw: np.ndarray, info_cw: np.ndarray) -> None:
        """The factor solve's pose (T_cam_world, with `info_cw` the information that sets the broadcast
        threshold)."""
        st = self.state
        st.T_world_cam = se3.inverse(T_cw)
        # the solve's block of H treats the neighbours' poses as known and is overconfident: the pose reports the
        # pose graph's covariance (the covariance intersection of its candidates), which bounds the error
        st.cov_info = factor_math.cov_wc_from_info_cw(st.T_world_cam, info_cw)
        fulls = [fusion.candidate_from_neighbour(g.T_world, g.cov, e.T_i_k, e.cov)[2]
                 for k in self.edges
                 if (e := self.edges.get(k)) is not None and (g := st.neighbours.get(k)) is not None
                 and g.reference == st.reference]
        st.cov = fusion.covariance_intersection(fulls) if fulls else st.cov_info
        if st.source != FACTORS:
            self.count("factor_takeovers")
        st.source = FACTORS

    def publish_factor_pose(self) -> None:
        """The factor solve's epoch ended: its pose is what the node reports until the next one."""
        st = self.state
        if st.source == FACTORS:
            st.published = (st.T_world_cam.copy(), st.cov.copy())

    def leave_factors(self) -> None:
        """The node left the factor solve: the pose graph gives the pose again."""
        st = self.state
        if st.source == FACTORS:
            st.source = GRAPH
            st.published = None
            st.dirty = True
