"""Sparse bundle adjustment for LED-wand data, with the wand length enforced exactly.

Unknowns:
* each free camera's pose T_cam_world (6 dof, left perturbation: T ← exp(ξ^) T, ξ = [ρ, φ]);
* optionally, intrinsics of chosen cameras (`intrinsics_free`): the focal length f (fx = f, fy = f · fy/fx of the
  start, so the aspect ratio is kept), the principal point (cx, cy) and the radial coefficient k1, in pixels
  (k1 unitless), additive; they join the camera's block, so the reduced system is d·C × d·C with d = 6 + the
  intrinsic slots in use (`INTRINSIC_SLOTS`), slots a camera does not estimate held by a unit diagonal;
* each frame's wand: midpoint m (3) and unit direction u (2 dof on the sphere), so that
  LED1 = m + (L/2) u and LED2 = m − (L/2) u are exactly L apart.

Residuals are distorted-pixel reprojection errors (the noise lives there). Levenberg-Marquardt on the normal
equations with the frames eliminated by the Schur complement (frame blocks are 5×5 and independent), so the
reduced camera system is d·C × d·C, assembled frame by frame from the pairs of cameras that share it (the
per-observation passes are compiled loops, `ba_kernels`). A Huber loss
(IRLS weights) limits outliers' pull. The pose covariance is σ² × the inverse reduced camera matrix at the
solution (undamped), i.e. the marginal covariance with the wand positions eliminated.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from camnet.calib import ba_kernels
from camnet.geometry import se3
from camnet.geometry.camera import PinholeCamera

log = logging.getLogger(__name__)


@dataclass
class WandObservations:
    """LED sightings, one row per LED per camera per frame (only rows that take part in the adjustment)."""

    cam: np.ndarray  # (n,) camera index
    frame: np.ndarray  # (n,) frame index
    led: np.ndarray  # (n,) 0 = LED1, 1 = LED2
    uv: np.ndarray  # (n, 2) distorted pixels

    def __len__(self) -> int:
        return len(self.cam)

    def subset(self, mask: np.ndarray) -> WandObservations:
        return WandObservations(self.cam[mask], self.frame[mask], self.led[mask], self.uv[mask])


# the intrinsic parameters the adjustment can estimate, in the order of their slots in a camera's block
INTRINSIC_SLOTS = ("focal", "principal_point", "k1")
_SLOT_WIDTH = {"focal": 1, "principal_point": 2, "k1": 1}


@dataclass
class BAState:
    T_cam_world: np.ndarray  # (C, 4, 4)
    m: np.ndarray  # (F, 3) wand midpoints, world
    u: np.ndarray  # (F, 3) unit directions LED2 -> LED1, world
    # (C, 4) [fx, cx, cy, k1] of every camera when intrinsics are estimated (fy = fx · the start's fy/fx); None:
    # the adjuster's cameras as given
    intr: np.ndarray | None = None

    def copy(self) -> BAState:
        return BAState(self.T_cam_world.copy(), self.m.copy(), self.u.copy(),
                       None if self.intr is None else self.intr.copy())


@dataclass
class BAResult:
    state: BAState
    residuals: np.ndarray  # (n, 2) px
    weights: np.ndarray  # (n,) final IRLS weights
    sigma_px: float  # σ used for the covariance (estimated unless given)
    cost: float
    iterations: int
    converged: bool
    cam_cov: np.ndarray | None = None  # (C, 6, 6) left-perturbation cov. of T_cam_world (zeros if fixed)
    # (C, 4, 4) covariance of [fx, cx, cy, k1] (zeros where not estimated), marginal over poses and wands
    intr_cov: np.ndarray | None = None
    cameras: list[PinholeCamera] | None = None  # the cameras with the estimated intrinsics (set by the solve)
    S_inv: np.ndarray | None = None  # full inverse reduced camera matrix (free cameras), unscaled
    history: list[float] = field(default_factory=list)


def tangent_basis(u: np.ndarray) -> np.ndarray:
    """(F, 3, 2) orthonormal bases of the planes perpendicular to unit vectors u (ba_kernels.tangent_basis)."""
    return ba_kernels.tangent_basis(np.ascontiguousarray(u, dtype=float).reshape(-1, 3))


class WandBundleAdjuster:
    """Holds the fixed structure of a problem (who sees what) so iterations only redo the numbers."""

    def __init__(self, cameras: list[PinholeCamera], obs: WandObservations, n_frames: int,
                 wand_length_m: float, fixed: set[int] | frozenset[int],
                 intrinsics_free: dict[int, tuple[str, ...]] | None = None) -> None:
        """`fixed`: cameras whose pose is held. `intrinsics_free`: camera index -> the INTRINSIC_SLOTS it estimates
        (its pose may still be held); the state then carries `intr` (`initial_intrinsics`)."""
        order = np.lexsort((obs.frame, obs.cam))
        self.obs = obs.subset(order)
        self.order = order  # self.obs = obs[order]
        self.cameras = cameras
        self.C = len(cameras)
        self.F = n_frames
        self.half_L = 0.5 * wand_length_m
        self.fixed = frozenset(fixed)
        self.intrinsics_free = {c: tuple(v) for c, v in (intrinsics_free or {}).items() if v}
        for c, v in self.intrinsics_free.items():
            bad = [k for k in v if k not in INTRINSIC_SLOTS]
            if bad or not 0 <= c < self.C:
                raise ValueError(f"intrinsics_free: camera {c}, parameters {v} (known: {INTRINSIC_SLOTS})")
        used = {k for v in self.intrinsics_free.values() for k in v}
        self.slots = [k for k in INTRINSIC_SLOTS if k in used]
        self.d = 6 + sum(_SLOT_WIDTH[k] for k in self.slots)  # a camera's block
        # which of a camera's d unknowns are estimated: the pose unless held, and its own intrinsic slots
        self.active = np.zeros((self.C, self.d), dtype=bool)
        cols = {}
        for c in range(self.C):
            self.active[c, :6] = c not in self.fixed
            col = 6
            for k in self.slots:
                cols[k] = col
                self.active[c, col:col + _SLOT_WIDTH[k]] = k in self.intrinsics_free.get(c, ())
                col += _SLOT_WIDTH[k]
        self._cols = tuple(cols.get(k, -1) for k in INTRINSIC_SLOTS)
        self._active = self.active.astype(float)
        self.free = [c for c in range(self.C) if self.active[c].any()]
        self.free_index = np.full(self.C, -1)
        self.free_index[self.free] = np.arange(len(self.free))
        self.sign = np.where(self.obs.led == 0, 1.0, -1.0)
        starts = np.searchsorted(self.obs.cam, np.arange(self.C + 1))
        self.cam_slices = [slice(starts[c], starts[c + 1]) for c in range(self.C)]
        # (camera, frame) pairs: obs of the same camera and frame share one W block
        key = self.obs.cam.astype(np.int64) * self.F + self.obs.frame
        self.pair_keys, self.pair_of_obs = np.unique(key, return_inverse=True)
        self.pair_cam = self.pair_keys // self.F
        self.pair_frame = self.pair_keys % self.F
        self.pair_free = self.free_index[self.pair_cam]
        self._sh = self.sign * self.half_L
        self._intr = np.array([[c.fx, c.fy, c.cx, c.cy, *c.dist] for c in cameras], dtype=float).reshape(-1, 9)
        self._aspect = np.array([c.fy / c.fx for c in cameras])
        self._cam = np.ascontiguousarray(self.obs.cam, dtype=np.int64)
        self._frame = np.ascontiguousarray(self.obs.frame, dtype=np.int64)
        self._pair = np.ascontiguousarray(self.pair_of_obs, dtype=np.int64)
        self._uv = np.ascontiguousarray(self.obs.uv, dtype=float)
        # the pairs of a free camera, grouped by frame (the Schur complement's terms)
        free_pairs = np.flatnonzero(self.pair_free >= 0)
        self._free_pairs = free_pairs[np.argsort(self.pair_frame[free_pairs], kind="stable")]
        self._frame_ptr = np.searchsorted(self.pair_frame[self._free_pairs], np.arange(self.F + 1)).astype(np.int64)
        self._pair_slot = np.ascontiguousarray(self.pair_free, dtype=np.int64)
        self._pair_frame = np.ascontiguousarray(self.pair_frame, dtype=np.int64)
        self._free = np.asarray(self.free, dtype=np.int64)
        self._held = np.flatnonzero(~self.active[self.free].ravel())  # the reduced system's held unknowns

    def initial_intrinsics(self) -> np.ndarray:
        """(C, 4) [fx, cx, cy, k1] of the cameras given: the `intr` a state starts from."""
        return np.array([[c.fx, c.cx, c.cy, c.dist[0]] for c in self.cameras], dtype=float)

    def cameras_of(self, state: BAState) -> list[PinholeCamera]:
        """The cameras with the state's intrinsics (the given ones when it carries none)."""
        if state.intr is None:
            return list(self.cameras)
        out = []
        for c, cam in enumerate(self.cameras):
            fx, cx, cy, k1 = (float(v) for v in state.intr[c])
            out.append(PinholeCamera(cam.width, cam.height, fx, fx * self._aspect[c], cx, cy, (k1, *cam.dist[1:])))
        return out

    def _intr_of(self, state: BAState) -> np.ndarray:
        """(C, 9) fx, fy, cx, cy, k1, k2, p1, p2, k3 of the state's cameras, as the kernels take them."""
        if state.intr is None or not self.intrinsics_free:
            return self._intr
        out = self._intr.copy()
        out[:, 0] = state.intr[:, 0]
        out[:, 1] = state.intr[:, 0] * self._aspect
        out[:, 2:5] = state.intr[:, 1:4]
        return out

    # --- within solve(): a state's tangent bases and normal equations are computed once ---------------------
    # (the trial steps from one state share its tangent bases; covariance() linearises where the last iteration
    # did). States there are never modified.
    _memo: dict | None = None

    def _memo_get(self, key: str, *objs):
        hit = self._memo.get(key) if self._memo is not None else None
        if hit is not None and all(a is b for a, b in zip(hit[0], objs, strict=True)):
            return hit[1]
        return None

    def _memo_put(self, key: str, objs: tuple, value):
        if self._memo is not None:
            self._memo[key] = (objs, value)
        return value

    def _tangent_basis(self, state: BAState) -> np.ndarray:
        hit = self._memo_get("tb", state)
        return hit if hit is not None else self._memo_put("tb", (state,), tangent_basis(state.u))

    @staticmethod
    def _arrays(state: BAState):
        return (np.ascontiguousarray(state.T_cam_world, dtype=float), np.ascontiguousarray(state.m, dtype=float),
                np.ascontiguousarray(state.u, dtype=float))

    # --- model ----------------------------------------------------------------------------------
    def residuals(self, state: BAState) -> np.ndarray:
        """Reprojection residuals (n, 2) in pixels, in the adjuster's (camera, frame) order; a point behind its
        camera reads (1e6, 1e6) minus the observation."""
        T, m, u = self._arrays(state)
        return ba_kernels.residuals(T, m, u, self._cam, self._frame, self._sh, self._intr_of(state), self._uv)

    # --- one linearisation ------------------------------------------------------------------------
    def _normal_equations(self, state: BAState, w: np.ndarray):
        """U (C, d, d), V (F, 5, 5), W (pairs, d, 5), gc (C, d), gf (F, 5) at `state` with IRLS weights w."""
        hit = self._memo_get("normal", state, w)
        if hit is not None:
            return hit
        T, m, u = self._arrays(state)
        _, U, V, Wp, gc, gf = ba_kernels.normal_equations(
            T, m, u, self._tangent_basis(state), self._cam, self._frame, self._pair, self._sh, self._intr_of(state),
            self._uv, np.ascontiguousarray(w, dtype=float), len(self.pair_keys), self._active, *self._cols)
        return self._memo_put("normal", (state, w), (U, V, Wp, gc, gf))

    def _reduced_system(self, U, V, Wp, gc, gf):
        """Schur complement on the frames: S = U − Σ_f W_f V_f⁻¹ W_fᵀ over the free cameras, its right-hand side,
        and V⁻¹."""
        hit = self._memo_get("reduced", U, V, Wp, gc, gf)
        if hit is not None:
            return hit
        S, rhs, Vinv = ba_kernels.reduced_system(U, V, Wp, gc, gf, self._pair_slot, self._frame_ptr,
                                                 self._free_pairs, self._free)
        if len(self._held):  # unknowns a free camera holds (its pose, or slots it does not estimate): no column
            S[self._held, self._held] += 1.0
        return self._memo_put("reduced", (U, V, Wp, gc, gf), (S, rhs, Vinv))

    def _frame_steps(self, Vinv, gf, Wp, dc: np.ndarray) -> np.ndarray:
        """Each frame's step for the cameras' step dc, (F, 5)."""
        return ba_kernels.frame_steps(Vinv, gf, Wp, self._pair_slot, self._pair_frame, self._free_pairs,
                                      np.ascontiguousarray(dc, dtype=float))

    # --- the solve --------------------------------------------------------------------------------
    def robust_sigma(self, state: BAState) -> float:
        """Per-coordinate σ from the median of the leverage-standardised squared residuals (the median of a
        χ²(2) is 2 ln 2); outliers barely move a median, and the leverage makes it unbiased even where the
        wand fit absorbs most of the residual (two views)."""
        r2_unit = self.standardized_r2(state, 1.0)
        return max(float(np.sqrt(np.median(r2_unit) / (2.0 * np.log(2.0)))), 1e-6)

    def standardized_r2(self, state: BAState, sigma_px: float) -> np.ndarray:
        """Per point eᵀ (σ² (I − H))⁻¹ e with H = B V⁻¹ Bᵀ the point's leverage in its frame's wand fit;
        ~ χ²(2) for an inlier (camera uncertainty neglected). In the order of the observations given."""
        T, m, u = self._arrays(state)
        r2 = ba_kernels.standardized_r2(T, m, u, self._tangent_basis(state), self._cam, self._frame, self._sh,
                                        self._intr_of(state), self._uv, float(sigma_px))
        out = np.empty(len(r2))
        out[self.order] = r2
        return out

    def solve(self, state: BAState, *, sigma_px: float | None = None, huber_k: float = 2.5,
              max_iterations: int = 60, rel_tol: float = 1e-8, compute_covariance: bool = True,
              progress: Callable[[int, float], None] | None = None) -> BAResult:
        self._memo = {}
        try:
            return self._solve(state, sigma_px, huber_k, max_iterations, rel_tol, compute_covariance, progress)
        finally:
            self._memo = None

    def _solve(self, state, sigma_px, huber_k, max_iterations, rel_tol, compute_covariance, progress) -> BAResult:
        state = state.copy()
        if self.intrinsics_free and state.intr is None:
            state.intr = self.initial_intrinsics()
        e = self.residuals(state)
        sig = sigma_px if sigma_px is not None else self.robust_sigma(state)
        lam = 1e-4
        w = _huber_weights(e, sig, huber_k)
        cost = _huber_cost(e, sig, huber_k)
        history = [cost]
        converged = False
        it = 0
        for it in range(1, max_iterations + 1):
            U, V, Wp, gc, gf = self._normal_equations(state, w)
            # Damping on the reduced camera system only: the frames' 5×5 blocks are well conditioned (each
            # LED has ≥ 2 views), so each trial step re-solves a 6C×6C system, not the Schur complement.
            S, rhs, Vinv = self._reduced_system(U, V, Wp, gc, gf)
            diag = np.diag(S).copy() if S.size else np.zeros(0)
            improved = False
            for _ in range(12):
                Sd = S.copy()
                Sd.flat[::len(S) + 1] += lam * diag + 1e-12  # the diagonal
                try:
                    dc = cho_solve(cho_factor(Sd), rhs) if S.size else np.zeros(0)
                except np.linalg.LinAlgError:
                    lam *= 10.0
                    continue
                df = self._frame_steps(Vinv, gf, Wp, dc)
                trial = self._apply(state, dc, df)
                e_new = self.residuals(trial)
                cost_new = _huber_cost(e_new, sig, huber_k)
                if cost_new < cost:
                    rel = (cost - cost_new) / max(cost, 1e-300)
                    state, e, cost = trial, e_new, cost_new
                    lam = max(lam / 3.0, 1e-9)
                    improved = True
                    break
                lam *= 10.0
            history.append(cost)
            if progress:
                progress(it, cost)
            if not improved:
                converged = True  # no step lowers the cost: at the minimum to machine precision
                break
            if sigma_px is None and it <= 2:
                sig = self.robust_sigma(state)  # re-estimate σ as the model settles
                cost = _huber_cost(e, sig, huber_k)
            w = _huber_weights(e, sig, huber_k)
            if improved and rel < rel_tol:
                converged = True
                break
        result = BAResult(state, e, w, sig, cost, it, converged, history=history)
        if compute_covariance:
            self.covariance(result, sigma_px=sigma_px)
        return result

    def reduced_camera_system(self, state: BAState, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The Gauss-Newton system of the free cameras with the frames eliminated, at `state` with IRLS weights
        (unscaled by σ²): S (6C_free × 6C_free) and the right-hand side r, so the cost is ≈ const − rᵀδ + ½ δᵀSδ
        in the cameras' left perturbations δ (its minimiser δ = S⁻¹r is the Gauss–Newton step)."""
        U, V, Wp, gc, gf = self._normal_equations(state, weights)
        S, rhs, _ = self._reduced_system(U, V, Wp, gc, gf)
        return S, rhs

    def covariance(self, result: BAResult, sigma_px: float | None = None) -> None:
        """Fill result.cam_cov: σ² (reduced camera matrix)⁻¹ at the solution, λ = 0."""
        e, w = result.residuals, result.weights
        U, V, Wp, gc, gf = self._normal_equations(result.state, w)
        S, _, _ = self._reduced_system(U, V, Wp, gc, gf)
        n_res = 2 * len(e)
        n_par = int(self.active.sum()) + 5 * self.F
        if sigma_px is None:
            dof = max(n_res - n_par, 1)
            sigma = float(np.sqrt(np.sum(w[:, None] * e**2) / dof))
        else:
            sigma = sigma_px
        result.sigma_px = sigma
        S_inv = np.linalg.pinv(S, hermitian=True) if S.size else S
        result.S_inv = S_inv
        d = self.d
        cov = np.zeros((self.C, 6, 6))
        intr_cov = np.zeros((self.C, 4, 4))
        # where each slot's columns land in [fx, cx, cy, k1]
        target = [t for k in self.slots for t in {"focal": (0,), "principal_point": (1, 2), "k1": (3,)}[k]]
        for i, c in enumerate(self.free):
            block = sigma**2 * S_inv[d * i:d * i + d, d * i:d * i + d]
            if c not in self.fixed:
                cov[c] = block[:6, :6]
            act = self.active[c, 6:]
            for a, ta in enumerate(target):
                for b, tb in enumerate(target):
                    if act[a] and act[b]:
                        intr_cov[c, ta, tb] = block[6 + a, 6 + b]
        result.cam_cov = cov
        result.intr_cov = intr_cov

    def _apply(self, state: BAState, dc: np.ndarray, df: np.ndarray) -> BAState:
        out = state.copy()
        d = self.d
        for i, c in enumerate(self.free):
            if c not in self.fixed:
                out.T_cam_world[c] = se3.exp(dc[d * i:d * i + 6]) @ state.T_cam_world[c]
            col = d * i + 6
            for k in self.slots:
                if k in self.intrinsics_free.get(c, ()):
                    if k == "focal":
                        out.intr[c, 0] += dc[col]
                    elif k == "principal_point":
                        out.intr[c, 1:3] += dc[col:col + 2]
                    else:
                        out.intr[c, 3] += dc[col]
                col += _SLOT_WIDTH[k]
        out.m, out.u = ba_kernels.frame_update(state.m, state.u, self._tangent_basis(state), df)
        return out


def rms_px(e: np.ndarray) -> float:
    """Per-coordinate RMS of (n, 2) pixel residuals: a camera's reprojection residual wherever camnet reports one
    (calibration.json's `reprojection_rms_px`, `calibrate plot`, a node's status `residual`)."""
    return float(np.sqrt(np.mean(e**2)))


def _huber_weights(e: np.ndarray, sigma: float, k: float) -> np.ndarray:
    return ba_kernels.huber_weights(e, float(sigma), float(k))


def _huber_cost(e: np.ndarray, sigma: float, k: float) -> float:
    return float(ba_kernels.huber_cost(e, float(sigma), float(k)))


def compile_kernels() -> None:
    """Compile every kernel of the adjustment and the single-pose SO(3)/SE(3) kernels (numba; or load them from
    its cache), the adjustment's on a two-camera problem. Without it the first adjustment of a fresh installation
    waits for the compilation (10-40 s on this project's 2-core machines); scripts/setup.sh calls it once after
    installing."""
    from camnet.geometry import lie_kernels

    lie_kernels.compile_kernels()
    cams = [PinholeCamera(640, 480, 500.0, 500.0, 320.0, 240.0, (-0.1, 0.01, 0.0, 0.0, 0.0))] * 2
    T_cam_world = np.stack([np.eye(4), se3.exp(np.array([-1.0, 0.0, 0.0, 0.0, 0.1, 0.0]))])
    m = np.array([[0.0, 0.0, 4.0], [0.3, 0.2, 5.0], [-0.3, 0.1, 4.5], [0.1, -0.2, 5.5], [0.2, 0.3, 4.2]])
    u = np.array([[1.0, 0.2, 0.1], [0.1, 1.0, 0.3], [0.5, 0.5, 0.2], [1.0, -0.4, 0.2], [0.3, 0.9, -0.2]])
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    cam, frame, led = (a.ravel() for a in np.meshgrid(np.arange(2), np.arange(len(m)), np.arange(2), indexing="ij"))
    X_world = m[frame] + np.where(led == 0, 0.25, -0.25)[:, None] * u[frame]
    uv = np.array([cams[c].project(se3.transform_points(T_cam_world[c], X)) for c, X in zip(cam, X_world, strict=True)])
    adj = WandBundleAdjuster(cams, WandObservations(cam, frame, led, uv + 0.3), len(m), 0.5, {0})
    result = adj.solve(BAState(T_cam_world, m, u))
    adj.standardized_r2(result.state, result.sigma_px)

