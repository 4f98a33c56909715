"""The broadcast policy: when the node's own edge estimates and its pose go out.

An edge estimate is due when it moved by more than `broadcast.edge_kappa` σ since it was last sent or its
covariance trace shrank 4x; a pose when it moved by more than `broadcast.global_kappa` σ of what its inputs
resolve (`cov_info`) or its covariance trace halved, and at once when its reference changed. Each goes out at
most every `broadcast.min_interval_s` and at least every `broadcast.heartbeat_s` (which repairs lost messages).
A pose message carries the newest number of the reference's own messages (`ref_seq`, camnet/node/pose.py) the
node has heard: the heartbeat carries it on without a message of its own.
The one writer of what was sent and what is due.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from camnet import wire
from camnet.node import fusion
from camnet.node.config import BroadcastConfig
from camnet.node.edges import EdgeTable
from camnet.node.pose import GlobalPose


@dataclass
class Sent:
    T: np.ndarray
    cov: np.ndarray
    t_s: float
    reference: int = -1


@dataclass
class PublishState:
    edges_sent: dict[int, Sent] = field(default_factory=dict)
    edges_due: set[int] = field(default_factory=set)
    pose_sent: Sent | None = None
    pose_due: bool = False
    pose_seq: int = 0


class Publisher:
    def __init__(self, node_id: int, config: BroadcastConfig, edges: EdgeTable, pose: GlobalPose,
                 state: PublishState | None = None) -> None:
        self.node_id = node_id
        self.bc = config
        self.edges = edges
        self.pose = pose
        self.state = state or PublishState()

    def consider_edge(self, k: int) -> None:
        e = self.edges.own(k)
        sent = self.state.edges_sent.get(k)
        if (sent is None or fusion.mahalanobis2(e.T_i_k, sent.T, e.cov) > self.bc.edge_kappa**2
                or np.trace(sent.cov) > 4.0 * np.trace(e.cov)):
            self.state.edges_due.add(k)

    def consider_pose(self) -> None:
        if not self.pose.has_pose():
            return
        ps = self.pose.state
        sent = self.state.pose_sent
        if sent is None or sent.reference != ps.reference or (not self.pose.is_reference and (
                # judged against the fused information of the inputs (not the wider reported covariance): the
                # estimate keeps going out until its changes are small against what its inputs resolve
                fusion.mahalanobis2(ps.T_world_cam, sent.T, ps.cov_info) > self.bc.global_kappa**2
                or np.trace(sent.cov) > 2.0 * np.trace(ps.cov))):
            self.state.pose_due = True

    def pose_moved(self) -> None:
        self.state.pose_due = True

    def owe(self, k: int) -> None:
        """Neighbour k has heard nothing yet: the pose is due (sent once there is one) and the own edge to k."""
        self.state.pose_due = True
        if self.edges.own(k) is not None:
            self.state.edges_due.add(k)

    def forget(self, k: int | None = None) -> None:
        """Neighbour k moved (its edge goes out afresh when there is one), or with None the own camera did:
        nothing of the pose before the move is due or compared with."""
        st = self.state
        if k is not None:
            st.edges_sent.pop(k, None)
            st.edges_due.discard(k)
            return
        st.edges_sent.clear()
        st.edges_due.clear()
        st.pose_sent = None
        st.pose_due = False

    def heartbeat(self, t_s: float) -> None:
        hb = self.bc.heartbeat_s
        st = self.state
        for k in self.edges.state.own:
            sent = st.edges_sent.get(k)
            if sent is not None and t_s - sent.t_s >= hb:
                st.edges_due.add(k)
        if self.pose.has_pose() and st.pose_sent is not None and t_s - st.pose_sent.t_s >= hb:
            st.pose_due = True

    def flush(self, t_s: float) -> tuple[list[wire.PairEstimateMsg], wire.GlobalPoseMsg | None]:
        """What is due and past its rate limit: the own edges' messages and the pose's."""
        st = self.state
        if not st.edges_due and not st.pose_due:  # the common case: nothing is due
            return [], None
        gap = self.bc.min_interval_s
        edges = []
        for k in sorted(st.edges_due):
            sent = st.edges_sent.get(k)
            if sent is not None and t_s - sent.t_s < gap:
                continue
            st.edges_due.discard(k)
            e = self.edges.own(k)
            if e is None:
                continue  # the neighbour left
            edges.append(wire.PairEstimateMsg(self.node_id, k, e.seq, e.n_frames, e.T_i_k, e.cov))
            st.edges_sent[k] = Sent(e.T_i_k, e.cov, t_s)
        pose = None
        ps = self.pose.state
        sent = st.pose_sent
        if st.pose_due and self.pose.has_pose() and (sent is None or sent.reference != ps.reference
                                                     or t_s - sent.t_s >= gap):
            st.pose_seq = (st.pose_seq + 1) & 0xFFFF
            pose = wire.GlobalPoseMsg(self.node_id, ps.reference, st.pose_seq, ps.hops, self.pose.stamp_ref_seq(),
                                      ps.T_world_cam, ps.cov)
            st.pose_sent = Sent(ps.T_world_cam, ps.cov, t_s, ps.reference)
            st.pose_due = False
        return edges, pose
