"""Online peer-to-peer calibration (the paper's Alg. 1–3, each step made statistically sound; docs/p2p.md).

* Data collection: each measurement with both LEDs is broadcast; a node keeps its own and its neighbours'
  measurements only for `match_window_s`, long enough to pair them by capture time.
* Local calibration: each pair edge has one owner, the lower ID; the owner keeps a bounded, well-spread
  correspondence set (correspondences.PairSet) and re-estimates the edge from the whole set with the
  two-view ML adjustment warm-started at the previous estimate. The new estimate *replaces* the old one (it
  already contains the old data), and the other end adopts its inverse: no correspondence is counted twice.
* Recursive estimation / reference index: the lowest ID reachable over calibrated edges is the reference
  (a min-ID flood, Alg. 2). A node's global pose is the solution of its local pose-graph problem over all
  neighbours holding a pose in that reference, T_world_i = argmin Σ_k ‖log(T_world_k T_k_i T_world_i⁻¹)‖²
  weighted by the edge information: a distributed Jacobi iteration on the pose graph that converges to the
  centralized pose-graph optimum with the reference fixed. Its reported covariance is the covariance
  intersection of the per-neighbour candidates (edge ⊕ neighbour's pose), consistent for any correlation
  between neighbours' poses (they share data through loops).
* Broadcasts of estimates happen on a change of more than κσ, at most every `min_interval_s`, and as a
  heartbeat every `heartbeat_s` (so a lost message is repaired).

The `offline` approach is this node with unbounded storage: it keeps everything until EndOfData, then
estimates each edge once from all its frames and runs the same pose-graph iteration.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass

import numpy as np

from camnet import wire
from camnet.errors import ConfigError
from camnet.geometry import se3
from camnet.node import fusion, gbp
from camnet.node.correspondences import MEAS_BYTES, MeasurementWindow, PairSet, wand_px
from camnet.node.events import EndOfData, MessageReceived, NeighbourDown, NeighbourUp, OwnMeasurement, Tick
from camnet.node.local_ba import LocalBAFailure, LocalFrames, refine_own_pose, resect_own_pose
from camnet.node.marginal import EdgePrior, evicted_information
from camnet.node.node import Node, PoseEstimate, _num, _unnum, mat
from camnet.node.outputs import Broadcast, Unicast

LOST_REF_HOLD_S = 60.0  # a reference lost for want of a closer neighbour is refused from others this long
# belief propagation's state as an embedded node stores it, in the wire's float32: a message is Λ (21 numbers) and
# η (6) and the pose it is linearised at (6), a pose 6 numbers, the factor its upper triangle and η
GBP_MSG_BYTES = (27 + 6) * 4
GBP_POSE_BYTES = 6 * 4
EVICT_BATCH = 50  # evicted frames are folded into the edge's prior in batches (vectorised; ≤ 50 held)


@dataclass
class Edge:
    T_i_k: np.ndarray  # T_cam_i_cam_k: maps the neighbour's frame into this node's
    cov: np.ndarray  # 6x6 left perturbation of T_i_k
    n_frames: int
    seq: int
    owner: bool  # True: this node computes it; False: adopted from the neighbour (the inverse)


@dataclass
class NeighbourPose:
    reference: int
    T_world: np.ndarray
    cov: np.ndarray
    hops: int
    seq: int


def _round(t_s: float, period_s: float, phase: float = 0.0) -> float:
    """The index of the round (of `period_s`, starting at `phase` of a period) that t_s falls in."""
    return math.floor(t_s / period_s - phase) if math.isfinite(t_s) else -math.inf


def _seq_newer(a: int, b: int) -> bool:
    """Is a newer than b (16-bit wrap-around)?"""
    return 0 < ((a - b) & 0xFFFF) < 0x8000


class P2PNode(Node):
    # belief propagation: who owns a multi-view frame is agreed by a census of view counts (a cluster's frames
    # are owned by the head that collected them, so it needs none)
    gbp_census = True

    def __init__(self, node_id, camera, config, rng):
        super().__init__(node_id, camera, config, rng)
        self.approach = config.approach
        self.deferred = config.approach == "offline"
        self.ended = False
        self.own = MeasurementWindow()
        self.nbr: dict[int, MeasurementWindow] = {}
        self.pairs: dict[int, PairSet] = {}
        self.edges: dict[int, Edge] = {}
        self.edge_sent: dict[int, tuple[np.ndarray, np.ndarray, float]] = {}
        self.pending_edges: set[int] = set()
        self.cold_n: dict[int, int] = {}
        self.priors: dict[int, EdgePrior] = {}  # information of frames evicted from the pair sets
        self.pending_evict: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
        self.set_est: dict[int, tuple[np.ndarray, np.ndarray, float, int]] = {}  # last set-only estimate
        self.nbr_pose: dict[int, NeighbourPose] = {}
        self.ref = self.id
        self.T_world = np.eye(4)
        self.cov_world = np.zeros((6, 6))
        self.cov_info = np.zeros((6, 6))
        self.hops = 0
        self.global_seq = 0
        self.lost_ref: tuple[int, int, float] | None = None  # (reference, my hops then, t_s) when support was lost
        self.global_sent: tuple[int, np.ndarray, np.ndarray, float] | None = None
        self.pending_global = False
        self.last_t_s = 0.0
        self.dirty = False
        # multi-view frames (p2p and cluster; docs/p2p.md 5b, 7b): captures waiting for the neighbours'
        # measurements, the bounded set, the neighbourhood adjustment's edges, the own-pose adjustment's state
        self.use_ba = config.approach in ("p2p", "cluster") and (config.local_ba or config.resection or config.nbhd_ba)
        self.use_nbhd = config.approach in ("p2p", "cluster") and config.nbhd_ba
        self.nb_edges: dict[int, Edge] = {}  # owned edges from the neighbourhood adjustment (they win)
        self.nb_t_s = -math.inf
        # (capture ms, wand) -> {camera: uv}: two wands seen at the same capture are two frames, never mixed
        self.mv_pending: dict[tuple[int, int], dict[int, np.ndarray]] = {}
        # the latest capture time seen (ms): windows expire by capture time, not by the event clock, so a body
        # whose frames reach the node late (a loaded machine, a slow detector) still pairs them
        self.t_cap_ms = -(2**62)
        cap = config.cluster_local_capacity if config.approach == "cluster" else config.local_capacity
        self.local = LocalFrames(cap, (camera.width, camera.height))
        self.ba_t_s = -math.inf
        self.ba_ok = False  # the pose is the adjustment's (not the pose graph's)
        self.ba_stats: dict = {}  # the last own-pose adjustment (diagnostics, persisted)
        # Gaussian belief propagation (`gbp`, `cluster_gbp`; docs/p2p.md "Belief propagation"): view counts of
        # frames; the messages this node's pose received (factor owner -> (Λ, η, the own T_cam_world they are
        # linearised at, the broadcast seq they cited)); its broadcast poses by seq
        self.use_gbp = self.use_ba and (config.gbp if config.approach == "p2p" else
                                        config.cluster_gbp and config.approach == "cluster")
        self.gbp_interval_s = config.cluster_gbp_interval_s if config.approach == "cluster" else config.gbp_interval_s
        self.gbp_solver = config.cluster_gbp_solver if config.approach == "cluster" else config.gbp_solver
        if self.use_gbp and self.gbp_solver == "alternate" and not math.isclose(
                self.gbp_interval_s * config.gbp_epoch_rounds, config.cheb_interval_s * config.cheb_iterations):
            raise ConfigError(f"the 'alternate' solver needs belief propagation's epoch ({self.gbp_interval_s} s × "
                              f"{config.gbp_epoch_rounds}) as long as the Chebyshev one ({config.cheb_interval_s} s × "
                              f"{config.cheb_iterations})")
        self.census_best: dict[int, tuple[int, int]] = {}  # t_ms -> (count, -id) of the best other observer
        self.census_out: list[tuple[int, int]] = []
        self.census_t_s = -math.inf
        self.gbp_inbox: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        # the neighbours' poses' messages to this node's factor this epoch (neighbour -> (Λ, η, their broadcast
        # seq)); the factor as linearised at the epoch's start (scope, Λ, η, {k: (T_cam_world, seq)})
        self.gbp_var_in: dict[int, tuple[np.ndarray, np.ndarray, int]] = {}
        self.gbp_factor: tuple | None = None
        self.gbp_t_s = -math.inf  # the last factor step, and the last pose step
        self.gbp_var_t_s = -math.inf
        self.gbp_ok = False  # the pose is the belief's
        # who wrote to this node this epoch (factors to its pose, poses to its factor): only their messages are
        # carried into the next epoch (a factor that dropped this pose, or a pose its factor dropped, would
        # otherwise stay in the beliefs for good)
        self.gbp_fresh_poses: set[int] = set()  # poses that wrote to this node's factor
        self.gbp_fresh_factors: set[int] = set()  # factors that wrote to this node's pose
        self.lin_hist: dict[int, np.ndarray] = {}  # own broadcast seq -> T_cam_world then
        # the Chebyshev solve (solver "chebyshev", or "alternate" in its Chebyshev epochs). As a factor: the
        # scope's poses' latest trial displacements (pose -> (iteration, ξ at the pose the factor is linearised
        # at)). As a pose: the factors' diagonal blocks (the preconditioner) and latest gradients (factor ->
        # (iteration, gradient, the T_cam_world and broadcast seq it is at)); the epoch's base pose, iterate,
        # last increment and ρ
        self.cheb_xi: dict[int, tuple[int, np.ndarray]] = {}
        self.cheb_diag: dict[int, np.ndarray] = {}
        self.cheb_grad: dict[int, tuple[int, np.ndarray, np.ndarray, int]] = {}
        self.cheb_base: np.ndarray | None = None
        self.cheb_x = np.zeros(6)
        self.cheb_d = np.zeros(6)
        self.cheb_rho = 0.0
        self.cheb_heard = [0, 0]  # this epoch: the factors' gradients heard for their iteration, and expected
        # free gauge (`cheb_gauge`): the links of the last epoch's solve (the factor's scope and the factors that
        # wrote to this pose), the step waiting for the reference's gauge (epoch, new T_cam_world before the
        # gauge, the epoch's base pose, the preconditioner block) and the gauges heard (epoch -> w)
        self.cheb_peers: set[int] = set()
        self.cheb_pending: tuple[int, np.ndarray, np.ndarray, np.ndarray] | None = None
        self.cheb_gauges: dict[int, np.ndarray] = {}
        # `alternate`: the pose and covariance published (estimates()), those after the last Chebyshev epoch;
        # belief propagation's epochs in between move only the point the next epoch is linearised at
        self.gbp_pub: tuple[np.ndarray, np.ndarray] | None = None

    # ------------------------------------------------------------------------------------------
    def handle(self, event) -> list:
        self.last_t_s = event.t_s
        out: list = []
        if not self._intr_announced:
            out += self.announce_intrinsics(event.t_s)
        if isinstance(event, OwnMeasurement):
            out += self._on_own(event)
        elif isinstance(event, MessageReceived):
            msg = self.decode(event)
            if msg is not None:
                out += self._on_message(msg, event.t_s)
        elif isinstance(event, Tick):
            out += self._on_tick(event.t_s)
        elif isinstance(event, EndOfData):
            self.ended = True
            if self.deferred:
                for k in sorted(self.pairs):
                    self._estimate(k, event.t_s)
            self._recompute_global(event.t_s)
        elif isinstance(event, NeighbourUp):
            self.nbr.setdefault(event.peer, MeasurementWindow())
        elif isinstance(event, NeighbourDown):
            self._drop_neighbour(event.peer, event.t_s)
        out += self._flush(event.t_s)
        return out

    def wants(self, peer: int, channel: str) -> bool:
        """Does this node use the peer's broadcasts on `channel` ("m" measurements, "e" estimates)? A body that
        can subscribe per peer (the daemon over Zenoh) asks, so traffic nobody needs is not delivered."""
        if channel != "m":
            return True
        # the lower ID owns an edge and needs the other end's measurements; the multi-view frames need everyone's
        return self.use_ba or peer > self.id

    def _drop_neighbour(self, k: int, t_s: float) -> None:
        self.nbr.pop(k, None)
        self.nbr_pose.pop(k, None)
        self.nb_edges.pop(k, None)
        for d in (self.gbp_inbox, self.gbp_var_in, self.cheb_xi, self.cheb_diag, self.cheb_grad):
            d.pop(k, None)
        if self.edges.pop(k, None) is not None:
            self._update_global(t_s)

    # -- data collection -------------------------------------------------------------------------
    def _on_own(self, ev: OwnMeasurement) -> list:
        own = self.encode_own(ev)
        if own is None:
            return []
        t_ms, uv, payload = own
        self.t_cap_ms = max(self.t_cap_ms, t_ms)
        self.own.add(t_ms, uv)
        if self.use_ba:
            self.mv_pending.setdefault((t_ms, 0), {})[self.id] = uv  # p2p: one wand (target 0)
        for k, win in self.nbr.items():
            hit = win.get(t_ms)
            if hit is not None:
                self._correspond(k, t_ms, uv, hit[1], ev.t_s)
                if not self.deferred:
                    win.pop(hit[0])
        return [Broadcast(payload, "measurement")]

    def _short_wand(self, uv_i, uv_k) -> bool:
        """Is the wand too short in either image for a two-view estimate (`min_wand_px`)?"""
        m = self.config.min_wand_px
        if m > 0.0 and min(wand_px(uv_i), wand_px(uv_k)) < m:
            self.count("short_wand_frames")
            return True
        return False

    def _correspond(self, k: int, t_ms: int, uv_i, uv_k, t_s: float) -> None:
        cam_k = self.intr.get(k)
        if cam_k is None:
            self.count("correspondence_without_intrinsics")
            return
        if self._short_wand(uv_i, uv_k):
            return
        ps = self.pairs.get(k)
        if ps is None:
            cap = None if self.deferred else self.config.pair_capacity
            ps = self.pairs[k] = PairSet(cap, (self.cam.width, self.cam.height), (cam_k.width, cam_k.height))
        evicted = ps.add(t_ms, uv_i, uv_k, self.rng)
        if evicted is not None:
            pend = self.pending_evict.setdefault(k, [])
            pend.append(evicted)
            if len(pend) >= EVICT_BATCH:
                if k in self.set_est:
                    self._fold_evicted(k)
                    self._recombine(k)
                else:
                    del pend[0]
                    self.count("evicted_without_estimate")
        if not self.deferred:
            self._maybe_estimate(k, t_s)

    def _fold_evicted(self, k: int) -> None:
        """Add the pending evicted frames' information to the edge's prior, at the current estimate."""
        pend = self.pending_evict.get(k)
        if not pend or k not in self.edges:
            return
        if self.pairs[k].n_at_estimate < self.config.pair_capacity:
            pend.clear()  # not yet estimated from a full set: too uncertain to linearise the evicted frames at
            self.count("evicted_before_full_estimate")
            return
        T = self.edges[k].T_i_k
        sigma = self.config.sigma_px or self.set_est[k][2]
        H, g, n = evicted_information(self.cam, self.intr[k], T, np.stack([a for a, _ in pend]),
                                      np.stack([b for _, b in pend]), self.config.wand_length_m, sigma)
        self.priors.setdefault(k, EdgePrior()).add(T, H, g, n)
        self.count("evicted_frames_kept", n)
        pend.clear()

    def _recombine(self, k: int) -> None:
        T_set, cov_set, _, n_set = self.set_est[k]
        prior = self.priors.get(k)
        T, cov = (T_set, cov_set) if prior is None else prior.combine(T_set, cov_set)
        if prior is not None and fusion.mahalanobis2(T_set, T, cov_set) > fusion.CHI2_6DOF_999:
            # the set disagrees with the frames it let go: they were linearised at an estimate that has since
            # moved (an early fit from few frames); their information is no longer valid there
            self.priors.pop(k)
            self.count("prior_resets")
            prior = None
            T, cov = T_set, cov_set
        prev = self.edges[k]
        n = n_set + (0 if prior is None else prior.frames)
        self.edges[k] = Edge(T, cov, n, prev.seq + 1, True)
        nb = self.nb_edges.get(k)
        if nb is not None:  # the neighbourhood adjustment's edge stands until the next adjustment
            self.edges[k] = Edge(nb.T_i_k, nb.cov, nb.n_frames, prev.seq, True)
            return
        self._consider_edge_broadcast(k)
        self._update_global(self.last_t_s)

    def _on_message(self, msg, t_s: float) -> list:
        if isinstance(msg, wire.Measurement):
            k = msg.sender
            uv_k = np.asarray(msg.uv_px, dtype=float).reshape(2, 2)
            # a neighbour's capture time moves the horizon too (a node that does not see the wand must still
            # expire what it holds), but never beyond a minute past this node's clock (a garbled time stamp)
            self.t_cap_ms = max(self.t_cap_ms, min(msg.t_ms, int(1000.0 * t_s) + 60_000))
            if k < self.id and not self.use_ba:
                return []  # the lower ID owns the edge: the pair set is its, and no multi-view frames here
            # (one request per event: a second call inside the rate limit would return nothing)
            out = [] if k in self.intr else self.request_intrinsics(k, t_s)
            if self.use_ba and np.isfinite(uv_k).all() and msg.t_ms >= self._horizon_ms():
                self.mv_pending.setdefault((msg.t_ms, 0), {})[k] = uv_k
            if k < self.id:
                return out
            if not np.isfinite(uv_k).all():
                return out
            win = self.nbr.setdefault(k, MeasurementWindow())
            hit = self.own.get(msg.t_ms)
            if hit is not None:
                self._correspond(k, msg.t_ms, hit[1], uv_k, t_s)
                if self.deferred:
                    win.add(msg.t_ms, uv_k)
            else:
                win.add(msg.t_ms, uv_k)
            return out
        if isinstance(msg, wire.IntrinsicsMsg):
            return self.on_intrinsics(msg, t_s)
        if isinstance(msg, wire.PairEstimateMsg):
            self._on_pair(msg, t_s)
            return []
        if isinstance(msg, wire.GlobalPoseMsg):
            self._on_global(msg, t_s)
            return []
        if isinstance(msg, wire.FrameCensusMsg):
            if self.use_gbp:
                live = self._horizon_ms() - 120_000  # older frames are stored already or gone
                for t, n in msg.entries:
                    best = self.census_best.get(t)
                    if t >= live and (best is None or (n, -msg.sender) > best):
                        self.census_best[t] = (n, -msg.sender)
            return []
        if isinstance(msg, wire.FactorMsg):  # and VariableMsg
            self._on_factor(msg, t_s)
            return []
        if isinstance(msg, wire.SolveStepMsg):
            self._on_solve_step(msg)
            return []
        if isinstance(msg, wire.GaugeMsg):
            return self._on_gauge(msg)
        self.count("ignored_type")
        return []

    def _neighbourhood_adjust(self, t_s: float) -> None:
        """Re-estimate the edges this node owns by a bundle adjustment of its radio neighbourhood on the
        multi-view frames (own camera fixed, every neighbour with an edge free, wand length exact)."""
        from camnet.node.local_ba import neighbourhood_edges

        self.nb_t_s = t_s
        starts = {k: e.T_i_k for k, e in self.edges.items() if k in self.intr}
        if not self._nbhd_worth(starts):
            return
        starts = self._nbhd_starts(starts)
        sink = self._between_sink()
        between = {} if sink is not None else None
        try:
            res, sigma = neighbourhood_edges(self.cam, self.local.own, self.local.nbr, self.intr, starts,
                                             self.config.wand_length_m, sigma_px=self.config.sigma_px,
                                             min_frames=self.config.local_min_frames, between=between)
        except LocalBAFailure:
            self.count("nbhd_ba_failures")
            return
        pair_sigmas = [v[2] for v in self.set_est.values()]
        if pair_sigmas and sigma > 2.0 * float(np.median(pair_sigmas)):
            self.count("nbhd_ba_rejected")  # the frames do not agree with the starting edges: keep the pairs
            return
        self.count("nbhd_ba")
        for k, e in res.items():
            self._adopt_nb_edge(k, e)
        if between:
            sink(between)
        self._update_global(t_s)

    def _nbhd_worth(self, starts: dict) -> bool:
        return any(k > self.id for k in starts)  # it re-estimates only the edges this node owns

    def _nbhd_starts(self, starts: dict) -> dict:
        return starts  # the neighbours with an edge (one without can resect itself: it hears the frames too)

    def _between_sink(self):
        """Where the edges between two neighbours from the neighbourhood adjustment go, or None not to compute
        them: in p2p two neighbours hear each other and estimate their own edge (a cluster's members do not)."""
        return None

    def _adopt_nb_edge(self, k: int, e) -> None:
        if k < self.id:
            return  # that edge is the neighbour's to estimate (one owner per edge)
        prev = self.edges.get(k)
        edge = Edge(e.T_own_k, e.cov, e.n_frames, 0 if prev is None else prev.seq + 1, True)
        self.nb_edges[k] = edge
        self.edges[k] = edge
        self._consider_edge_broadcast(k)

    def _horizon_ms(self) -> int:
        """Capture times older than this (ms) have all the partners they will get."""
        return int(self.t_cap_ms - 1000.0 * self.config.match_window_s)

    def _mature_frames(self, horizon_ms: int) -> None:
        """Captures older than the match window have all the neighbours' measurements they will get."""
        for key in [key for key in self.mv_pending if key[0] < horizon_ms]:
            t = key[0]
            d = self.mv_pending.pop(key)
            own = d.pop(self.id, None)
            if own is not None and d:
                self.local.add(t, own, d, self.rng)
                if self.use_gbp and self.gbp_census:
                    self.census_out.append((t, 1 + len(d)))

    # -- local calibration -----------------------------------------------------------------------
    def _maybe_estimate(self, k: int, t_s: float) -> None:
        ps = self.pairs[k]
        n = len(ps)
        if n < self.config.min_frames:
            return
        if k in self.edges or ps.total_seen > n or self.counters.get(f"pair_fail_{k}"):
            # geometric: while the set fills, whenever it has grown by half; once full (evicted frames then feed
            # the prior continuously), whenever the frames seen have grown by reestimate_fraction
            growing = ps.capacity is None or ps.n_at_estimate < ps.capacity
            frac = 0.5 * ps.n_at_estimate if growing else self.config.reestimate_fraction * ps.total_seen
            need = max(self.config.reestimate_min_new, int(frac))
            if ps.new_since_estimate < need:
                return
        self._estimate(k, t_s)

    def _estimate(self, k: int, t_s: float) -> None:
        from camnet.calib.twoview import PairFailure, estimate_pair

        ps = self.pairs.get(k)
        if ps is None or len(ps) < self.config.min_frames or k not in self.intr:
            return
        if len(set(ps.cells)) < self.config.min_cells:
            return  # frames from a short stretch of waving: two-view geometry is ambiguous there
        uv_i, uv_k = ps.arrays()
        prev = self.edges.get(k)
        ps.new_since_estimate = 0
        ps.n_at_estimate = len(ps)

        def run(T_init):
            return estimate_pair(
                self.cam,
                self.intr[k],
                uv_i,
                uv_k,
                self.config.wand_length_m,
                method="ml",
                sigma_px=self.config.sigma_px,
                T_init_cam_i_cam_k=T_init,
                min_frames=self.config.min_frames,
                rng=self.rng,
            )

        results = []
        if prev is not None:
            with contextlib.suppress(PairFailure, np.linalg.LinAlgError):
                results.append(run(prev.T_i_k))
        # a warm start can sit in a wrong basin found from few frames: start cold again whenever the set
        # has grown by half since the last cold start, and keep the fit that explains more frames better
        if prev is None or len(ps) >= 1.5 * self.cold_n.get(k, 0) or not results:
            self.cold_n[k] = len(ps)
            with contextlib.suppress(PairFailure, np.linalg.LinAlgError):
                results.append(run(None))
        if not results:
            self.count("pair_failures")
            self.count(f"pair_fail_{k}")
            return
        est = min(results, key=lambda e: (-e.n_frames, e.rms_px))
        if not (np.isfinite(est.cov).all() and np.linalg.eigvalsh(0.5 * (est.cov + est.cov.T)).min() > 0):
            # a degenerate fit claims a direction known exactly (or nothing): it would poison every fusion and
            # fold that inverts it (the demo's daemon once died on such a covariance, session 8)
            self.count("pair_singular_covariance")
            return
        self.count("pair_estimates")
        self.set_est[k] = (est.T_cam_i_cam_k, est.cov, est.sigma_px, est.n_frames)
        if prev is None:
            self.edges[k] = Edge(est.T_cam_i_cam_k, est.cov, est.n_frames, 0, True)
        else:  # evicted frames waiting for folding are linearised at the new set estimate
            self.edges[k] = Edge(est.T_cam_i_cam_k, est.cov, est.n_frames, prev.seq, True)
        self._fold_evicted(k)
        self._recombine(k)

    def _resect(self, t_s: float, ref: int) -> bool:
        """A node without a usable pair edge into reference `ref` (its pairs fail the two-view fit, e.g. a camera
        seeing the wand only from far away) takes its pose from the neighbours that have one: PnP on the wand
        they triangulate, then the local adjustment. True when it now holds a pose in `ref`."""
        if t_s - self.ba_t_s < self.config.local_ba_interval_s:
            return False
        posed = {k for k, g in self.nbr_pose.items() if g.reference == ref and k in self.intr}
        own_uv, nbr_uv = self.local.frames_with(posed)
        if len(own_uv) < self.config.local_min_frames:
            return False
        try:
            T0 = resect_own_pose(self.cam, own_uv, nbr_uv, {k: self.intr[k] for k in posed},
                                 {k: self.nbr_pose[k].T_world for k in posed})
        except LocalBAFailure:
            self.ba_t_s = t_s
            self.count("resection_failures")
            return False
        prev = (self.ref, self.T_world, self.hops, self.ba_ok)
        self.ref, self.T_world = ref, T0
        self.hops = 1 + min(g.hops for k, g in self.nbr_pose.items() if k in posed)
        self.ba_ok = False
        self._local_adjust(t_s)
        if not self.ba_ok:
            self.ref, self.T_world, self.hops, self.ba_ok = prev
            return False
        self.count("resections")
        return True

    def _local_adjust(self, t_s: float) -> None:
        """Refine the own pose by the local bundle adjustment, the neighbours in this reference held fixed."""
        if t_s - self.ba_t_s < self.config.local_ba_interval_s:
            return
        posed = {
            k
            for k, g in self.nbr_pose.items()
            if g.reference == self.ref and k in self.intr and k != self.id
        }
        own_uv, nbr_uv = self.local.frames_with(posed)
        if len(own_uv) < self.config.local_min_frames:
            return
        self.ba_t_s = t_s
        try:
            res = refine_own_pose(
                self.cam,
                self.T_world,
                own_uv,
                nbr_uv,
                {k: self.intr[k] for k in posed},
                {k: self.nbr_pose[k].T_world for k in posed},
                {k: self.nbr_pose[k].cov for k in posed},
                self.config.wand_length_m,
                sigma_px=self.config.sigma_px,
            )
        except (LocalBAFailure, np.linalg.LinAlgError):
            self.count("local_ba_failures")
            self.ba_ok = False
            return
        if not (res.rms_px < 3.0 * res.sigma_px and res.n_outlier_rows < 0.5 * (res.n_rows + res.n_outlier_rows)):
            self.count("local_ba_rejected")  # neighbours' poses that do not explain the frames: keep the graph
            self.ba_ok = False
            return
        self.count("local_ba")
        self.T_world, self.cov_world, self.cov_info = res.T_world_cam, res.cov, res.cov_conditional
        self.ba_ok = True
        self.ba_stats = {"frames": res.n_frames, "rows": res.n_rows, "outlier_rows": res.n_outlier_rows,
                         "sigma_px": res.sigma_px, "rms_px": res.rms_px}

    def _consider_edge_broadcast(self, k: int) -> None:
        e = self.edges[k]
        sent = self.edge_sent.get(k)
        if (
            sent is None
            or fusion.mahalanobis2(e.T_i_k, sent[0], e.cov) > self.config.edge_kappa**2
            or np.trace(sent[1]) > 4.0 * np.trace(e.cov)
        ):
            self.pending_edges.add(k)

    def _on_pair(self, msg: wire.PairEstimateMsg, t_s: float) -> None:
        k = msg.sender
        if msg.peer != self.id:
            return  # an edge between two other nodes
        if k > self.id:
            self.count("pair_from_non_owner")  # this node owns that edge
            return
        cur = self.edges.get(k)
        if cur is not None and not _seq_newer(msg.seq, cur.seq):
            self.count("stale_pair")
            return
        T_k_i = msg.T_sender_peer
        self.edges[k] = Edge(
            se3.inverse(T_k_i), se3.inverse_cov(T_k_i, msg.cov), msg.n_frames, msg.seq, False
        )
        self._update_global(t_s)

    # -- recursive estimation: reference index + local pose graph ----------------------------------
    def _on_global(self, msg: wire.GlobalPoseMsg, t_s: float) -> None:
        cur = self.nbr_pose.get(msg.sender)
        if cur is not None and cur.reference == msg.reference and not _seq_newer(msg.seq, cur.seq):
            self.count("stale_global")
            return
        self.nbr_pose[msg.sender] = NeighbourPose(
            msg.reference, msg.T_world_sender, msg.cov, msg.hops, msg.seq
        )
        if self.use_gbp and cur is not None and cur.reference != msg.reference:
            self.gbp_var_in.pop(msg.sender, None)  # its belief propagation starts afresh
        if msg.sender in self.edges or self.use_ba:  # the local adjustment uses every posed neighbour
            self._update_global(t_s)

    def _update_global(self, t_s: float) -> None:
        self.dirty = True  # recomputed at the next tick: many inputs change between two ticks

    def _recompute_global(self, t_s: float) -> None:
        self.dirty = False
        if self.deferred and not self.ended:
            return
        linked = [k for k in self.edges if k in self.nbr_pose]
        # a pose from the local adjustment (or assigned by a cluster head) holds its reference by itself
        held = [self.ref] if (self.ba_ok or self.gbp_ok) else []
        if self.lost_ref is not None and t_s - self.lost_ref[2] > LOST_REF_HOLD_S:
            self.lost_ref = None
        new_ref = min([self.id] + held + [self.nbr_pose[k].reference for k in linked if self._supports(k)])
        old_ref, old_hops = self.ref, self.hops
        if self.use_ba and self.config.resection:
            # posed neighbours in a lower reference than any edge reaches: resect into it (no usable edge to them)
            lower = [g.reference for k, g in self.nbr_pose.items()
                     if k in self.intr and g.reference < new_ref and self._supports(k)]
            if lower and self._resect(t_s, min(lower)):
                new_ref = self.ref
        if new_ref != old_ref:
            self._gbp_reset()  # messages and beliefs are in the old reference's frame
        if new_ref == self.id:
            self.ba_ok = False
            self.ref, self.T_world, self.hops = self.id, np.eye(4), 0
            self.cov_world = np.zeros((6, 6))
            self.cov_info = np.zeros((6, 6))
        elif new_ref != self.ref or (not self.gbp_ok and (not self.ba_ok or (
            not self.config.local_ba and any(self.nbr_pose[k].reference == new_ref for k in linked)
        ))):
            Cs, fulls, hops = [], [], []
            for k in linked:
                g = self.nbr_pose[k]
                if g.reference != new_ref:
                    continue
                e = self.edges[k]
                C, _, cov_full = fusion.candidate_from_neighbour(g.T_world, g.cov, e.T_i_k, e.cov)
                Cs.append(C)
                fulls.append(cov_full)
                hops.append(g.hops)
            if old_ref == new_ref:
                T0 = self.T_world
            else:  # a change of reference: start from the best single path into the new frame
                T0 = Cs[int(np.argmin([np.trace(S) for S in fulls]))]
            keep = fusion.gate_candidates(Cs, fulls, T0)
            Cs, fulls = [Cs[j] for j in keep], [fulls[j] for j in keep]
            hops = [hops[j] for j in keep]
            if old_ref != new_ref:
                T0 = Cs[int(np.argmin([np.trace(S) for S in fulls]))]
            # weights: each candidate's full information (edge ⊕ the neighbour's own uncertainty), so a neighbour
            # close to the reference outweighs one far from it. Weighting by the edge alone is the Jacobi iteration
            # of the pose graph, whose slow modes (the network bending about the reference) outlive a run
            # the broadcast threshold (κσ of cov_info): what the candidates as fused can resolve
            self.T_world, self.cov_info = fusion.fuse_se3(Cs, [fusion.safe_inv(F) for F in fulls], T0)
            self.cov_world = fusion.covariance_intersection(fulls)
            self.ba_ok = False
            self.ref = new_ref
            self.hops = 1 + min(hops)
        if self.use_ba and self.ref != self.id and (self.config.local_ba or self.ba_ok):
            self._local_adjust(t_s)  # every node (local_ba), or one whose pose came from a resection
        if self.ref != old_ref:
            self.count("reference_changes")
            if old_ref != self.id and self.ref > old_ref:  # support lost: do not take it back from a loop
                self.lost_ref = (old_ref, old_hops, t_s)
                self.count("reference_lost")
            elif self.lost_ref is not None and self.ref <= self.lost_ref[0]:
                self.lost_ref = None
        self._consider_global_broadcast()

    def _supports(self, k: int) -> bool:
        """May neighbour k's pose carry its reference to me? Distance-vector loop freedom: a neighbour in my
        reference that is no closer to it than I am may be holding it through me, and two such nodes keep each
        other in a reference they are no longer connected to, their hop counts growing (count-to-infinity; seen
        on cube50's cluster run and on cube500). A reference lost that way is taken back only from a neighbour
        closer to it than I was, or after `LOST_REF_HOLD_S`."""
        g = self.nbr_pose[k]
        if g.reference == self.ref and self.ref != self.id:
            return g.hops < self.hops
        lost = self.lost_ref
        return lost is None or g.reference != lost[0] or g.hops < lost[1]

    def _consider_global_broadcast(self) -> None:
        if not self.edges and not self.ba_ok and not self.gbp_ok:
            return
        sent = self.global_sent
        if sent is None or sent[0] != self.ref:
            self.pending_global = True
        elif self.ref != self.id:
            thr = self.config.global_kappa**2
            # judged against the fused information of the candidates (not the wider CI covariance): the iteration
            # keeps going until changes are small against what the candidates, as weighted, can resolve
            if fusion.mahalanobis2(self.T_world, sent[1], self.cov_info) > thr or np.trace(
                sent[2]
            ) > 2.0 * np.trace(self.cov_world):
                self.pending_global = True

    # -- output ------------------------------------------------------------------------------------
    def _flush(self, t_s: float) -> list:
        out = []
        gap = self.config.min_interval_s
        for k in sorted(self.pending_edges):
            sent = self.edge_sent.get(k)
            if sent is not None and t_s - sent[2] < gap:
                continue
            e = self.edges[k]
            msg = wire.PairEstimateMsg(self.id, k, e.seq, e.n_frames, e.T_i_k, e.cov)
            out.append(Broadcast(wire.encode(msg), "pair_estimate"))
            self.edge_sent[k] = (e.T_i_k, e.cov, t_s)
            self.pending_edges.discard(k)
        if self.pending_global and (
            self.global_sent is None or self.global_sent[0] != self.ref or t_s - self.global_sent[3] >= gap
        ):
            self.global_seq = (self.global_seq + 1) & 0xFFFF
            msg = wire.GlobalPoseMsg(
                self.id, self.ref, self.global_seq, self.hops, self.T_world, self.cov_world
            )
            out.append(Broadcast(wire.encode(msg), "global_pose"))
            self.global_sent = (self.ref, self.T_world, self.cov_world, t_s)
            self.pending_global = False
            if self.use_gbp:  # neighbours' factors cite this pose as the point their messages are linearised at
                self.lin_hist[self.global_seq] = se3.inverse(self.T_world)
                for q in [q for q in self.lin_hist if ((self.global_seq - q) & 0xFFFF) >= 32]:
                    del self.lin_hist[q]
        return out

    def _on_tick(self, t_s: float) -> list:
        out: list = []
        if self.use_gbp:
            out += self._gbp_tick(t_s)
        if self.dirty:
            self._recompute_global(t_s)
        if self.use_nbhd and t_s - self.nb_t_s >= self.config.nbhd_interval_s and len(self.local) >= (
            self.config.local_min_frames
        ):
            self._neighbourhood_adjust(t_s)
        if self.use_ba:
            seen = self.local.total_seen
            self._mature_frames(self._horizon_ms())
            if self.local.total_seen > seen and t_s - self.ba_t_s >= self.config.local_ba_interval_s:
                self.dirty = True  # new frames for the adjustment
        if not self.deferred:
            horizon_ms = self._horizon_ms()
            self.own.expire(horizon_ms)
            for win in self.nbr.values():
                win.expire(horizon_ms)
        hb = self.config.heartbeat_s
        for k, e in self.edges.items():
            sent = self.edge_sent.get(k)
            if e.owner and sent is not None and t_s - sent[2] >= hb:
                self.pending_edges.add(k)
        if (self.edges or self.ba_ok or self.gbp_ok) and self.global_sent is not None and (
            t_s - self.global_sent[3] >= hb
        ):
            self.pending_global = True
        return out

    # -- Gaussian belief propagation (`gbp`, docs/p2p.md "Belief propagation") ---------------------------------
    # Epochs of `gbp_epoch_rounds` rounds of `gbp_interval_s` on the shared clock. At an epoch's first round each
    # factor is linearised at the poses its neighbours broadcast; through the epoch, linear belief propagation runs
    # on that linearisation (factors at the start of each round, poses at its middle); at the last middle each
    # anchored pose moves to its belief's mean. An epoch is one Gauss–Newton step of the network's adjustment,
    # solved by belief propagation. Messages are carried into the next epoch (first order) within cycles of
    # `gbp_keep_epochs` epochs, each cycle starting from empty messages: restarted every epoch, the truncated
    # solve is biased and the network-wide modes never build up; carried for good, they hold the poses
    # (docs/p2p.md).
    def _gbp_reset(self) -> None:
        for d in (self.gbp_inbox, self.gbp_var_in, self.lin_hist, self.gbp_fresh_poses,
                  self.gbp_fresh_factors, self.cheb_xi):
            d.clear()
        self._cheb_end()
        self.cheb_pending = None
        self.cheb_gauges.clear()
        self.gbp_factor = None
        self.gbp_ok = False
        self.gbp_pub = None

    def _gbp_tick(self, t_s: float) -> list:
        out: list = []
        if self.census_out and t_s - self.census_t_s >= self.config.census_interval_s:
            self.census_t_s = t_s
            entries = sorted(self.census_out)
            self.census_out = []
            while entries:
                t0 = entries[0][0]
                chunk = [e for e in entries[:1000] if e[0] - t0 <= 0xFFFF]
                entries = entries[len(chunk):]
                out.append(Broadcast(wire.encode(wire.FrameCensusMsg(self.id, t0, tuple(chunk))), "census"))
            live = self._horizon_ms() - 120_000
            kept = set(self.local.t_ms)
            self.census_best = {t: v for t, v in self.census_best.items() if t >= live or t in kept}
        if self._solver(t_s) == "chebyshev":
            return out + self._cheb_tick(t_s)
        dt, m, keep = self.gbp_interval_s, self.config.gbp_epoch_rounds, self.config.gbp_keep_epochs
        if self.gbp_solver == "alternate":
            keep = 1
        r = _round(t_s, dt)
        if r > _round(self.gbp_t_s, dt):
            self.gbp_t_s = t_s
            out += self._gbp_factor_step(r % m == 0, (r // m) % keep == 0)
        r = _round(t_s, dt, 0.5)
        if r > _round(self.gbp_var_t_s, dt, 0.5) and self._in_phase((r + 0.5) * dt, t_s):
            self.gbp_var_t_s = t_s
            out += self._gbp_variable_step(r % m == m - 1, (r // m + 1) % keep == 0)
        return out

    def _epoch(self, t_s: float) -> tuple[int, float]:
        """The Chebyshev epoch t_s is in on the shared clock, and when it started."""
        epoch_s = self.config.cheb_interval_s * self.config.cheb_iterations
        e = math.floor(t_s / epoch_s + 1e-9)
        return e, e * epoch_s

    def _in_phase(self, t_step_s: float, t_s: float) -> bool:
        """`alternate`: a step is due only if its time on the clock is in the epoch t_s is in (the other solver's
        schedule ran before it)."""
        return self.gbp_solver != "alternate" or t_step_s >= self._epoch(t_s)[1] - 1e-9

    def _solver(self, t_s: float) -> str:
        """The solver of the epoch t_s is in: `alternate` takes belief propagation in even epochs of the shared
        clock, Chebyshev in odd ones."""
        if self.gbp_solver != "alternate":
            return self.gbp_solver
        return "chebyshev" if self._epoch(t_s)[0] % 2 else "bp"

    def _owned_frames(self, posed: set[int]) -> list[dict[int, np.ndarray]]:
        """The multi-view frames this node holds more sightings of than any observing neighbour (ties: the lower
        ID), restricted to the posed neighbours: each sighting enters one factor."""
        out = []
        for t, u, d in zip(self.local.t_ms, self.local.own, self.local.nbr, strict=True):
            best = self.census_best.get(t)
            if best is not None and best > (1 + len(d), -self.id):
                continue
            views = {k: v for k, v in d.items() if k in posed}
            if views:
                views[self.id] = u
                out.append(views)
        return out

    def _gbp_incoming(self, k: int, T_cw_k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The message of variable k to this node's factor, at T_cw_k: the reference is held fixed; the own pose
        sends its belief without this factor's message; a neighbour what it sent this epoch (nothing yet: free)."""
        if k == self.ref:
            return gbp.FIXED_INFO * np.eye(6), np.zeros(6)
        if k == self.id:
            others = [m for f, m in self.gbp_inbox.items() if f != self.id]
            L = sum((m[0] for m in others), np.zeros((6, 6)))
            e = sum((gbp.reexpress(mL, me, T_lin, T_cw_k) for mL, me, T_lin, _ in others), np.zeros(6))
            return L, e
        # a pose answers a factor at the pose that factor is linearised at (the sequence number it cited)
        got = self.gbp_var_in.get(k)
        at = self.gbp_factor[3].get(k) if self.gbp_factor is not None else None
        if got is None or at is None or at[1] != got[2]:
            return np.zeros((6, 6)), np.zeros(6)
        return got[0], got[1]

    def _gbp_linearize(self) -> tuple | None:
        """This node's factor at its own pose and its neighbours' broadcast ones: (scope, Λ, η, {k: (T_cam_world
        linearised at, the neighbour's broadcast seq)}), or None (no pose, or too few owned frames)."""
        if not (self.edges or self.ba_ok or self.gbp_ok):
            return None
        posed = {k for k, g in self.nbr_pose.items() if g.reference == self.ref and k in self.intr}
        frames = self._owned_frames(posed)
        if len(frames) < self.config.gbp_min_frames:
            return None
        lin = {k: (se3.inverse(self.nbr_pose[k].T_world), self.nbr_pose[k].seq) for k in posed}
        lin[self.id] = (se3.inverse(self.T_world), -1)
        cams = {k: self.intr[k] for k in posed}
        cams[self.id] = self.cam
        try:
            scope, L, eta, _ = gbp.linearize_factor(cams, frames, {k: v[0] for k, v in lin.items()},
                                                    self.config.wand_length_m, self.config.sigma_px)
        except (gbp.FactorError, np.linalg.LinAlgError):
            self.count("gbp_factor_failures")
            return None
        self.count("gbp_factors")
        # stored as it is counted (memory_bytes), in float32; the messages are computed in float64
        return scope, L.astype(np.float32), eta.astype(np.float32), {k: lin[k] for k in scope}

    def _gbp_factor_step(self, relinearise: bool, restart: bool = True) -> list:
        """The factor's messages of this round, one unicast per neighbour in its scope; at an epoch's first round
        the factor is relinearised first and the previous epoch's messages forgotten (`restart`) or carried to
        the new linearisation point (first order)."""
        if relinearise:
            self._cheb_expire_pending()
            old = self.gbp_factor
            self.gbp_factor = self._gbp_linearize()
            if restart or old is None or self.gbp_factor is None:
                self.gbp_var_in.clear()
            else:
                new_lin, kept = self.gbp_factor[3], {}
                for k, (mL, me, seq) in self.gbp_var_in.items():
                    at, to = old[3].get(k), new_lin.get(k)
                    if k in self.gbp_fresh_poses and at is not None and to is not None and at[1] == seq:
                        kept[k] = (mL, gbp.reexpress(mL, me, at[0], to[0]), to[1])
                self.gbp_var_in = kept
            self.gbp_fresh_poses.clear()
        if self.gbp_factor is None:
            return []
        scope, L, eta, lin = self.gbp_factor
        try:
            msgs = gbp.factor_messages(L.astype(float), eta.astype(float),
                                       [self._gbp_incoming(k, lin[k][0]) for k in scope])
        except np.linalg.LinAlgError:
            self.count("gbp_factor_failures")
            return []
        out = []
        for k, (mL, me) in zip(scope, msgs, strict=True):
            if k == self.id:
                self.gbp_inbox[self.id] = (mL, me, lin[k][0], -1)
            elif k != self.ref:  # the reference does not move
                entry = wire.FactorEntry(k, lin[k][1], mL, me)
                out.append(Unicast(k, wire.encode(wire.FactorMsg(self.id, self.ref, (entry,))), "factor"))
        return out

    def _on_factor(self, msg: wire.FactorMsg, t_s: float) -> None:
        """A factor's message to this node's pose (FactorMsg), or a neighbour pose's message to this node's
        factor (VariableMsg)."""
        if not self.use_gbp:
            return
        if msg.reference != self.ref:
            self.count("factor_other_reference")
            return
        for e in msg.entries:
            if e.target != self.id:
                continue
            if isinstance(msg, wire.VariableMsg):
                self.gbp_var_in[msg.sender] = (e.info, e.eta, e.seq)
                self.gbp_fresh_poses.add(msg.sender)
                continue
            T_lin = self.lin_hist.get(e.seq)
            if T_lin is None:
                self.count("factor_unknown_pose")  # linearised at a pose this node no longer remembers
                continue
            if self._solver(t_s) == "chebyshev":  # iteration 0: the diagonal block and the gradient
                self.cheb_diag[msg.sender] = e.info
                self.cheb_grad[msg.sender] = (0, e.eta, T_lin, e.seq)
                continue
            self.gbp_inbox[msg.sender] = (e.info, e.eta, T_lin, e.seq)
            self.gbp_fresh_factors.add(msg.sender)

    def _gbp_variable_step(self, last: bool, restart_next: bool = True) -> list:
        """The own pose's part of a round: its belief (the sum of the factors' messages) less each factor's own
        message, to that factor; at an epoch's last round the pose moves to the belief's mean instead, if the
        belief is anchored to the reference (one Newton step of the network's adjustment as the factors see it);
        the factors' messages renewed this epoch are kept for the next, unless a cycle of epochs ends."""
        if self.ref == self.id or not self.gbp_inbox:
            if last:
                self._gbp_epoch_end(restart_next)
            return []
        T_now = se3.inverse(self.T_world)
        L = sum(m[0] for m in self.gbp_inbox.values()) + 1e-6 * np.eye(6)
        e = sum((gbp.reexpress(mL, me, T_lin, T_now) for mL, me, T_lin, _ in self.gbp_inbox.values()), np.zeros(6))
        if last:
            self._gbp_epoch_end(restart_next)
            self._gbp_move(L, e, T_now)
            return []
        # to each factor: the belief without that factor's message, at the pose that factor is linearised at (its
        # node knows it by the sequence number it cited; it may have missed the broadcasts since, e.g. a cluster
        # member's receiver is off)
        out = []
        for f, (mL, me, T_lin, seq) in self.gbp_inbox.items():
            if f != self.id:
                entry = wire.FactorEntry(f, seq, L - mL, gbp.reexpress(L, e, T_now, T_lin) - me)
                out.append(Unicast(f, wire.encode(wire.VariableMsg(self.id, self.ref, (entry,))), "factor"))
        return out

    def _gbp_epoch_end(self, restart_next: bool) -> None:
        """The pose's side of an epoch's end: the factors' messages are forgotten at a cycle's end, otherwise
        those renewed in this epoch are kept for the next."""
        if restart_next:
            self.gbp_inbox.clear()
        else:
            self.gbp_inbox = {f: m for f, m in self.gbp_inbox.items() if f == self.id or f in self.gbp_fresh_factors}
        self.gbp_fresh_factors.clear()

    def _gbp_move(self, L: np.ndarray, e: np.ndarray, T_now: np.ndarray) -> None:
        """The pose to the mean of the belief (Λ, η at T_now), if it is anchored to the reference."""
        try:
            delta = np.linalg.solve(L, e)
            cov_cw = np.linalg.inv(L)
        except np.linalg.LinAlgError:
            return
        if not (np.isfinite(delta).all() and np.trace(cov_cw[:3, :3]) < 0.1**2
                and np.trace(cov_cw[3:, 3:]) < np.radians(1.0) ** 2):
            return  # not anchored to the reference yet: the pose graph's pose stands
        self._take_factor_pose(se3.exp(delta) @ T_now, L)

    def _take_factor_pose(self, T_cw: np.ndarray, info_cw: np.ndarray) -> None:
        """The pose becomes the factors' (T_cam_world, with `info_cw` the information that sets the broadcast
        threshold)."""
        self.T_world = se3.inverse(T_cw)
        # loopy beliefs are overconfident (mean NEES/6 up to 170 on cube50): the pose reports the pose graph's
        # covariance (the covariance intersection of its candidates), which bounds the error; the belief sets
        # only the broadcast threshold
        self.cov_info = gbp.cov_wc_from_info_cw(self.T_world, info_cw)
        fulls = [fusion.candidate_from_neighbour(g.T_world, g.cov, edge.T_i_k, edge.cov)[2]
                 for k, edge in self.edges.items()
                 if (g := self.nbr_pose.get(k)) is not None and g.reference == self.ref]
        self.cov_world = fusion.covariance_intersection(fulls) if fulls else self.cov_info
        if not self.gbp_ok:
            self.count("gbp_takeovers")
        self.gbp_ok = True
        self.ba_ok = False
        self.pending_global = True  # the next epoch's factors are linearised at it

    # -- the Chebyshev solve (solver "chebyshev" or "alternate", docs/p2p.md "The Chebyshev solve") -----------
    # Epochs of `cheb_iterations` iterations of `cheb_interval_s` on the shared clock. At an epoch's start each
    # factor is linearised at the poses its scope broadcast, as for belief propagation. The network then solves
    # that linearisation's Gauss–Newton system H δ = g (H, g the sums of the factors' Λ, η) by Chebyshev
    # iteration preconditioned by each pose's own block of H: at an iteration's start each factor sends each pose
    # in its scope its gradient at the poses' latest trial points (with its diagonal block, at iteration 0); at
    # the middle each pose sums them and takes its Chebyshev step, and sends its new trial point to each factor;
    # at the last middle it moves there (with the free gauge, then by the world motion that puts the reference
    # back: "the free gauge" below). Every quantity is a sum over factors or local to a pose, so no message
    # crosses more than one hop, and the step is a function of the summed gradient alone: the optimum of the
    # factors is the fixed point (belief propagation truncated from empty messages has a fixed point elsewhere).
    def _cheb_tick(self, t_s: float) -> list:
        out: list = []
        dt, m = self.config.cheb_interval_s, self.config.cheb_iterations
        r_f, r_v = _round(t_s, dt), _round(t_s, dt, 0.5)
        due_f = r_f > _round(self.gbp_t_s, dt)
        due_v = r_v > _round(self.gbp_var_t_s, dt, 0.5) and self._in_phase((r_v + 0.5) * dt, t_s)
        # in their order on the clock, when one tick is late for both (a pose's step at an epoch's end comes
        # before the factors' relinearisation that starts the next)
        if due_v and (not due_f or r_v + 0.5 < r_f):
            self.gbp_var_t_s = t_s
            out += self._cheb_variable_step(int(r_v % m))
            due_v = False
        if due_f:
            self.gbp_t_s = t_s
            out += self._cheb_factor_step(int(r_f % m))
        if due_v:
            self.gbp_var_t_s = t_s
            out += self._cheb_variable_step(int(r_v % m))
        return out

    def _cheb_trial(self, T_lin: np.ndarray) -> np.ndarray:
        """This pose's trial point as a displacement from T_lin (T_cam_world; left perturbation)."""
        T_now = se3.inverse(self.T_world) if self.cheb_base is None else se3.exp(self.cheb_x) @ self.cheb_base
        return se3.log(T_now @ se3.inverse(T_lin))

    def _cheb_factor_step(self, k: int) -> list:
        """Iteration k's start: the factor's gradient on each pose of its scope, at their trial points (the
        factor relinearised first, at iteration 0)."""
        if k == 0:
            self._cheb_expire_pending()
            self.gbp_factor = self._gbp_linearize()
            self.cheb_xi.clear()
        if self.gbp_factor is None:
            return []
        scope, L, eta, lin = self.gbp_factor
        fixed = self.ref if self.config.cheb_gauge == "anchored" else None  # the pose held fixed, if any
        xi = np.zeros(6 * len(scope))
        for j, g in enumerate(scope):
            got = self.cheb_xi.get(g)
            if g == self.id:
                xi[6 * j:6 * j + 6] = self._cheb_trial(lin[g][0])
            elif got is not None and g != fixed:
                xi[6 * j:6 * j + 6] = got[1]
        grad = eta.astype(float) - L.astype(float) @ xi
        out = []
        for j, g in enumerate(scope):
            s = slice(6 * j, 6 * j + 6)
            if g == self.id:
                if k == 0:
                    self.cheb_diag[g] = L[s, s].astype(float)
                if g in self.cheb_diag:
                    self.cheb_grad[g] = (k, grad[s], lin[g][0], -1)
            elif g != fixed:
                if k == 0:
                    msg = wire.FactorMsg(self.id, self.ref, (wire.FactorEntry(g, lin[g][1], L[s, s], grad[s]),))
                else:
                    msg = wire.SolveStepMsg(self.id, self.ref, g, lin[g][1], k, 1, grad[s])
                out.append(Unicast(g, wire.encode(msg), "factor"))
        return out

    def _on_solve_step(self, msg: wire.SolveStepMsg) -> None:
        if not self.use_gbp or self.gbp_solver == "bp" or msg.target != self.id:
            return
        if msg.reference != self.ref:
            self.count("factor_other_reference")
            return
        if msg.kind == 0:  # a pose's trial point, for this node's factor
            lin = self.gbp_factor[3].get(msg.sender) if self.gbp_factor is not None else None
            got = self.cheb_xi.get(msg.sender)
            if lin is not None and lin[1] == msg.seq and (got is None or msg.iteration >= got[0]):
                self.cheb_xi[msg.sender] = (msg.iteration, msg.vec)
            return
        got = self.cheb_grad.get(msg.sender)
        T_lin = self.lin_hist.get(msg.seq)
        if T_lin is None:
            self.count("factor_unknown_pose")
        elif msg.sender in self.cheb_diag and (got is None or msg.iteration >= got[0]):
            self.cheb_grad[msg.sender] = (msg.iteration, msg.vec, T_lin, msg.seq)

    def _cheb_variable_step(self, k: int) -> list:
        """Iteration k's middle: the pose's Chebyshev step on the summed gradient, then its trial point to each
        factor; at the epoch's last iteration the pose moves to it instead (with the free gauge, once the
        reference's world motion has come; the reference sends it)."""
        last = k == self.config.cheb_iterations - 1
        free = self.config.cheb_gauge == "free"
        if (self.ref == self.id and not free) or not self.cheb_diag or (k > 0 and self.cheb_base is None):
            if last:
                self._cheb_end()
            return []
        D = sum(self.cheb_diag.values()) + 1e-6 * np.eye(6)
        r = sum((v[1] for v in self.cheb_grad.values()), np.zeros(6))
        try:
            z = np.linalg.solve(D, r)
        except np.linalg.LinAlgError:
            self.count("gbp_factor_failures")
            self._cheb_end()
            return []
        if k == 0:
            self.cheb_base = se3.inverse(self.T_world)
            self.cheb_x = np.zeros(6)
            self.cheb_heard = [0, 0]
        self.cheb_heard[0] += sum(1 for f in self.cheb_diag if self.cheb_grad.get(f, (-1,))[0] == k)
        self.cheb_heard[1] += len(self.cheb_diag)
        self.cheb_d, self.cheb_rho = gbp.chebyshev_step(k, z, self.cheb_d, self.cheb_rho, self.config.cheb_lambda_min,
                                                        self.config.cheb_lambda_max)
        self.cheb_x = self.cheb_x + self.cheb_d
        if last:
            T_new = se3.exp(self.cheb_x) @ self.cheb_base
            heard, expected = self.cheb_heard
            out = []
            if not free:
                self._cheb_move(T_new, self.cheb_base, D, heard < (1.0 - self.config.cheb_max_missing) * expected)
            else:
                epoch = self._epoch(self.last_t_s)[0] & 0xFFFF
                self.cheb_peers = self._cheb_links()
                if self.ref == self.id:
                    # the rigid motion of the world that takes the reference back: T_new · W = base
                    w = se3.log(se3.inverse(self.cheb_base) @ se3.exp(-self.cheb_x) @ self.cheb_base)
                    if np.isfinite(w).all():
                        out = self._on_gauge(wire.GaugeMsg(self.id, self.id, epoch, w))
                elif heard < (1.0 - self.config.cheb_max_missing) * expected:
                    self._cheb_move(T_new, self.cheb_base, D, True)
                else:
                    self.cheb_pending = (epoch, T_new, self.cheb_base, D)
                    if epoch in self.cheb_gauges:  # the gauge came first (a body whose ticks lag)
                        self._cheb_apply_gauge(epoch)
            self._cheb_end()
            return out
        out = []
        for f, (_, _, T_lin, seq) in self.cheb_grad.items():
            if f != self.id:
                msg = wire.SolveStepMsg(self.id, self.ref, f, seq, k, 0, self._cheb_trial(T_lin))
                out.append(Unicast(f, wire.encode(msg), "factor"))
        return out

    def _cheb_end(self) -> None:
        """The pose's epoch ends: its preconditioner, gradients and iterate are forgotten."""
        self.cheb_diag.clear()
        self.cheb_grad.clear()
        self.cheb_base = None

    def _cheb_move(self, T_new: np.ndarray, T_base: np.ndarray, D: np.ndarray, incomplete: bool) -> None:
        """The epoch's step: the pose moves from T_base to T_new (T_cam_world), unless it missed gradients or
        the step is not finite or too large."""
        moved_m, moved_rad = se3.distance(se3.inverse(T_new), se3.inverse(T_base))
        if incomplete:
            # lost messages: the residuals were stale (with 20 % loss a run went to 177 mm this way)
            self.count("gbp_steps_incomplete")
        elif not np.isfinite(T_new).all() or moved_m > self.config.gbp_step_max_m or (
                moved_rad > np.radians(self.config.gbp_step_max_deg)):
            self.count("gbp_steps_refused")
        else:
            self._take_factor_pose(T_new, D)
        if self.gbp_solver == "alternate" and self.gbp_ok:
            self.gbp_pub = (self.T_world.copy(), self.cov_world.copy())

    # -- the free gauge (`cheb_gauge` "free", docs/p2p.md "The gauge") ------------------------------------------
    # With every pose free the summed system is singular along the network's rigid motions, which the iteration
    # leaves alone, and the modes that are slowest with the reference held fixed (the network turning about it)
    # are gone. At the epoch's end the reference sends the world motion W that takes it back to where it was;
    # every node relays it once over its links of the solve (unicasts, so a cluster member with its receiver off
    # hears it) and a pose moves to T_new · W. A pose that has not heard W by the next epoch's start stays.
    def _cheb_links(self) -> set[int]:
        """The nodes this one exchanged the solve's messages with: its factor's scope and its pose's factors."""
        scope = set(self.gbp_factor[0]) if self.gbp_factor is not None else set()
        return (scope | set(self.cheb_grad)) - {self.id}

    def _on_gauge(self, msg: wire.GaugeMsg) -> list:
        if self.config.cheb_gauge != "free" or not self.use_gbp:
            return []
        if msg.reference != self.ref:
            self.count("gauge_other_reference")
            return []
        if msg.epoch in self.cheb_gauges:
            return []  # relayed to this node by another path
        self.cheb_gauges[msg.epoch] = np.asarray(msg.w, dtype=float)
        for e in sorted(self.cheb_gauges, key=lambda e: (msg.epoch - e) & 0xFFFF)[4:]:
            del self.cheb_gauges[e]
        if self.cheb_pending is not None and self.cheb_pending[0] == msg.epoch:
            self._cheb_apply_gauge(msg.epoch)
        relay = wire.encode(wire.GaugeMsg(self.id, msg.reference, msg.epoch, msg.w))
        return [Unicast(k, relay, "gauge") for k in sorted((self.cheb_peers | self._cheb_links()) - {msg.sender})]

    def _cheb_apply_gauge(self, epoch: int) -> None:
        _, T_new, T_base, D = self.cheb_pending
        self.cheb_pending = None
        self._cheb_move(T_new @ se3.exp(self.cheb_gauges[epoch]), T_base, D, False)

    def _cheb_expire_pending(self) -> None:
        """A new epoch starts: a step still waiting for its gauge is dropped (the pose stays)."""
        if self.cheb_pending is not None:
            self.count("gbp_gauge_missing")
            self.cheb_pending = None

    # -- reporting ---------------------------------------------------------------------------------
    def estimates(self) -> dict[int, PoseEstimate]:
        if (not self.edges and not self.ba_ok and not self.gbp_ok) or (self.ref == self.id and not self.nbr_pose):
            return {}
        T, C = self.gbp_pub if (self.gbp_ok and self.gbp_pub is not None) else (self.T_world, self.cov_world)
        return {self.id: PoseEstimate(self.ref, T.copy(), C.copy(), self.hops)}

    def memory_bytes(self) -> int:
        n = len(self.own) + sum(len(w) for w in self.nbr.values())
        n += sum(len(d) for d in self.mv_pending.values()) + self.local.n_measurements()
        if not self.deferred:
            n += 2 * sum(len(p) for p in self.pairs.values())
            n += 2 * sum(len(v) for v in self.pending_evict.values())
        # a Chebyshev diagonal block with its gradient is counted as a message, a trial point as a pose
        gbp_msgs = len(self.gbp_inbox) + len(self.gbp_var_in) + len(self.cheb_diag)
        poses = len(self.lin_hist) + len(self.cheb_xi) + len(self.cheb_gauges)
        if self.cheb_pending is not None:  # a step waiting for its gauge: two poses and a block, as a message
            poses, gbp_msgs = poses + 2, gbp_msgs + 1
        # a census entry is two numbers; the factor over n poses 6n(6n + 1)/2 + 6n numbers and the n poses
        gbp_bytes = gbp_msgs * GBP_MSG_BYTES + poses * GBP_POSE_BYTES
        gbp_bytes += (len(self.census_best) + len(self.census_out)) * 16
        if self.gbp_factor is not None:
            n_s = len(self.gbp_factor[0])
            gbp_bytes += 4 * (3 * n_s * (6 * n_s + 1) + 6 * n_s) + GBP_POSE_BYTES * n_s
        return n * MEAS_BYTES + gbp_bytes

    # -- persistence -------------------------------------------------------------------------------
    def snapshot(self) -> dict:
        d = self._base_snapshot()
        d.update(
            {
                "ended": self.ended,
                "own": self.own.to_json(),
                "nbr": {str(k): w.to_json() for k, w in self.nbr.items()},
                "pairs": {str(k): p.to_json() for k, p in self.pairs.items()},
                "edges": {
                    str(k): {
                        "T": e.T_i_k.tolist(),
                        "cov": e.cov.tolist(),
                        "n": e.n_frames,
                        "seq": e.seq,
                        "owner": e.owner,
                    }
                    for k, e in self.edges.items()
                },
                "edge_sent": {
                    str(k): [s[0].tolist(), s[1].tolist(), s[2]] for k, s in self.edge_sent.items()
                },
                "pending_edges": sorted(self.pending_edges),
                "cold_n": {str(k): v for k, v in self.cold_n.items()},
                "priors": {str(k): p.to_json() for k, p in self.priors.items()},
                "pending_evict": {
                    str(k): [[a.ravel().tolist(), b.ravel().tolist()] for a, b in v]
                    for k, v in self.pending_evict.items()
                },
                "set_est": {str(k): [v[0].tolist(), v[1].tolist(), v[2], v[3]] for k, v in self.set_est.items()},
                "nbr_pose": {
                    str(k): {
                        "ref": g.reference,
                        "T": g.T_world.tolist(),
                        "cov": g.cov.tolist(),
                        "hops": g.hops,
                        "seq": g.seq,
                    }
                    for k, g in self.nbr_pose.items()
                },
                "ref": self.ref,
                "T_world": self.T_world.tolist(),
                "cov_world": self.cov_world.tolist(),
                "cov_info": self.cov_info.tolist(),
                "hops": self.hops,
                "lost_ref": None if self.lost_ref is None else list(self.lost_ref),
                "global_seq": self.global_seq,
                "global_sent": None
                if self.global_sent is None
                else [
                    self.global_sent[0],
                    self.global_sent[1].tolist(),
                    self.global_sent[2].tolist(),
                    self.global_sent[3],
                ],
                "pending_global": self.pending_global,
                "dirty": self.dirty,
                "last_t_s": _num(self.last_t_s),
                "mv_pending": [[t, target, {str(k): v.ravel().tolist() for k, v in d.items()}]
                               for (t, target), d in self.mv_pending.items()],
                "local": self.local.to_json(),
                "ba_t_s": _num(self.ba_t_s),
                "ba_ok": self.ba_ok,
                "ba_stats": self.ba_stats,
                "nb_edges": {str(k): {"T": e.T_i_k.tolist(), "cov": e.cov.tolist(), "n": e.n_frames, "seq": e.seq}
                             for k, e in self.nb_edges.items()},
                "nb_t_s": _num(self.nb_t_s),
                "t_cap_ms": self.t_cap_ms,
                "gbp": self._gbp_to_json(),
            }
        )
        return d

    def _gbp_to_json(self) -> dict:
        def msgs(d):
            return {str(k): [v[0].tolist(), v[1].tolist(), *[x.tolist() if isinstance(x, np.ndarray) else x
                                                             for x in v[2:]]] for k, v in d.items()}

        return {
            "census_best": [[t, n, m] for t, (n, m) in self.census_best.items()],
            "census_out": [list(e) for e in self.census_out],
            "census_t_s": _num(self.census_t_s),
            "inbox": msgs(self.gbp_inbox),
            "var_in": msgs(self.gbp_var_in),
            "factor": None if self.gbp_factor is None else {
                "scope": list(self.gbp_factor[0]), "info": self.gbp_factor[1].tolist(),
                "eta": self.gbp_factor[2].tolist(),
                "lin": {str(k): [T.tolist(), q] for k, (T, q) in self.gbp_factor[3].items()}},
            "lin_hist": {str(q): T.tolist() for q, T in self.lin_hist.items()},
            "t_s": _num(self.gbp_t_s),
            "var_t_s": _num(self.gbp_var_t_s),
            "ok": self.gbp_ok,
            "fresh_poses": sorted(self.gbp_fresh_poses),
            "fresh_factors": sorted(self.gbp_fresh_factors),
            "cheb": {
                "xi": {str(k): [q, v.tolist()] for k, (q, v) in self.cheb_xi.items()},
                "diag": {str(k): v.tolist() for k, v in self.cheb_diag.items()},
                "grad": {str(k): [q, v.tolist(), T.tolist(), seq] for k, (q, v, T, seq) in self.cheb_grad.items()},
                "base": None if self.cheb_base is None else self.cheb_base.tolist(),
                "x": self.cheb_x.tolist(), "d": self.cheb_d.tolist(), "rho": self.cheb_rho,
                "heard": list(self.cheb_heard),
                "peers": sorted(self.cheb_peers),
                "pending": None if self.cheb_pending is None else [
                    self.cheb_pending[0], *(a.tolist() for a in self.cheb_pending[1:])],
                "gauges": {str(e): w.tolist() for e, w in self.cheb_gauges.items()},
                "pub": None if self.gbp_pub is None else [self.gbp_pub[0].tolist(), self.gbp_pub[1].tolist()],
            },
        }

    def _gbp_from_json(self, g: dict) -> None:
        def msgs(d, n_arrays):
            return {int(k): (mat(v[0]), np.asarray(v[1], dtype=float),
                             *[mat(x) if j < n_arrays else x for j, x in enumerate(v[2:])])
                    for k, v in d.items()}

        self.census_best = {int(t): (int(n), int(m)) for t, n, m in g["census_best"]}
        self.census_out = [(int(t), int(n)) for t, n in g["census_out"]]
        self.census_t_s = _unnum(g["census_t_s"])
        # (snapshots before session 7 lack the sequence number a message cited: those messages expire, as they
        # would at the epoch's end)
        self.gbp_inbox = {k: v for k, v in msgs(g["inbox"], 1).items() if len(v) == 4}
        self.gbp_var_in = {k: (v[0], v[1], int(v[2])) for k, v in msgs(g["var_in"], 0).items()}
        f = g.get("factor")
        self.gbp_factor = None if f is None else (
            [int(k) for k in f["scope"]], np.asarray(f["info"], dtype=np.float32),
            np.asarray(f["eta"], dtype=np.float32),
            {int(k): (mat(T), int(q)) for k, (T, q) in f["lin"].items()})
        self.lin_hist = {int(q): mat(T) for q, T in g["lin_hist"].items()}
        self.gbp_t_s = _unnum(g["t_s"])
        self.gbp_var_t_s = _unnum(g.get("var_t_s"))
        self.gbp_ok = bool(g["ok"])
        self.gbp_fresh_poses = {int(k) for k in g.get("fresh_poses", [])}
        self.gbp_fresh_factors = {int(k) for k in g.get("fresh_factors", [])}
        c = g.get("cheb")
        if c is not None:  # (snapshots before session 8 have none: the solve starts at the next epoch)
            self.cheb_xi = {int(k): (int(q), np.asarray(v, dtype=float)) for k, (q, v) in c["xi"].items()}
            self.cheb_diag = {int(k): mat(v) for k, v in c["diag"].items()}
            self.cheb_grad = {int(k): (int(q), np.asarray(v, dtype=float), mat(T), int(seq))
                              for k, (q, v, T, seq) in c["grad"].items()}
            self.cheb_base = None if c["base"] is None else mat(c["base"])
            self.cheb_x = np.asarray(c["x"], dtype=float)
            self.cheb_d = np.asarray(c["d"], dtype=float)
            self.cheb_rho = float(c["rho"])
            self.cheb_heard = [int(v) for v in c["heard"]]
            self.cheb_peers = {int(k) for k in c.get("peers", [])}
            p = c.get("pending")
            self.cheb_pending = None if p is None else (int(p[0]), mat(p[1]), mat(p[2]), mat(p[3]))
            self.cheb_gauges = {int(e): np.asarray(w, dtype=float) for e, w in c.get("gauges", {}).items()}
            self.gbp_pub = None if c["pub"] is None else (mat(c["pub"][0]), mat(c["pub"][1]))

    def _restore(self, d: dict) -> None:
        self.ended = bool(d["ended"])
        self.own = MeasurementWindow.from_json(d["own"])
        self.nbr = {int(k): MeasurementWindow.from_json(w) for k, w in d["nbr"].items()}
        self.pairs = {int(k): PairSet.from_json(p) for k, p in d["pairs"].items()}
        self.edges = {
            int(k): Edge(mat(e["T"]), mat(e["cov"]), int(e["n"]), int(e["seq"]), bool(e["owner"]))
            for k, e in d["edges"].items()
        }
        self.edge_sent = {int(k): (mat(s[0]), mat(s[1]), float(s[2])) for k, s in d["edge_sent"].items()}
        self.pending_edges = {int(k) for k in d["pending_edges"]}
        self.cold_n = {int(k): int(v) for k, v in d["cold_n"].items()}
        self.priors = {int(k): EdgePrior.from_json(p) for k, p in d["priors"].items()}
        self.pending_evict = {int(k): [(mat(a).reshape(2, 2), mat(b).reshape(2, 2)) for a, b in v]
                              for k, v in d["pending_evict"].items()}
        self.set_est = {int(k): (mat(v[0]), mat(v[1]), float(v[2]), int(v[3])) for k, v in d["set_est"].items()}
        self.nbr_pose = {
            int(k): NeighbourPose(int(g["ref"]), mat(g["T"]), mat(g["cov"]), int(g["hops"]), int(g["seq"]))
            for k, g in d["nbr_pose"].items()
        }
        self.ref = int(d["ref"])
        self.T_world = mat(d["T_world"])
        self.cov_world = mat(d["cov_world"])
        self.cov_info = mat(d["cov_info"])
        self.hops = int(d["hops"])
        lr = d.get("lost_ref")
        self.lost_ref = None if lr is None else (int(lr[0]), int(lr[1]), float(lr[2]))
        self.global_seq = int(d["global_seq"])
        gs = d["global_sent"]
        self.global_sent = None if gs is None else (int(gs[0]), mat(gs[1]), mat(gs[2]), float(gs[3]))
        self.pending_global = bool(d["pending_global"])
        self.dirty = bool(d["dirty"])
        self.last_t_s = _unnum(d["last_t_s"])
        # [t_ms, target, sightings]; [t_ms, sightings] before session 7 (one wand)
        self.mv_pending = {(int(e[0]), int(e[1]) if len(e) == 3 else 0): {
            int(k): mat(v).reshape(2, 2) for k, v in e[-1].items()} for e in d.get("mv_pending", [])}
        if "local" in d:
            self.local = LocalFrames.from_json(d["local"])
        self.ba_t_s = _unnum(d.get("ba_t_s"))
        self.ba_ok = bool(d.get("ba_ok", False))
        self.ba_stats = dict(d.get("ba_stats", {}))
        self.nb_edges = {int(k): Edge(mat(e["T"]), mat(e["cov"]), int(e["n"]), int(e["seq"]), True)
                         for k, e in d.get("nb_edges", {}).items()}
        self.nb_t_s = _unnum(d.get("nb_t_s"))
        self.t_cap_ms = int(d.get("t_cap_ms", -(2**62)))
        if "gbp" in d:
            self._gbp_from_json(d["gbp"])
        if not math.isfinite(self.last_t_s):
            self.last_t_s = 0.0
