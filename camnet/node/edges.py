"""The edge table: what this node knows of the relative pose to each neighbour, and whose estimate that is.

An edge (i, k) is T_cam_i_cam_k with a covariance over its left perturbation. Its estimate is built from parts,
each from frames no other part holds, so the parts fuse by adding information:

* `own` — this node's estimate from frames it collected: the neighbourhood adjustment's (`frames.MultiView`),
  which stands until the next adjustment, else the two-view estimate of its pair set (`pairs.EdgeEstimator`);
  this is what the node sends, with a sequence number that grows with each change;
* `peer` — the other end's own estimate, inverted;
* `member` — cluster: a head's estimate of the edge between two of its members, per head.

Which parts exist is the approach's ownership policy: in p2p the lower id owns an edge (it holds `own`, the other
end adopts it as `peer`), so an edge has one part; in the cluster approach each end owns the frames it collected
as head, and heads add the edges between their members. The fused edge joins the parts in order of their frames,
each only if it agrees with the sum so far (a part in a wrong basin would pull it). The one writer of the table.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from camnet.geometry import se3
from camnet.node import fusion
from camnet.node.base import Counters


@dataclass
class Edge:
    T_i_k: np.ndarray  # T_cam_i_cam_k: maps the neighbour's frame into this node's
    cov: np.ndarray  # 6x6 left perturbation of T_i_k
    n_frames: int
    seq: int


@dataclass
class EdgesState:
    own: dict[int, Edge] = field(default_factory=dict)
    adjusted: set[int] = field(default_factory=set)  # own edges from the neighbourhood adjustment
    peer: dict[int, Edge] = field(default_factory=dict)
    member: dict[int, dict[int, Edge]] = field(default_factory=dict)  # k -> head -> that head's T_i_k
    order: list[int] = field(default_factory=list)  # the fused edges, first heard first (fusion's order)
    # the sequence numbers of dropped edges: the own estimate goes on from it (the other end may still hold it),
    # and after a move the other end's is taken only newer (drop)
    own_seq_floor: dict[int, int] = field(default_factory=dict)
    peer_seq_floor: dict[int, int] = field(default_factory=dict)


def seq_newer(a: int, b: int) -> bool:
    """Is a newer than b (16-bit wrap-around)?"""
    return 0 < ((a - b) & 0xFFFF) < 0x8000


class EdgeTable:
    """`on_change(k)` is called whenever the fused edge to k changed (the node recomputes its pose)."""

    def __init__(self, node_id: int, counters: Counters, on_change: Callable[[int], None],
                 state: EdgesState | None = None) -> None:
        self.node_id = node_id
        self.count = counters
        self.on_change = on_change
        self.state = state or EdgesState()
        self.fused: dict[int, Edge] = {}  # derived from the parts, in state.order
        for k in list(self.state.order):
            self._fuse(k, notify=False)

    # -- reading ----------------------------------------------------------------------------------------
    def get(self, k: int) -> Edge | None:
        return self.fused.get(k)

    def T_now(self, k: int) -> np.ndarray | None:
        e = self.fused.get(k)
        return None if e is None else e.T_i_k

    def __contains__(self, k: int) -> bool:
        return k in self.fused

    def __iter__(self):
        return iter(self.fused)

    def own(self, k: int) -> Edge | None:
        return self.state.own.get(k)

    # -- writing ----------------------------------------------------------------------------------------
    def set_two_view(self, k: int, T_i_k: np.ndarray, cov: np.ndarray, n_frames: int) -> bool:
        """A new two-view estimate of an edge this node estimates. True when it became the own estimate (it
        does not replace the neighbourhood adjustment's)."""
        if k in self.state.adjusted:
            return False
        self.state.own[k] = Edge(T_i_k, cov, n_frames, self._next_seq(k, 1))
        self._fuse(k)
        return True

    def _next_seq(self, k: int, first: int) -> int:
        prev = self.state.own.get(k)
        if prev is not None:
            return (prev.seq + 1) & 0xFFFF
        floor = self.state.own_seq_floor.get(k)
        return first if floor is None else (floor + 1) & 0xFFFF

    def set_adjusted(self, k: int, T_i_k: np.ndarray, cov: np.ndarray, n_frames: int) -> None:
        self.state.own[k] = Edge(T_i_k, cov, n_frames, self._next_seq(k, 0))
        self.state.adjusted.add(k)
        self._fuse(k)

    def set_peer(self, k: int, seq: int, n_frames: int, T_k_i: np.ndarray, cov_k_i: np.ndarray) -> bool:
        """The other end's own estimate T_k_i, as it sent it. False (counted) when it is not newer than the
        one held."""
        cur = self.state.peer.get(k)
        floor = self.state.peer_seq_floor.get(k) if cur is None else cur.seq
        if floor is not None and not seq_newer(seq, floor):
            self.count("stale_pair")
            return False
        self.state.peer[k] = Edge(se3.inverse(T_k_i), se3.inverse_cov(T_k_i, cov_k_i), n_frames, seq)
        self._fuse(k)
        return True

    def set_member(self, k: int, head: int, seq: int, n_frames: int, T_i_k: np.ndarray, cov: np.ndarray) -> bool:
        parts = self.state.member.setdefault(k, {})
        cur = parts.get(head)
        if cur is not None and not seq_newer(seq, cur.seq):
            self.count("stale_member_edge")
            return False
        parts[head] = Edge(T_i_k, cov, n_frames, seq)
        self._fuse(k)
        return True

    def drop(self, k: int, moved: bool = False) -> None:
        """The neighbour left, or (`moved`) one end's camera moved: every part of its edge goes. After a move the
        other end's estimates are taken only newer than the one dropped (one sent before it heard of the move may
        still arrive); a neighbour that left may come back with a fresh state, whose numbers start again."""
        st = self.state
        if k in st.own:
            st.own_seq_floor[k] = st.own[k].seq
        if moved and k in st.peer:
            st.peer_seq_floor[k] = st.peer[k].seq
        st.own.pop(k, None)
        st.adjusted.discard(k)
        st.peer.pop(k, None)
        st.member.pop(k, None)
        self._fuse(k)

    def _fuse(self, k: int, notify: bool = True) -> None:
        st = self.state
        parts = [e for e in (st.own.get(k), st.peer.get(k)) if e is not None]
        parts += [st.member[k][h] for h in sorted(st.member.get(k, {}))]
        if not parts:
            if self.fused.pop(k, None) is not None:
                st.order.remove(k)
                if notify:
                    self.on_change(k)
            return
        seq = parts[0].seq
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
        if k not in self.fused and k not in st.order:
            st.order.append(k)
        self.fused[k] = Edge(T, cov, n, seq)
        if notify:
            self.on_change(k)
