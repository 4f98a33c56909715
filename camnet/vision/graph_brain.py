"""The vision-graph brain (paper 001, whole pipeline): a camera that was never calibrated finds the cameras that see
what it sees, calibrates itself and them as a cluster from scene features, and makes its estimate consistent with
its neighbours' by Gaussian belief propagation. Pure (camnet/brain.py): events in, outputs out; run by the
simulator (camnet/sim/graph.py) and by the daemon (camnet/daemon_graph.py, `node.brains = ["graph"]`).

Phases, timed from the node's own image (`SceneImage`, the body's capture) on the body's clock:

1. **digest** (at the image): SIFT features, the digest (camnet/vision/digest.py), broadcast (0x50, kind
   "digest"). Every digest heard is matched against the node's full feature list (camnet/vision/matching.py); an
   edge when its score reaches τ. A matcher failure on a degenerate pair (an OpenCV error) counts as no edge
   (`match_errors`).
2. **matches** (`matches_after_s` after the image): its camera model and, per edge it decided, its matches, to
   its neighbours (`FeatureMatchesMsg` 0x51, kind "matches"). Its vision neighbours are the peers it found an edge
   with and the peers that report one with it.
3. **cluster** (`cluster_after_s`): tracks over its cluster (itself and its vision neighbours) by union-find on
   equal pixel codes (camnet/vision/graph_messages.py); members are dropped, fewest tracks shared with the owner
   first, until the nucleus (points seen by all) has ≥ `min_nucleus` points — the paper's rule; then
   `solve_cluster` (camnet/calib/features.py); its estimate is broadcast (`ClusterEstimateMsg` 0x52, kind
   "estimates").
4. **bp** (`bp_after_s`, then every `bp_period_s`): `ClusterBP` (camnet/vision/bp.py) with the clusters it heard
   that share ≥ 2 cameras with its own; each round it updates on what arrived and unicasts its messages
   (`BeliefMsg` 0x53, kind "bp"), until its shared centres move less than bp.TOL_SCENE for 3 rounds or
   `bp_rounds` rounds. A belief whose mean leaves the finite numbers, or moves a focal length by more than 1.5×
   from the cluster's own estimate, is abandoned (`bp_diverged`): the node keeps its cluster's estimate. Loopy BP
   over clusters that disagree grossly (a cluster solved into a wrong minimum) can run away; this keeps one
   node's runaway from being its answer.

A member the cluster solve cannot register (too few triangulated points, a resection its adjustment does not keep,
a focal length it moves beyond 3 prior σ) is left out of the cluster (`cluster_members_refused`); a cluster that
cannot be solved is `cluster_failed`. A cluster solution with a focal length beyond `max_focal_ratio` (2) of its
starting guess is refused (`cluster_implausible`): with 3-4 cameras seeing mostly one far facade, a focal length
trades against depth and the final adjustment can still run off while fitting the pixels well; the field-of-view
guess is never off by 2× for a camera of known kind.

Defaults: the phase delays leave a radio of tens of milliseconds' latency ample time (a phase waits for the one
before it at every node: the images are taken together); the unknown focal length starts at a 60° horizontal
field of view (`fov_deg`); BP's variant "full" (docs/belief_propagation.md). Messages from a neighbour that do not
decode, or that BP refuses, are counted (`bad_messages`) and dropped.

The phase delays are the brain's timing assumption; what arrives too late for its phase is counted:
`late_digests` (after the node sent its matches), `late_matches` (after its cluster solve), `late_estimates`
(after its BP started).

One image a round: a second `SceneImage` is ignored (`images_ignored`). `snapshot` / `restore` keep the round's
results (`GraphState`); a round cannot resume after a restart (its features are not part of the state, its
neighbours have moved on), so a brain restored after its image is "done" with what it had (`restored_mid_round`
when it was not done yet).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import scipy.sparse
from scipy.sparse.csgraph import connected_components

from camnet import wire
from camnet.brain import Brain, BrainStatus, Broadcast, MessageReceived, NeighbourDown, NeighbourUp, Tick, Unicast
from camnet.calib.features import CameraPrior, ClusterOptions, ClusterSolution, nucleus, solve_cluster
from camnet.errors import CamnetError
from camnet.geometry import so3
from camnet.geometry.camera import PinholeCamera
from camnet.vision import bp
from camnet.vision.cluster_types import ClusterEstimate, PointTracks
from camnet.vision.digest import DigestOptions, FeatureDigestMsg, build_digest, extract_features
from camnet.vision.graph_messages import BeliefMsg, ClusterEstimateMsg, EdgeMatches, FeatureMatchesMsg
from camnet.vision.matching import DigestMatch, match_digest
from camnet.wire import PX_OFFSET, PX_SCALE

CHANNEL = "graph"
PHASES = ("wait", "digest", "matches", "cluster", "bp", "done")


@dataclass(frozen=True)
class SceneImage:
    """The body's image of the scene (grey or BGR uint8) taken at `t_s`."""

    t_s: float
    image: np.ndarray


@dataclass(frozen=True)
class GraphConfig:
    digest: DigestOptions = field(default_factory=DigestOptions)
    cluster: ClusterOptions = field(default_factory=ClusterOptions)
    fov_deg: float = 60.0
    matches_after_s: float = 1.0
    cluster_after_s: float = 2.0
    bp_after_s: float = 3.0
    bp_period_s: float = 0.25
    bp_rounds: int = 40
    bp_variant: str = "full"
    min_nucleus: int = 8
    max_focal_ratio: float = 2.0  # a cluster whose focal lengths leave [guess / this, guess × this] is refused


@dataclass
class GraphStatus(BrainStatus):
    phase: str = "wait"
    vision_neighbours: list[int] = field(default_factory=list)
    cluster: list[int] = field(default_factory=list)
    bp_neighbours: list[int] = field(default_factory=list)
    bp_rounds: int = 0
    rms_px: float | None = None
    mean_px: float | None = None
    cluster_solve_s: float | None = None
    bp_diverged: bool = False


@dataclass
class GraphState:
    """What a graph brain keeps across a restart (`GraphBrain.snapshot` / `restore`): its round's results."""

    node: int
    phase: str
    t_image_s: float | None
    edges_decided: list[int]
    vision_neighbours: list[int]
    counters: dict[str, int]
    initial: ClusterEstimate | None  # its cluster's own estimate
    refined: ClusterEstimate | None  # after belief propagation (None: none ran, or it diverged)
    mean_px: float | None
    bp_rounds: int
    bp_neighbours: list[int]
    bp_diverged: bool
    cluster_solve_s: float | None


def _codes(xy_px: np.ndarray) -> np.ndarray:
    return np.round((np.asarray(xy_px) + PX_OFFSET) * PX_SCALE).astype(np.int64)


def _code_px(code: np.ndarray) -> np.ndarray:
    return np.asarray(code, dtype=np.float64) / PX_SCALE - PX_OFFSET


class GraphBrain(Brain):
    name: ClassVar[str] = "graph"
    channels: ClassVar[tuple[str, ...]] = (CHANNEL,)
    senses: ClassVar[tuple[type, ...]] = (SceneImage,)

    def __init__(self, node_id: int, prior: CameraPrior, config: GraphConfig | None = None) -> None:
        self.node_id = int(node_id)
        self.prior = prior
        self.config = config or GraphConfig()
        self.phase = "wait"
        self.t_image: float | None = None
        self.counters: dict[str, int] = {}
        self.features = None
        self.digest: FeatureDigestMsg | None = None
        self.digests: dict[int, FeatureDigestMsg] = {}
        self.matched: dict[int, DigestMatch] = {}  # peer -> my match of its digest
        self.reports: dict[int, FeatureMatchesMsg] = {}  # peer -> its matches message
        self.radio_peers: set[int] = set()
        self.solution: ClusterSolution | None = None
        self.initial: ClusterEstimate | None = None
        self.mean_px: float | None = None
        self.others: dict[int, ClusterEstimateMsg] = {}
        self.bp: bp.ClusterBP | None = None
        self.bp_round = 0
        self.bp_diverged = False
        self._quiet = 0
        self._next_bp_s = 0.0
        self._got_since_update = False
        self._restored: GraphState | None = None  # the results of a round before a restart

    # -- the contract -------------------------------------------------------------------------------------------
    @property
    def tick_s(self) -> float:
        return min(0.25, self.config.bp_period_s)

    def _count(self, k: str, n: int = 1) -> None:
        self.counters[k] = self.counters.get(k, 0) + n

    def handle(self, event) -> list:
        if isinstance(event, SceneImage):
            return self._on_image(event)
        if isinstance(event, MessageReceived):
            return self._on_message(event)
        if isinstance(event, Tick):
            return self._on_tick(event.t_s)
        if isinstance(event, NeighbourUp):
            self.radio_peers.add(event.peer)
        elif isinstance(event, NeighbourDown):
            self.radio_peers.discard(event.peer)
        return []

    def status(self) -> GraphStatus:
        r = self._restored
        shared = sorted(self.bp.shared) if self.bp else ([] if r is None else list(r.bp_neighbours))
        solve_s = self.solution.timings_s.get("total") if self.solution else (None if r is None else r.cluster_solve_s)
        return GraphStatus(self.name, self.node_id, dict(self.counters), self.memory_bytes(), self.phase,
                           self.vision_neighbours(), list(self.initial.cameras) if self.initial else [],
                           shared, self.bp_round, None if self.initial is None else self.initial.rms_px,
                           self.mean_px, solve_s, self.bp_diverged)

    def snapshot(self) -> dict:
        """The round's results as typed state (`GraphState`), JSON-able. Features, digests and the belief
        propagation's messages are left out (a round cannot resume: its neighbours have moved on; `restore`)."""
        from camnet.state import to_json

        st = self.status()
        refined = self.estimate()
        return to_json(GraphState(self.node_id, self.phase, self.t_image, self.edges_decided(),
                                  self.vision_neighbours(), dict(self.counters), self.initial,
                                  None if refined is self.initial else refined, self.mean_px, self.bp_round,
                                  st.bp_neighbours, self.bp_diverged, st.cluster_solve_s))

    @classmethod
    def restore(cls, snapshot: dict, prior: CameraPrior, config: GraphConfig | None = None) -> GraphBrain:
        """A brain from `snapshot`: before its image (phase "wait") a fresh one; after it, its round's results
        (phase "done": the graph it found, its cluster's estimate, refined or not) and no new round."""
        from camnet.state import from_json

        st = from_json(GraphState, snapshot)
        b = cls(st.node, prior, config)
        if st.phase == "wait":
            return b
        if st.phase != "done":
            st.counters["restored_mid_round"] = st.counters.get("restored_mid_round", 0) + 1
        b.phase, b.t_image, b.counters = "done", st.t_image_s, dict(st.counters)
        b.initial, b.mean_px, b.bp_round, b.bp_diverged = st.initial, st.mean_px, st.bp_rounds, st.bp_diverged
        b._restored = st
        return b

    def memory_bytes(self) -> int:
        n = 0
        if self.features is not None:
            n += self.features.descriptors.nbytes + self.features.xy_px.nbytes
        n += sum(d.size_bits // 8 for d in self.digests.values())
        n += sum(m.size_bits // 8 for m in self.reports.values())
        return n

    # -- results --------------------------------------------------------------------------------------------------
    def vision_neighbours(self) -> list[int]:
        if self._restored is not None:
            return list(self._restored.vision_neighbours)
        mine = {p for p, m in self.matched.items() if m.edge}
        theirs = {p for p, r in self.reports.items() if any(e.peer == self.node_id for e in r.edges)}
        return sorted(mine | theirs)

    def edges_decided(self) -> list[int]:
        """The peers whose digest gave this node an edge (its own decisions)."""
        if self._restored is not None:
            return list(self._restored.edges_decided)
        return sorted(p for p, m in self.matched.items() if m.edge)

    def estimate(self) -> ClusterEstimate | None:
        """The refined estimate after BP (the initial one before, None without a cluster)."""
        if self._restored is not None:
            return self._restored.refined or self.initial
        if self.bp is not None and self.bp_round > 0 and not self.bp_diverged:
            return self.bp.estimate()
        return self.initial

    # -- phases ---------------------------------------------------------------------------------------------------
    def _on_image(self, ev: SceneImage) -> list:
        if self.t_image is not None:  # one image a round
            self._count("images_ignored")
            return []
        opt = self.config.digest
        self.features = extract_features(ev.image, max_detected=opt.max_detected, strength=opt.strength)
        self.digest = build_digest(self.features, opt, sender=self.node_id)
        self.t_image = ev.t_s
        self.phase = "digest"
        # digests heard before the image are matched now
        for peer in sorted(self.digests):
            self._match(peer)
        return [Broadcast(wire.encode(self.digest), "digest", CHANNEL)]

    def _match(self, peer: int) -> None:
        import cv2

        try:
            self.matched[peer] = match_digest(self.digests[peer], self.features, self.config.digest)
        except cv2.error:  # a degenerate pair inside OpenCV's USAC: no edge
            self._count("match_errors")

    def _on_message(self, ev: MessageReceived) -> list:
        try:
            msg = wire.decode(ev.payload)
        except CamnetError:
            self._count("bad_messages")
            return []
        if isinstance(msg, FeatureDigestMsg):
            if self.phase not in ("wait", "digest"):
                self._count("late_digests")  # after this node sent its matches: its edge with the sender is not in them
            self.digests[ev.src] = msg
            if self.features is not None:
                self._match(ev.src)
        elif isinstance(msg, FeatureMatchesMsg):
            if self.phase not in ("wait", "digest", "matches"):
                self._count("late_matches")  # after this node's cluster solve: not in its tracks
            self.reports[ev.src] = msg
        elif isinstance(msg, ClusterEstimateMsg):
            if self.phase in ("bp", "done"):
                self._count("late_estimates")  # after this node's BP started: not among its neighbours
            self.others[ev.src] = msg
        elif isinstance(msg, BeliefMsg):
            if self.bp is None:
                self._count("bp_early")
                return []
            try:
                # an alignment that degenerates (a zero scale) is the sender's bad message; underflow is benign
                with np.errstate(divide="raise", over="raise", invalid="raise"):
                    self.bp.take_message(msg.message)
                self._got_since_update = True
            except (CamnetError, FloatingPointError, np.linalg.LinAlgError):
                self._count("bad_messages")
        else:
            self._count("other_messages")
        return []

    def _on_tick(self, t: float) -> list:
        if self.t_image is None:
            return []
        c = self.config
        dt = t - self.t_image
        if self.phase == "digest" and dt >= c.matches_after_s:
            self.phase = "matches"
            return [Broadcast(wire.encode(self._matches_msg()), "matches", CHANNEL)]
        if self.phase == "matches" and dt >= c.cluster_after_s:
            self.phase = "cluster"
            return self._calibrate()
        if self.phase == "cluster" and dt >= c.bp_after_s:
            self._start_bp()
            self._next_bp_s = t
        if self.phase == "bp" and t >= self._next_bp_s - 1e-9:
            self._next_bp_s = t + c.bp_period_s
            return self._bp_round()
        return []

    def _matches_msg(self) -> FeatureMatchesMsg:
        p = self.prior.start_camera()
        edges = []
        for peer in self.edges_decided():
            m = self.matched[peer]
            edges.append(EdgeMatches(peer, min(m.score, 0xFFFF), m.pairs[:, 0],
                                     _codes(self.features.xy_px[m.pairs[:, 1]])))
        return FeatureMatchesMsg(self.node_id, p.fx, self.prior.f_known, (p.cx, p.cy), tuple(p.dist), tuple(edges))

    # -- cluster ---------------------------------------------------------------------------------------------------
    def cluster_tracks(self) -> tuple[PointTracks, list[int]]:
        """Tracks over this node and its vision neighbours from its own matches and its neighbours' reports."""
        me = self.node_id
        members = [me, *[p for p in self.vision_neighbours() if p in self.digests or p in self.reports]]
        mset = set(members)
        ends_a, ends_b = [], []  # (camera, code x, code y)

        def peer_codes(peer: int, idx: np.ndarray) -> np.ndarray | None:
            d = self.digest if peer == me else self.digests.get(peer)
            if d is None or (len(idx) and idx.max() >= d.n_features):
                return None
            return d.xy_code[idx].astype(np.int64)

        for peer in self.edges_decided():
            if peer not in mset:
                continue
            m = self.matched[peer]
            pc = peer_codes(peer, m.pairs[:, 0])
            if pc is None:
                continue
            own = _codes(self.features.xy_px[m.pairs[:, 1]])
            ends_a.append(np.column_stack([np.full(len(own), me), own]))
            ends_b.append(np.column_stack([np.full(len(own), peer), pc]))
        for k, rep in self.reports.items():
            if k not in mset:
                continue
            for e in rep.edges:
                if e.peer not in mset:
                    continue
                pc = peer_codes(e.peer, e.peer_index.astype(np.int64))
                if pc is None:
                    self._count("report_bad_index")
                    continue
                ends_a.append(np.column_stack([np.full(len(pc), k), e.xy_code.astype(np.int64)]))
                ends_b.append(np.column_stack([np.full(len(pc), e.peer), pc]))
        if not ends_a:
            return PointTracks(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2))), members
        A, B = np.concatenate(ends_a), np.concatenate(ends_b)
        nodes, inv = np.unique(np.concatenate([A, B]), axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        n = len(nodes)
        g = scipy.sparse.coo_matrix((np.ones(len(A)), (inv[:len(A)], inv[len(A):])), shape=(n, n))
        _, lab = connected_components(g, directed=False)
        cam = nodes[:, 0]
        key = lab * (max(members) + 1) + cam
        uk, cnt = np.unique(key, return_counts=True)
        bad = np.isin(lab, np.unique(uk[cnt > 1] // (max(members) + 1)))  # two features of one camera
        size = np.bincount(lab, minlength=n)
        keep = ~bad & (size[lab] >= 2)
        _, point = np.unique(lab[keep], return_inverse=True)
        return PointTracks(cam[keep], point.reshape(-1), _code_px(nodes[keep, 1:])), members

    def _priors(self, members: list[int]) -> dict[int, CameraPrior]:
        out = {self.node_id: self.prior}
        for k in members:
            if k == self.node_id:
                continue
            d = self.digests.get(k)
            r = self.reports.get(k)
            w, h = (d.width_px, d.height_px) if d is not None else (self.prior.width, self.prior.height)
            if r is None:
                out[k] = CameraPrior.from_fov(w, h, self.config.fov_deg)
            elif r.f_known:
                out[k] = CameraPrior.known(PinholeCamera(w, h, r.f_px, r.f_px, *r.principal_point_px, r.dist))
            else:
                out[k] = CameraPrior(w, h, f_guess_px=r.f_px, principal_point_px=r.principal_point_px, dist=r.dist)
        return out

    def _calibrate(self) -> list:
        tracks, members = self.cluster_tracks()
        members = self._prune(tracks, members)
        if len(members) < 3:
            self._count("no_cluster")
            return []
        mset = np.isin(tracks.cam, members)
        tracks = tracks.subset(mset)
        try:
            sol = solve_cluster(tracks, self._priors(members), self.node_id, options=self.config.cluster)
        except (CamnetError, np.linalg.LinAlgError):  # a numerically degenerate cluster is no cluster, not a crash
            self._count("cluster_failed")
            return []
        f_guess = {k: p.start_camera().fx for k, p in self._priors(members).items()}
        ratio = [th[6] / f_guess[c] for c, th in zip(sol.estimate.cameras, sol.estimate.theta, strict=True)]
        if not all(1.0 / self.config.max_focal_ratio <= r <= self.config.max_focal_ratio for r in ratio):
            self._count("cluster_implausible")  # a focal length the data did not determine ran off
            return []
        if sol.refused:
            self._count("cluster_members_refused", len(sol.refused))  # solved without members it could not register
        self.solution = sol
        self.initial = sol.estimate
        self.mean_px = _mean_reprojection(tracks, sol)
        msg = ClusterEstimateMsg(self.node_id, sol.estimate.rms_px, self.mean_px, sol.estimate.cameras,
                                 sol.estimate.theta)
        return [Broadcast(wire.encode(msg), "estimates", CHANNEL)]

    def _prune(self, tracks: PointTracks, members: list[int]) -> list[int]:
        """Drop members until the nucleus is big enough (the paper's cluster rule), the one sharing fewest
        tracks with the owner first."""
        me = self.node_id
        mem = [k for k in members if np.any(tracks.cam == k)]
        if me not in mem:
            return []
        mine = set(tracks.point[tracks.cam == me].tolist())
        while len(mem) >= 3 and len(nucleus(tracks, mem)) < self.config.min_nucleus:
            others = [k for k in mem if k != me]
            worst = min(others, key=lambda k: (len(mine & set(tracks.point[tracks.cam == k].tolist())), -k))
            mem.remove(worst)
        return mem

    # -- belief propagation --------------------------------------------------------------------------------------
    def _start_bp(self) -> None:
        self.phase = "done"
        if self.initial is None:
            return
        mine = set(self.initial.cameras)
        nb = {o: m.cameras for o, m in self.others.items()
              if o != self.node_id and len(mine & set(m.cameras)) >= 2}
        if not nb:
            self._count("bp_alone")
            return
        try:
            self.bp = bp.ClusterBP(self.initial, nb, variant=self.config.bp_variant)
        except CamnetError:
            self._count("bp_failed")
            return
        self.phase = "bp"

    def _bp_round(self) -> list:
        node = self.bp
        if self.bp_round > 0 and self._got_since_update:
            try:
                move = node.update()
            except (CamnetError, np.linalg.LinAlgError):
                self._count("bp_failed")
                self.phase = "done"
                return []
            self._quiet = self._quiet + 1 if move < bp.TOL_SCENE else 0
            self._got_since_update = False
            ratio = node.mean[:, 6] / self.initial.theta[:, 6]  # focal lengths against the cluster's own
            if not (np.all(np.isfinite(node.mean)) and np.all((ratio > 1 / 1.5) & (ratio < 1.5))):
                self._count("bp_diverged")  # kept the cluster's own estimate
                self.bp_diverged = True
                self.phase = "done"
                return []
        self.bp_round += 1
        if self._quiet >= 3 or self.bp_round > self.config.bp_rounds:
            self.phase = "done"
            return []
        out = []
        for j in sorted(node.shared):
            try:
                m = node.message_for(j)
            except (CamnetError, np.linalg.LinAlgError):
                self._count("bp_failed")
                continue
            out.append(Unicast(j, wire.encode(BeliefMsg(m)), "bp"))
        return out


def _mean_reprojection(tracks: PointTracks, sol: ClusterSolution) -> float:
    """Mean Euclidean reprojection error (px) over the sightings the adjustment used (the paper's 0.59 px
    figure is this mean)."""
    rows = np.flatnonzero(sol.inlier)
    pos = np.searchsorted(sol.point_ids, tracks.point[rows])
    ok = (pos < len(sol.point_ids)) & (sol.point_ids[np.minimum(pos, len(sol.point_ids) - 1)] == tracks.point[rows])
    rows, pos = rows[ok], pos[ok]
    X = sol.estimate.points_world[pos]
    err = []
    for c in np.unique(tracks.cam[rows]):
        sel = tracks.cam[rows] == c
        k = sol.estimate.index(int(c))
        th = sol.estimate.theta[k]
        R = so3.exp(th[:3])
        pc = (X[sel] - th[3:6]) @ R.T
        uv = sol.cameras[int(c)].project(pc)
        err.append(np.linalg.norm(uv - tracks.uv[rows[sel]], axis=1))
    return float(np.mean(np.concatenate(err))) if err else float("nan")


__all__ = ["CHANNEL", "GraphBrain", "GraphConfig", "GraphState", "GraphStatus", "SceneImage"]
