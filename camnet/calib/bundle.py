"""Sparse bundle adjustment for LED-wand data, with the wand length enforced exactly.

Unknowns:
* each free camera's pose T_cam_world (6 dof, left perturbation: T ← exp(ξ^) T, ξ = [ρ, φ]);
* each frame's wand: midpoint m (3) and unit direction u (2 dof on the sphere), so that
  LED1 = m + (L/2) u and LED2 = m − (L/2) u are exactly L apart.

Residuals are distorted-pixel reprojection errors (the noise lives there). Levenberg-Marquardt on the normal
equations with the frames eliminated by the Schur complement (frame blocks are 5×5 and independent), so the
reduced camera system is 6C×6C; the coupling between cameras is assembled as a sparse product. A Huber loss
(IRLS weights) limits outliers' pull. The pose covariance is σ² × the inverse reduced camera matrix at the
solution (undamped), i.e. the marginal covariance with the wand positions eliminated.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.linalg import cho_factor, cho_solve

from camnet.geometry import se3, so3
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


@dataclass
class BAState:
    T_cam_world: np.ndarray  # (C, 4, 4)
    m: np.ndarray  # (F, 3) wand midpoints, world
    u: np.ndarray  # (F, 3) unit directions LED2 -> LED1, world

    def copy(self) -> BAState:
        return BAState(self.T_cam_world.copy(), self.m.copy(), self.u.copy())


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
    S_inv: np.ndarray | None = None  # full inverse reduced camera matrix (free cameras), unscaled
    history: list[float] = field(default_factory=list)


def tangent_basis(u: np.ndarray) -> np.ndarray:
    """(F, 3, 2) orthonormal bases of the planes perpendicular to unit vectors u."""
    a = np.where(np.abs(u[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    b1 = np.cross(u, a)
    b1 /= np.linalg.norm(b1, axis=1, keepdims=True)
    b2 = np.cross(u, b1)
    return np.stack([b1, b2], axis=2)


def _block_sum(index: np.ndarray, blocks: np.ndarray, n: int) -> np.ndarray:
    """Sum blocks (k, r, c) into (n, r, c) by index, via one bincount."""
    k, r, c = blocks.shape
    flat = (index[:, None] * (r * c) + np.arange(r * c)[None, :]).ravel()
    return np.bincount(flat, weights=blocks.reshape(k, r * c).ravel(), minlength=n * r * c).reshape(n, r, c)


class WandBundleAdjuster:
    """Holds the fixed structure of a problem (who sees what) so iterations only redo the numbers."""

    def __init__(self, cameras: list[PinholeCamera], obs: WandObservations, n_frames: int,
                 wand_length_m: float, fixed: set[int] | frozenset[int]) -> None:
        order = np.lexsort((obs.frame, obs.cam))
        self.obs = obs.subset(order)
        self.order = order  # self.obs = obs[order]
        self.cameras = cameras
        self.C = len(cameras)
        self.F = n_frames
        self.half_L = 0.5 * wand_length_m
        self.fixed = frozenset(fixed)
        self.free = [c for c in range(self.C) if c not in self.fixed]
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

    # --- model ----------------------------------------------------------------------------------
    def _project(self, state: BAState, with_jac: bool):
        o = self.obs
        X_w = state.m[o.frame] + (self.sign * self.half_L)[:, None] * state.u[o.frame]
        R = state.T_cam_world[o.cam, :3, :3]
        t = state.T_cam_world[o.cam, :3, 3]
        X_c = np.einsum("nij,nj->ni", R, X_w) + t
        n = len(o)
        uv = np.empty((n, 2))
        Jp = np.empty((n, 2, 3)) if with_jac else None
        for c, sl in enumerate(self.cam_slices):
            if sl.start == sl.stop:
                continue
            Xc = X_c[sl]
            bad = Xc[:, 2] < 1e-6
            if bad.any():  # behind the camera: project a harmless point, then flag a huge residual
                Xc = Xc.copy()
                Xc[bad] = (0.0, 0.0, 1.0)
            if with_jac:
                uv[sl], Jp[sl] = self.cameras[c].project_with_jacobian(Xc)
            else:
                uv[sl] = self.cameras[c].project(Xc)
            if bad.any():
                uv[sl.start + np.flatnonzero(bad)] = 1e6
        return uv, X_c, R, Jp

    def residuals(self, state: BAState) -> np.ndarray:
        uv, *_ = self._project(state, False)
        return uv - self.obs.uv

    # --- one linearisation ------------------------------------------------------------------------
    def _normal_equations(self, state: BAState, w: np.ndarray):
        uv, X_c, R, Jp = self._project(state, True)
        e = uv - self.obs.uv
        n = len(e)
        # camera block: d X_c / d[ρ, φ] = [I, -X_c^]
        dXc_dcam = np.concatenate([np.broadcast_to(np.eye(3), (n, 3, 3)), -so3.hat(X_c)], axis=2)
        A = Jp @ dXc_dcam  # (n, 2, 6)
        Bu = tangent_basis(state.u)[self.obs.frame]  # (n, 3, 2)
        dXw = np.concatenate([np.broadcast_to(np.eye(3), (n, 3, 3)),
                              (self.sign * self.half_L)[:, None, None] * Bu], axis=2)  # (n, 3, 5)
        B = Jp @ (R @ dXw)  # (n, 2, 5)
        wA = A * w[:, None, None]
        wB = B * w[:, None, None]
        U = _block_sum(self.obs.cam, np.swapaxes(wA, 1, 2) @ A, self.C)
        V = _block_sum(self.obs.frame, np.swapaxes(wB, 1, 2) @ B, self.F)
        Wp = _block_sum(self.pair_of_obs, np.swapaxes(wA, 1, 2) @ B, len(self.pair_keys))
        gc = -_block_sum(self.obs.cam, np.einsum("nki,nk->ni", wA, e)[:, :, None], self.C)[:, :, 0]
        gf = -_block_sum(self.obs.frame, np.einsum("nki,nk->ni", wB, e)[:, :, None], self.F)[:, :, 0]
        return U, V, Wp, gc, gf

    def _reduced_system(self, U, V, Wp, gc, gf, lam: float):
        nf = len(self.free)
        Vd = V.copy()
        idx = np.arange(5)
        Vd[:, idx, idx] += lam * V[:, idx, idx] + 1e-12
        Vinv = np.linalg.inv(Vd)
        keep = self.pair_free >= 0
        pc = self.pair_free[keep]
        pf = self.pair_frame[keep]
        Wk = Wp[keep]
        rows = (pc[:, None, None] * 6 + np.arange(6)[None, :, None]) * np.ones((1, 1, 5), dtype=np.int64)
        cols = (pf[:, None, None] * 5 + np.arange(5)[None, None, :]) * np.ones((1, 6, 1), dtype=np.int64)
        W = sp.csr_matrix((Wk.ravel(), (rows.ravel(), cols.ravel())), shape=(6 * nf, 5 * self.F))
        Vinv_sp = _block_diag_csr(Vinv)
        Y = W @ Vinv_sp
        S = -(Y @ W.T).toarray()
        Uf = U[self.free]
        for i in range(nf):
            blk = Uf[i].copy()
            blk[np.arange(6), np.arange(6)] *= 1.0 + lam
            S[6 * i:6 * i + 6, 6 * i:6 * i + 6] += blk
        rhs = gc[self.free].ravel() - Y @ gf.ravel()
        return S, rhs, W, Vinv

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
        uv, _, R, Jp = self._project(state, True)
        e = uv - self.obs.uv
        n = len(e)
        Bu = tangent_basis(state.u)[self.obs.frame]
        dXw = np.concatenate([np.broadcast_to(np.eye(3), (n, 3, 3)),
                              (self.sign * self.half_L)[:, None, None] * Bu], axis=2)
        B = Jp @ (R @ dXw)
        V = _block_sum(self.obs.frame, np.swapaxes(B, 1, 2) @ B, self.F)
        V[:, np.arange(5), np.arange(5)] += 1e-12
        Vinv = np.linalg.inv(V)[self.obs.frame]
        H = B @ Vinv @ np.swapaxes(B, 1, 2)
        M = np.eye(2) - H
        # leverage near 1 (a point that alone fixes its frame) carries no test power: cap it
        M = M + np.eye(2) * 1e-3
        r2 = np.einsum("ni,nij,nj->n", e, np.linalg.inv(M), e) / sigma_px**2
        out = np.empty(n)
        out[self.order] = r2
        return out

    def solve(self, state: BAState, *, sigma_px: float | None = None, huber_k: float = 2.5,
              max_iterations: int = 60, rel_tol: float = 1e-8, compute_covariance: bool = True,
              progress: Callable[[int, float], None] | None = None) -> BAResult:
        state = state.copy()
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
            improved = False
            for _ in range(12):
                S, rhs, W, Vinv = self._reduced_system(U, V, Wp, gc, gf, lam)
                try:
                    dc = cho_solve(cho_factor(S), rhs) if S.size else np.zeros(0)
                except np.linalg.LinAlgError:
                    lam *= 10.0
                    continue
                df = np.einsum("fij,fj->fi", Vinv, gf - (W.T @ dc).reshape(self.F, 5))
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
            if sigma_px is None and it <= 3:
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

    def covariance(self, result: BAResult, sigma_px: float | None = None) -> None:
        """Fill result.cam_cov: σ² (reduced camera matrix)⁻¹ at the solution, λ = 0."""
        e, w = result.residuals, result.weights
        U, V, Wp, gc, gf = self._normal_equations(result.state, w)
        S, _, _, _ = self._reduced_system(U, V, Wp, gc, gf, 0.0)
        n_res = 2 * len(e)
        n_par = 6 * len(self.free) + 5 * self.F
        if sigma_px is None:
            dof = max(n_res - n_par, 1)
            sigma = float(np.sqrt(np.sum(w[:, None] * e**2) / dof))
        else:
            sigma = sigma_px
        result.sigma_px = sigma
        S_inv = np.linalg.pinv(S, hermitian=True) if S.size else S
        result.S_inv = S_inv
        cov = np.zeros((self.C, 6, 6))
        for i, c in enumerate(self.free):
            cov[c] = sigma**2 * S_inv[6 * i:6 * i + 6, 6 * i:6 * i + 6]
        result.cam_cov = cov

    def _apply(self, state: BAState, dc: np.ndarray, df: np.ndarray) -> BAState:
        out = state.copy()
        for i, c in enumerate(self.free):
            out.T_cam_world[c] = se3.exp(dc[6 * i:6 * i + 6]) @ state.T_cam_world[c]
        out.m = state.m + df[:, :3]
        Bu = tangent_basis(state.u)
        u = state.u + np.einsum("fij,fj->fi", Bu, df[:, 3:])
        out.u = u / np.linalg.norm(u, axis=1, keepdims=True)
        return out


def _block_diag_csr(blocks: np.ndarray) -> sp.csr_matrix:
    F, k, _ = blocks.shape
    base = (np.arange(F) * k)[:, None, None]
    rows = base + np.arange(k)[None, :, None] + np.zeros((1, 1, k), dtype=np.int64)
    cols = base + np.arange(k)[None, None, :] + np.zeros((1, k, 1), dtype=np.int64)
    return sp.csr_matrix((blocks.ravel(), (rows.ravel(), cols.ravel())), shape=(F * k, F * k))


def _huber_weights(e: np.ndarray, sigma: float, k: float) -> np.ndarray:
    r = np.linalg.norm(e, axis=1) / sigma
    return np.where(r <= k, 1.0, k / np.maximum(r, 1e-300))


def _huber_cost(e: np.ndarray, sigma: float, k: float) -> float:
    r = np.linalg.norm(e, axis=1) / sigma
    return float(np.sum(np.where(r <= k, 0.5 * r**2, k * r - 0.5 * k * k)))
