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
reduced camera system is 6C×6C; the coupling between cameras is assembled as a sparse product. A Huber loss
(IRLS weights) limits outliers' pull. The pose covariance is σ² × the inverse reduced camera matrix at the
solution (undamped), i.e. the marginal covariance with the wand positions eliminated.
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import blas, cho_factor, cho_solve

from camnet.geometry import se3, so3
from camnet.geometry.camera import CameraRows, PinholeCamera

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


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a × b of (n, 3) arrays: np.cross's arithmetic without its axis handling."""
    out = np.empty((len(a), 3))
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def tangent_basis(u: np.ndarray) -> np.ndarray:
    """(F, 3, 2) orthonormal bases of the planes perpendicular to unit vectors u."""
    u = np.asarray(u, dtype=float)
    a = np.where(np.abs(u[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    b1 = _cross(u, a)
    b1 /= np.sqrt(np.add.reduce(b1 * b1, axis=1))[:, None]  # np.linalg.norm(axis=1)
    out = np.empty((len(u), 3, 2))
    out[:, :, 0] = b1
    out[:, :, 1] = _cross(u, b1)
    return out


class _Segments:
    """Sum rows of an array by group id, exactly as np.add.reduceat does over the groups made contiguous by
    `order`: the group's first row plus numpy's pairwise sum of the rest (a running sum below 8 rows; from 8 to
    128, eight running sums over the rows' positions mod 8, added as a tree, then the leftover rows). Many
    groups of up to 129 rows are summed a group length at a time, one gather and add per row position, in place
    of reduceat's per-group inner loops; few or longer groups go to reduceat."""

    def __init__(self, ids: np.ndarray, n: int, order: np.ndarray | None) -> None:
        self.order = order
        sorted_ids = ids if order is None else ids[order]
        self.n = n
        if len(sorted_ids) == 0:
            self.starts = np.zeros(0, dtype=np.int64)
            self.present = np.zeros(0, dtype=np.int64)
            self.plan = None
            return
        change = np.flatnonzero(np.r_[True, sorted_ids[1:] != sorted_ids[:-1]])
        self.starts = change
        self.present = sorted_ids[change]
        lengths = np.diff(np.r_[change, len(sorted_ids)])
        self.plan = None
        if len(change) >= 32 and lengths.max() <= 129:
            pos = np.arange(len(sorted_ids)) if order is None else np.asarray(order)
            self.plan = []
            for m in np.unique(lengths):
                g = np.flatnonzero(lengths == m)
                self.plan.append((self.present[g], [pos[change[g] + j] for j in range(m)]))

    def sum(self, rows: np.ndarray) -> np.ndarray:
        out = np.zeros((self.n, *rows.shape[1:]))
        if self.plan is not None:
            for dest, idx in self.plan:
                head = rows[idx[0]]
                if len(idx) > 1:
                    head += _pairwise_sum(rows, idx[1:])
                out[dest] = head
        elif len(self.starts):
            src = rows if self.order is None else rows[self.order]
            out[self.present] = np.add.reduceat(src, self.starts, axis=0)
        return out


def _pairwise_sum(rows: np.ndarray, idx: list[np.ndarray]) -> np.ndarray:
    """numpy's pairwise sum of rows[idx[0]], rows[idx[1]], ... (at most 128 terms), term by term for a batch of
    groups: the order of its additions, hence its bits."""
    n = len(idx)
    if n < 8:
        res = rows[idx[0]]
        for j in idx[1:]:
            res += rows[j]
        return res
    r = [rows[idx[j]] for j in range(8)]
    n8 = n - n % 8
    for i in range(8, n8, 8):
        for j in range(8):
            r[j] += rows[idx[i + j]]
    res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    for i in range(n8, n):
        res += rows[idx[i]]
    return res


def _syrk_plan(pc: np.ndarray, pf: np.ndarray, F: int, N: int, d: int = 6) -> list:
    """Where each pair's d×5 block of Z goes in the dense (N × 5·frames) operand of each chunk of frames."""
    order = np.argsort(pf, kind="stable")
    chunk_frames = max(1, int(8_000_000 // max(N * 5, 1)))  # ≤ 64 MB per dense operand
    bounds = np.searchsorted(pf[order], np.arange(0, F + chunk_frames, chunk_frames))
    zeros = np.zeros((1, d, 5), dtype=np.int64)
    plan = []
    for a, b in itertools.pairwise(bounds):
        if a == b:
            continue
        sel = order[a:b]
        f0 = pf[sel].min()
        r = pc[sel][:, None, None] * d + np.arange(d)[None, :, None] + zeros
        c = (pf[sel] - f0)[:, None, None] * 5 + np.arange(5)[None, None, :] + zeros
        plan.append((sel, r, c, 5 * (pf[sel].max() - f0 + 1)))
    return plan


def _block_sum(index: np.ndarray, blocks: np.ndarray, n: int) -> np.ndarray:
    """Sum blocks (k, r, c) into (n, r, c) by index, via one bincount."""
    k, r, c = blocks.shape
    flat = (index[:, None] * (r * c) + np.arange(r * c)[None, :]).ravel()
    return np.bincount(flat, weights=blocks.reshape(k, r * c).ravel(), minlength=n * r * c).reshape(n, r, c)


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
        for c in range(self.C):
            self.active[c, :6] = c not in self.fixed
            col = 6
            for k in self.slots:
                self.active[c, col:col + _SLOT_WIDTH[k]] = k in self.intrinsics_free.get(c, ())
                col += _SLOT_WIDTH[k]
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
        # segment-sum plans: observations are sorted by camera then frame, so camera and pair groups are
        # contiguous runs; frame groups need one gather
        self._by_cam = _Segments(self.obs.cam, self.C, None)
        self._by_pair = _Segments(self.pair_of_obs, len(self.pair_keys), None)
        self._by_frame = _Segments(self.obs.frame, self.F, np.argsort(self.obs.frame, kind="stable"))
        self._rows = CameraRows(cameras, self.obs.cam)  # every observation projected in one pass
        self._aspect = np.array([c.fy / c.fx for c in cameras])
        self._sh = self.sign * self.half_L
        self._free_keep = self.pair_free >= 0
        self._free_pc, self._free_pf = self.pair_free[self._free_keep], self.pair_frame[self._free_keep]
        nf = len(self.free)
        N = self.d * nf
        self._syrk_cache = {N: _syrk_plan(self._free_pc, self._free_pf, self.F, N, self.d)} if nf <= 150 else {}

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

    def _rows_of(self, state: BAState) -> CameraRows:
        if state.intr is None or not self.intrinsics_free:
            return self._rows
        return CameraRows(self.cameras_of(state), self.obs.cam)

    # --- within solve(): a state's projection, tangent bases and normal equations are computed once ----------
    # (robust_sigma and the next linearisation project the same state; the trial steps from one state share its
    # tangent bases; covariance() linearises where the last iteration did). States there are never modified.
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

    # --- model ----------------------------------------------------------------------------------
    def _project(self, state: BAState, with_jac: bool):
        hit = self._memo_get(f"project{int(with_jac)}", state)
        if hit is not None:
            return hit
        return self._memo_put(f"project{int(with_jac)}", (state,), self._project_now(state, with_jac))

    def _project_now(self, state: BAState, with_jac: bool):
        o = self.obs
        X_w = state.m[o.frame] + self._sh[:, None] * state.u[o.frame]
        R = state.T_cam_world[o.cam, :3, :3]
        t = state.T_cam_world[o.cam, :3, 3]
        X_c = np.einsum("nij,nj->ni", R, X_w) + t
        Xc = X_c
        bad = Xc[:, 2] < 1e-6
        any_bad = bool(bad.any())
        if any_bad:  # behind the camera: project a harmless point, then flag a huge residual
            Xc = Xc.copy()
            Xc[bad] = (0.0, 0.0, 1.0)
        rows = self._rows_of(state)
        if with_jac:
            uv, Jp = rows.project_with_jacobian(Xc)
        else:
            uv, Jp = rows.project(Xc), None
        if any_bad:
            uv[bad] = 1e6
        return uv, X_c, R, Jp

    def residuals(self, state: BAState) -> np.ndarray:
        uv, *_ = self._project(state, False)
        return uv - self.obs.uv

    # --- one linearisation ------------------------------------------------------------------------
    def _normal_equations(self, state: BAState, w: np.ndarray):
        hit = self._memo_get("normal", state, w)
        if hit is not None:
            return hit
        return self._memo_put("normal", (state, w), self._normal_equations_now(state, w))

    def _normal_equations_now(self, state: BAState, w: np.ndarray):
        uv, X_c, R, Jp = self._project(state, True)
        e = uv - self.obs.uv
        n = len(e)
        # camera block: d X_c / d[ρ, φ] = [I, -X_c^]
        dXc_dcam = np.concatenate([np.broadcast_to(np.eye(3), (n, 3, 3)), -so3.hat(X_c)], axis=2)
        A = Jp @ dXc_dcam  # (n, 2, 6)
        if self.d > 6:
            A = np.concatenate([A, self._intrinsic_jacobian(state, uv, X_c)], axis=2)
            A = A * self.active[self.obs.cam][:, None, :]  # held unknowns get no column
        Bu = self._tangent_basis(state)[self.obs.frame]  # (n, 3, 2)
        dXw = np.concatenate([np.broadcast_to(np.eye(3), (n, 3, 3)), self._sh[:, None, None] * Bu], axis=2)  # (n, 3, 5)
        B = Jp @ (R @ dXw)  # (n, 2, 5)
        wA = A * w[:, None, None]
        wB = B * w[:, None, None]
        U = self._by_cam.sum(np.swapaxes(wA, 1, 2) @ A)
        V = self._by_frame.sum(np.swapaxes(wB, 1, 2) @ B)
        Wp = self._by_pair.sum(np.swapaxes(wA, 1, 2) @ B)
        gc = -self._by_cam.sum(np.einsum("nki,nk->ni", wA, e))
        gf = -self._by_frame.sum(np.einsum("nki,nk->ni", wB, e))
        return U, V, Wp, gc, gf

    def _intrinsic_jacobian(self, state: BAState, uv: np.ndarray, X_c: np.ndarray) -> np.ndarray:
        """d(u, v)/d(the intrinsic slots) per observation, (n, 2, d − 6)."""
        rows = self._rows_of(state)
        n = len(uv)
        J = np.zeros((n, 2, self.d - 6))
        col = 0
        for k in self.slots:
            if k == "focal":  # u = fx x_d + cx, v = a fx y_d + cy
                J[:, 0, col] = (uv[:, 0] - rows.cx) / rows.fx
                J[:, 1, col] = (uv[:, 1] - rows.cy) / rows.fx
            elif k == "principal_point":
                J[:, 0, col] = 1.0
                J[:, 1, col + 1] = 1.0
            else:  # k1: x_d gains x r², y_d gains y r²
                z = np.where(X_c[:, 2] > 1e-6, X_c[:, 2], 1.0)
                x, y = X_c[:, 0] / z, X_c[:, 1] / z
                r2 = x * x + y * y
                J[:, 0, col] = rows.fx * x * r2
                J[:, 1, col] = rows.fy * y * r2
            col += _SLOT_WIDTH[k]
        J[X_c[:, 2] < 1e-6] = 0.0  # behind the camera: flagged by its residual, no pull on the intrinsics
        return J

    def _reduced_system(self, U, V, Wp, gc, gf):
        """Schur complement on the frames: S = U − Σ_f W_f V_f⁻¹ W_fᵀ over the free cameras, and its
        right-hand side (a dense GEMM for up to 150 cameras, frames batched by camera count beyond)."""
        hit = self._memo_get("reduced", U, V, Wp, gc, gf)
        if hit is not None:
            return hit
        return self._memo_put("reduced", (U, V, Wp, gc, gf), self._reduced_system_now(U, V, Wp, gc, gf))

    def _reduced_system_now(self, U, V, Wp, gc, gf):
        nf = len(self.free)
        d = self.d
        V = V.copy()
        V[:, np.arange(5), np.arange(5)] += 1e-12
        Vinv = np.linalg.inv(V)
        pc, pf, Wk = self._free_pairs(Wp)
        Y = np.einsum("pij,pjk->pik", Wk, Vinv[pf])  # (P, d, 5)
        N = d * nf
        S = -(self._schur_syrk(V, Wk, pc, pf, N) if nf <= 150 else self._schur_grouped(Y, Wk, pc, N))
        for i, cam in enumerate(self.free):
            S[d * i:d * i + d, d * i:d * i + d] += U[cam]
        held = np.flatnonzero(~self.active[self.free].ravel())
        if len(held):  # unknowns a free camera holds (its pose, or slots it does not estimate): zero rows and columns
            S[held, held] += 1.0
        corr = np.einsum("pik,pk->pi", Y, gf[pf])
        rhs = gc[self.free].ravel() - _block_sum(pc, corr[:, :, None], nf)[:, :, 0].ravel()
        return S, rhs, (pc, pf, Wk), Vinv

    def _schur_syrk(self, V, Wk, pc, pf, N):
        """Σ_f W_f V_f⁻¹ W_fᵀ = Z Zᵀ with Z_f = W_f L_f⁻ᵀ (V_f = L_f L_fᵀ): one dense symmetric rank-k update
        (BLAS syrk, half a GEMM) per chunk of frames — fast while the camera count is modest."""
        try:
            Linv = np.linalg.inv(np.linalg.cholesky(V))
        except np.linalg.LinAlgError:  # a frame block not positive definite: take the general path
            Vinv = np.linalg.inv(V)
            return self._schur_grouped(np.einsum("pij,pjk->pik", Wk, Vinv[pf]), Wk, pc, N)
        Z = np.einsum("pij,pkj->pik", Wk, Linv[pf])  # (P, d, 5)
        plan = self._syrk_cache.get(N) if (pc is self._free_pc and pf is self._free_pf) else None
        if plan is None:  # where each block goes depends on the structure alone: made once per problem
            plan = _syrk_plan(pc, pf, self.F, N, self.d)
        out = np.zeros((N, N), order="F")
        for sel, r, c, width in plan:
            Zd = np.zeros((N, width), order="F")
            Zd[r, c] = Z[sel]
            out = blas.dsyrk(1.0, Zd, beta=1.0, c=out, overwrite_c=True)  # upper triangle
        upper = np.triu(out)
        return upper + np.triu(out, 1).T

    def _schur_grouped(self, Y, Wk, pc, N):
        """Σ_f Y_f W_fᵀ with frames batched by their camera count: cost Σ_f k_f², for many cameras."""
        d = self.d
        nf = N // d
        acc = np.zeros(nf * nf * d * d)
        for idx in self._frame_groups:
            blocks = np.einsum("gaij,gbkj->gabik", Y[idx], Wk[idx])  # (G, k, k, d, d)
            key = pc[idx][:, :, None] * nf + pc[idx][:, None, :]
            flat = (key[..., None] * (d * d) + np.arange(d * d)).ravel()
            acc += np.bincount(flat, weights=blocks.ravel(), minlength=nf * nf * d * d)
        return acc.reshape(nf, nf, d, d).transpose(0, 2, 1, 3).reshape(N, N)

    def _free_pairs(self, Wp):
        return self._free_pc, self._free_pf, Wp[self._free_keep]

    def _Wt_times(self, Wparts, dc: np.ndarray) -> np.ndarray:
        """Σ_{c∈f} W_cfᵀ δc_c per frame, (F, 5)."""
        pc, pf, Wk = Wparts
        if len(pc) == 0:
            return np.zeros((self.F, 5))
        contrib = np.einsum("pij,pi->pj", Wk, dc.reshape(-1, self.d)[pc])
        return _block_sum(pf, contrib[:, :, None], self.F)[:, :, 0]

    @property
    def _frame_groups(self) -> list[np.ndarray]:
        """Free-pair indices grouped by frame, frames batched by their number of free cameras."""
        if getattr(self, "_groups_cache", None) is None:
            keep = self.pair_free >= 0
            pf = self.pair_frame[keep]
            order = np.argsort(pf, kind="stable")
            counts = np.bincount(pf, minlength=self.F)
            starts = np.concatenate([[0], np.cumsum(counts)])
            groups = []
            for k in np.unique(counts[counts > 0]):
                frames = np.flatnonzero(counts == k)
                idx = order[starts[frames][:, None] + np.arange(k)[None, :]]  # (G, k)
                step = max(1, int(2_000_000 // (k * k * self.d * self.d)))  # bound the (G, k, k, d, d) temporary
                groups.extend(idx[i:i + step] for i in range(0, len(idx), step))
            self._groups_cache = groups
        return self._groups_cache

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
        Bu = self._tangent_basis(state)[self.obs.frame]
        dXw = np.concatenate([np.broadcast_to(np.eye(3), (n, 3, 3)), self._sh[:, None, None] * Bu], axis=2)
        B = Jp @ (R @ dXw)
        V = self._by_frame.sum(np.swapaxes(B, 1, 2) @ B)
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
            S, rhs, W, Vinv = self._reduced_system(U, V, Wp, gc, gf)
            diag = np.diag(S).copy() if S.size else np.zeros(0)
            improved = False
            for _ in range(12):
                Sd = S.copy()
                Sd[np.diag_indices_from(Sd)] += lam * diag + 1e-12
                try:
                    dc = cho_solve(cho_factor(Sd), rhs) if S.size else np.zeros(0)
                except np.linalg.LinAlgError:
                    lam *= 10.0
                    continue
                df = np.einsum("fij,fj->fi", Vinv, gf - self._Wt_times(W, dc))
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
        S, rhs, _, _ = self._reduced_system(U, V, Wp, gc, gf)
        return S, rhs

    def covariance(self, result: BAResult, sigma_px: float | None = None) -> None:
        """Fill result.cam_cov: σ² (reduced camera matrix)⁻¹ at the solution, λ = 0."""
        e, w = result.residuals, result.weights
        U, V, Wp, gc, gf = self._normal_equations(result.state, w)
        S, _, _, _ = self._reduced_system(U, V, Wp, gc, gf)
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
        out.m = state.m + df[:, :3]
        Bu = self._tangent_basis(state)
        u = state.u + np.einsum("fij,fj->fi", Bu, df[:, 3:])
        out.u = u / np.linalg.norm(u, axis=1, keepdims=True)
        return out


def _huber_weights(e: np.ndarray, sigma: float, k: float) -> np.ndarray:
    r = np.linalg.norm(e, axis=1) / sigma
    return np.where(r <= k, 1.0, k / np.maximum(r, 1e-300))


def _huber_cost(e: np.ndarray, sigma: float, k: float) -> float:
    r = np.linalg.norm(e, axis=1) / sigma
    return float(np.sum(np.where(r <= k, 0.5 * r**2, k * r - 0.5 * k * k)))
