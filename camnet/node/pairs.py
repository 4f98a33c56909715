"""Edge estimation: each pair edge's bounded correspondence set, the prior of its evicted frames, its two-view fits.

A correspondence is one capture in which both cameras saw both LEDs. Per neighbour the estimating node keeps a
bounded, well-spread set (`correspondences.PairSet`: at most `pairs.capacity` frames, cells over both images and
the depth range, a new frame evicting a random one of the most crowded cell). An evicted frame is not lost: in
batches of `EVICT_BATCH` its information on the edge pose (its wand triangulated and eliminated,
`marginal.evicted_information`) is added to the edge's prior, linearised at the edge's current estimate. The
edge is re-estimated from its whole set (`estimate_pair(method="ml")`, warm-started at the current edge) on a
geometric schedule, and the set's fit and the prior combine by adding information: the set and the evicted
frames are disjoint, so nothing is counted twice.

`add` and `estimate_all` return the new two-view estimate of an edge when it changed; the node hands it to the
edge table (`edges.EdgeTable`), which decides what the edge is. The one writer of the sets, priors and fits.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from camnet.geometry.camera import PinholeCamera
from camnet.node import fusion
from camnet.node.base import Counters
from camnet.node.config import NodeConfig
from camnet.node.correspondences import PairSet, wand_px
from camnet.node.marginal import EdgePrior, evicted_information

EVICT_BATCH = 50  # evicted frames are folded into the edge's prior in batches (vectorised; ≤ 50 held)


@dataclass
class SetFit:
    """The last two-view fit of a set alone."""

    T_i_k: np.ndarray
    cov: np.ndarray
    sigma_px: float
    n_frames: int


@dataclass
class TwoView:
    """A two-view estimate of edge (i, k): the set's fit with the evicted frames' prior. T_i_k maps camera k's
    frame into camera i's; cov is over its left perturbation."""

    T_i_k: np.ndarray
    cov: np.ndarray
    n_frames: int


@dataclass
class PairsState:
    sets: dict[int, PairSet] = field(default_factory=dict)
    priors: dict[int, EdgePrior] = field(default_factory=dict)
    pending_evict: dict[int, list[tuple[np.ndarray, np.ndarray]]] = field(default_factory=dict)
    fits: dict[int, SetFit] = field(default_factory=dict)
    cold_n: dict[int, int] = field(default_factory=dict)  # set size at the last cold start
    failures: dict[int, int] = field(default_factory=dict)  # fits of the edge that failed


class EdgeEstimator:
    """`unbounded=True` keeps every frame and fits only on `estimate_all` (the offline baseline). `fit` is the
    two-view estimator (`calib.twoview.estimate_pair` unless a test gives another)."""

    def __init__(self, cam: PinholeCamera, config: NodeConfig, rng: np.random.Generator, counters: Counters,
                 state: PairsState | None = None, *, unbounded: bool = False,
                 fit: Callable | None = None) -> None:
        from camnet.calib.twoview import estimate_pair

        self.fit = fit or estimate_pair
        self.cam = cam
        self.config = config
        self.pc = config.pairs
        self.rng = rng
        self.count = counters
        self.state = state or PairsState()
        self.unbounded = unbounded

    def __len__(self) -> int:
        return len(self.state.sets)

    def set_size(self, k: int) -> int | None:
        ps = self.state.sets.get(k)
        return None if ps is None else len(ps)

    def short_wand(self, uv_i: np.ndarray, uv_k: np.ndarray) -> bool:
        """Is the wand too short in either image for a two-view estimate (`pairs.min_wand_px`)?"""
        m = self.pc.min_wand_px
        if m > 0.0 and min(wand_px(uv_i), wand_px(uv_k)) < m:
            self.count("short_wand_frames")
            return True
        return False

    def add(self, k: int, t_ms: int, uv_i: np.ndarray, uv_k: np.ndarray, cam_k: PinholeCamera,
            edge_now: Callable[[int], np.ndarray | None], *, estimate: bool = True) -> TwoView | None:
        """A correspondence with neighbour k. `edge_now(k)` is the edge's current estimate (T_i_k) or None: the
        warm start of a fit and the point evicted frames are linearised at. Returns a new estimate of the edge
        when one was made (a fit, or a batch of evicted frames folded in)."""
        if self.short_wand(uv_i, uv_k):
            return None
        st = self.state
        ps = st.sets.get(k)
        if ps is None:
            cap = None if self.unbounded else self.pc.capacity
            ps = st.sets[k] = PairSet(cap, (self.cam.width, self.cam.height), (cam_k.width, cam_k.height))
        evicted = ps.add(t_ms, uv_i, uv_k, self.rng)
        out = None
        if evicted is not None:
            pend = st.pending_evict.setdefault(k, [])
            pend.append(evicted)
            if len(pend) >= EVICT_BATCH:
                if k in st.fits:
                    self._fold_evicted(k, edge_now(k), cam_k)
                    out = self._combine(k)
                else:
                    del pend[0]
                    self.count("evicted_without_estimate")
        if estimate and not self.unbounded:
            out = self.maybe_estimate(k, cam_k, edge_now) or out
        return out

    def maybe_estimate(self, k: int, cam_k: PinholeCamera, edge_now: Callable[[int], np.ndarray | None]
                       ) -> TwoView | None:
        """Fit the edge if its set is due: at `pairs.min_frames` the first time; while the set fills, whenever it
        has grown by half; once full (evicted frames then feed the prior continuously), whenever the frames seen
        have grown by `pairs.reestimate_fraction`."""
        ps = self.state.sets.get(k)
        if ps is None:
            return None
        n = len(ps)
        if n < self.pc.min_frames:
            return None
        if edge_now(k) is not None or ps.total_seen > n or self.state.failures.get(k):
            growing = ps.capacity is None or ps.n_at_estimate < ps.capacity
            frac = 0.5 * ps.n_at_estimate if growing else self.pc.reestimate_fraction * ps.total_seen
            need = max(self.pc.reestimate_min_new, int(frac))
            if ps.new_since_estimate < need:
                return None
        return self.estimate(k, cam_k, edge_now(k))

    def estimate(self, k: int, cam_k: PinholeCamera, T_warm: np.ndarray | None) -> TwoView | None:
        from camnet.calib.twoview import PairFailure

        st = self.state
        ps = st.sets.get(k)
        if ps is None or len(ps) < self.pc.min_frames:
            return None
        if ps.cells.distinct() < self.pc.min_cells:
            return None  # frames from a short stretch of waving: two-view geometry is ambiguous there
        uv_i, uv_k = ps.arrays()
        ps.new_since_estimate = 0
        ps.n_at_estimate = len(ps)

        def run(T_init):
            return self.fit(self.cam, cam_k, uv_i, uv_k, self.config.wand_length_m, method="ml",
                                 sigma_px=self.config.sigma_px, T_init_cam_i_cam_k=T_init,
                                 min_frames=self.pc.min_frames, rng=self.rng)

        results = []
        if T_warm is not None:
            with contextlib.suppress(PairFailure, np.linalg.LinAlgError):
                results.append(run(T_warm))
        # a warm start can sit in a wrong basin found from few frames: start cold again whenever the set has
        # grown by half since the last cold start, and keep the fit that explains more frames better
        if T_warm is None or len(ps) >= 1.5 * st.cold_n.get(k, 0) or not results:
            st.cold_n[k] = len(ps)
            with contextlib.suppress(PairFailure, np.linalg.LinAlgError):
                results.append(run(None))
        if not results:
            self.count("pair_failures")
            st.failures[k] = st.failures.get(k, 0) + 1
            return None
        est = min(results, key=lambda e: (-e.n_frames, e.rms_px))
        if not (np.isfinite(est.cov).all() and np.linalg.eigvalsh(0.5 * (est.cov + est.cov.T)).min() > 0):
            # a degenerate fit claims a direction known exactly (or nothing): it would poison every fusion and
            # every fold that inverts it
            self.count("pair_singular_covariance")
            return None
        self.count("pair_estimates")
        st.fits[k] = SetFit(est.T_cam_i_cam_k, est.cov, est.sigma_px, est.n_frames)
        # evicted frames waiting to be folded are linearised at the new fit
        self._fold_evicted(k, est.T_cam_i_cam_k, cam_k)
        return self._combine(k)

    def estimate_all(self, cams: Callable[[int], PinholeCamera | None]) -> dict[int, TwoView]:
        """Every edge once from all its frames (the offline baseline at the end of the data)."""
        out = {}
        for k in sorted(self.state.sets):
            cam_k = cams(k)
            if cam_k is not None:
                e = self.estimate(k, cam_k, None)
                if e is not None:
                    out[k] = e
        return out

    def _fold_evicted(self, k: int, T_lin: np.ndarray | None, cam_k: PinholeCamera) -> None:
        """Add the pending evicted frames' information to the edge's prior, at T_lin."""
        st = self.state
        pend = st.pending_evict.get(k)
        if not pend or T_lin is None:
            return
        if st.sets[k].n_at_estimate < self.pc.capacity:
            pend.clear()  # not yet estimated from a full set: too uncertain to linearise the evicted frames at
            self.count("evicted_before_full_estimate")
            return
        sigma = self.config.sigma_px or st.fits[k].sigma_px
        H, g, n = evicted_information(self.cam, cam_k, T_lin, np.stack([a for a, _ in pend]),
                                      np.stack([b for _, b in pend]), self.config.wand_length_m, sigma)
        st.priors.setdefault(k, EdgePrior()).add(T_lin, H, g, n)
        self.count("evicted_frames_kept", n)
        pend.clear()

    def _combine(self, k: int) -> TwoView:
        """The set's last fit with the prior of the evicted frames."""
        st = self.state
        fit = st.fits[k]
        prior = st.priors.get(k)
        T, cov = (fit.T_i_k, fit.cov) if prior is None else prior.combine(fit.T_i_k, fit.cov)
        if prior is not None and fusion.mahalanobis2(fit.T_i_k, T, fit.cov) > fusion.CHI2_6DOF_999:
            # the set disagrees with the frames it let go: they were linearised at an estimate that has since
            # moved (an early fit from few frames); their information is no longer valid there
            st.priors.pop(k)
            self.count("prior_resets")
            prior = None
            T, cov = fit.T_i_k, fit.cov
        return TwoView(T, cov, fit.n_frames + (0 if prior is None else prior.frames))

    def drop(self, k: int) -> None:
        """Everything of edge k (its set, prior, fits): one of its cameras moved."""
        st = self.state
        for d in (st.sets, st.priors, st.pending_evict, st.fits, st.cold_n, st.failures):
            d.pop(k, None)

    def drop_all(self) -> None:
        """Every edge's data: the own camera moved."""
        for k in sorted(set(self.state.sets) | set(self.state.fits) | set(self.state.priors)):
            self.drop(k)

    def take_frames(self, k: int) -> PairSet | None:
        """Remove and return edge k's set (its frames move to the other end, cluster approach)."""
        return self.state.sets.pop(k, None)

    def n_measurements(self) -> int:
        """Measurement tuples held (two per stored frame)."""
        n = sum(len(p) for p in self.state.sets.values())
        return 2 * (n + sum(len(v) for v in self.state.pending_evict.values()))
