"""Local bundle adjustment of one node's pose (the paper's optional "Refine P^i by Bundle Adjustment", Alg. 1).

A node holds a bounded, well-spread set of *multi-view* frames: its own wand measurement and every radio
neighbour's measurement of the same capture (`LocalFrames`). Given the neighbours' current global poses, it
adjusts its own pose and each frame's wand (midpoint + direction, the wand length exact) to minimise the
reprojection error in all the cameras, the neighbours held fixed. As neighbours do the same and re-broadcast,
this is a block-coordinate (Gauss–Seidel) descent on the network's full bundle adjustment: the central solve's
optimum is a fixed point, because a node's block holds every term its pose appears in (for frames all of whose
cameras are its radio neighbours). Unlike the pose graph of pairwise edges, a frame seen by several cameras is
triangulated once from all of them, which is where the central solve's accuracy comes from.

Covariance of the result (left perturbation in world axes): the conditional part σ²S⁻¹ (S = the own pose's
Schur complement, structure eliminated) plus the neighbours' uncertainty. A common shift of all neighbours moves
the own pose with it (the sensitivities G_k = ∂ξ_own/∂ξ_k sum to the identity), so their covariances carry over
unchanged, and they are combined by covariance intersection, consistent for any correlation between them (they
share paths to the reference). Summing them instead would, on a graph with loops, count a node's own earlier
uncertainty again at every round and grow without bound.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import sparse

from camnet.calib.bundle import tangent_basis
from camnet.errors import CalibrationError
from camnet.geometry import resection, se3, so3
from camnet.geometry.camera import CameraRows, PinholeCamera
from camnet.node import fusion
from camnet.node.correspondences import Cells, wand_px

_GRID = 4


class LocalFrames:
    """At most `capacity` multi-view frames: own uv (2, 2) and {neighbour: uv (2, 2)}. When full, a new frame
    replaces a random frame of the most crowded cell (own-image wand midpoint 4×4 × 2 apparent-length bins), so
    the set covers the image and the depth range, not the last seconds of waving."""

    def __init__(self, capacity: int, size: tuple[int, int]):
        self.capacity = capacity
        self.size = size
        self.t_ms: list[int] = []
        self.own: list[np.ndarray] = []
        self.nbr: list[dict[int, np.ndarray]] = []
        self.cells = Cells()
        self.total_seen = 0

    def __len__(self) -> int:
        return len(self.t_ms)

    def n_measurements(self) -> int:
        return len(self.own) + sum(len(d) for d in self.nbr)

    def _cell(self, uv: np.ndarray) -> int:
        m = uv.mean(axis=0)
        gx = int(np.clip(m[0] / self.size[0] * _GRID, 0, _GRID - 1))
        gy = int(np.clip(m[1] / self.size[1] * _GRID, 0, _GRID - 1))
        depth_bin = int(wand_px(uv) > 0.08 * max(self.size))
        return (gx * _GRID + gy) * 2 + depth_bin

    def add(self, t_ms: int, uv_own: np.ndarray, uv_nbr: dict[int, np.ndarray], rng: np.random.Generator,
            keep: Callable[[list[tuple[int, int]]], list[bool]] | None = None) -> None:
        """Add a frame; when full, `keep` marks frames to give up last within their cell (the frames the node
        owns in the factor solve, counted by no one else): for a list of frames (t_ms, n_views), whether each is
        such a frame."""
        uv_own = np.asarray(uv_own, dtype=float).reshape(2, 2)
        uv_nbr = {int(k): np.asarray(v, dtype=float).reshape(2, 2) for k, v in uv_nbr.items()}
        c = self._cell(uv_own)
        self.total_seen += 1
        if len(self) < self.capacity:
            self.t_ms.append(t_ms)
            self.own.append(uv_own)
            self.nbr.append(uv_nbr)
            self.cells.append(c)
            return
        spare = None if keep is None else (lambda slots: keep([(self.t_ms[j], 1 + len(self.nbr[j])) for j in slots]))
        j = self.cells.victim(c, rng, spare)
        self.t_ms[j], self.own[j], self.nbr[j] = t_ms, uv_own, uv_nbr
        self.cells.replace(j, c)

    def frames_with(self, peers: set[int]) -> tuple[list[np.ndarray], list[dict[int, np.ndarray]]]:
        """The frames that at least one of `peers` saw, restricted to those peers."""
        own, nbr = [], []
        for u, d in zip(self.own, self.nbr, strict=True):
            dd = {k: v for k, v in d.items() if k in peers}
            if dd:
                own.append(u)
                nbr.append(dd)
        return own, nbr

    def to_json(self) -> dict:
        return {
            "capacity": self.capacity,
            "size": list(self.size),
            "t_ms": list(self.t_ms),
            "own": [u.ravel().tolist() for u in self.own],
            "nbr": [{str(k): v.ravel().tolist() for k, v in d.items()} for d in self.nbr],
            "cells": list(self.cells.of_slot),
            "total_seen": self.total_seen,
        }

    @classmethod
    def from_json(cls, d: dict) -> LocalFrames:
        s = cls(int(d["capacity"]), (int(d["size"][0]), int(d["size"][1])))
        s.t_ms = [int(t) for t in d["t_ms"]]
        s.own = [np.asarray(u, dtype=float).reshape(2, 2) for u in d["own"]]
        s.nbr = [{int(k): np.asarray(v, dtype=float).reshape(2, 2) for k, v in f.items()} for f in d["nbr"]]
        s.cells = Cells([int(c) for c in d["cells"]])
        s.total_seen = int(d["total_seen"])
        return s


@dataclass
class LocalBAResult:
    T_world_cam: np.ndarray
    cov: np.ndarray  # conditional + propagated neighbours' uncertainty (left perturbation, world axes)
    cov_conditional: np.ndarray  # σ²S⁻¹: what the frames resolve with the neighbours fixed
    sigma_px: float
    rms_px: float
    n_frames: int
    n_rows: int
    n_outlier_rows: int
    sensitivity: dict[int, np.ndarray]  # G_k = ∂ξ_own/∂ξ_k


class LocalBAFailure(CalibrationError):  # noqa: N818
    """The frames do not give the adjustment asked for (too few, degenerate, no consistent pose)."""


class _Problem:
    """Rows = (frame, camera) observations; camera 0 is the node's own (the only free pose)."""

    def __init__(self, cams: list[PinholeCamera], frame_of_row: np.ndarray, cam_of_row: np.ndarray,
                 uv: np.ndarray, n_frames: int, L: float):
        self.cams = cams
        self.f = frame_of_row
        self.c = cam_of_row
        self.uv = uv  # (R, 2, 2)
        self.F = n_frames
        self.h = 0.5 * L
        self.groups = [(ci, np.flatnonzero(cam_of_row == ci)) for ci in range(len(cams))]
        self.groups = [(ci, rows) for ci, rows in self.groups if len(rows)]
        own = np.flatnonzero(cam_of_row == 0)
        if len(own) != n_frames or not np.array_equal(frame_of_row[own], np.arange(n_frames)):
            raise ValueError("exactly one own row per frame, in frame order")
        self.own_rows = own
        R = len(frame_of_row)
        self._agg = sparse.csr_matrix((np.ones(R), (frame_of_row, np.arange(R))), shape=(n_frames, R))
        self._rows2 = CameraRows(cams, np.repeat(cam_of_row, 2))  # a row per LED: the intrinsics per point

    def sum_rows(self, x: np.ndarray) -> np.ndarray:
        """Per-frame sums of row quantities x (R, ...) -> (F, ...)."""
        return np.asarray(self._agg @ x.reshape(len(x), -1)).reshape((self.F, *x.shape[1:]))

    def evaluate(self, T_world: list[np.ndarray], m: np.ndarray, u: np.ndarray, jac: bool):
        R = len(self.f)
        r = np.empty((R, 4))
        A = np.zeros((R, 4, 6)) if jac else None
        B = np.zeros((R, 4, 5)) if jac else None
        Bu = tangent_basis(u)
        h = np.array([self.h, -self.h])  # LED1 = m + (L/2) u, LED2 = m − (L/2) u
        X = m[self.f][:, None, :] + h[None, :, None] * u[self.f][:, None, :]  # (R, 2, 3)
        # camera frame: one GEMM per camera (a row's product does not depend on the other rows)
        pc = np.empty((R, 2, 3))
        T_cw = [se3.inverse(T) for T in T_world]
        for ci, rows in self.groups:
            pc[rows] = X[rows] @ T_cw[ci][:3, :3].T + T_cw[ci][:3, 3]
        front = (pc[:, :, 2] > 1e-6).all(axis=1)
        pc[:, :, 2] = np.maximum(pc[:, :, 2], 1e-6)
        p, J = self._rows2.project_with_jacobian(pc.reshape(-1, 3))
        r[:] = (p.reshape(R, 2, 2) - self.uv).reshape(R, 4)
        if jac:
            J = J.reshape(R, 4, 3)
            JR = np.empty((R, 4, 3))
            for ci, rows in self.groups:
                JR[rows] = J[rows] @ T_cw[ci][:3, :3]
            eye = np.broadcast_to(np.eye(3), (R, 3, 3))
            Buf = Bu[self.f]
            for led, sgn in ((0, 1.0), (1, -1.0)):
                JRl = JR[:, 2 * led:2 * led + 2]
                dX_ds = np.concatenate([eye, sgn * self.h * Buf], axis=2)
                B[:, 2 * led:2 * led + 2] = JRl @ dX_ds
                # exp(ξ) T_world: a point X in world moves as exp(−ξ) X ≈ X − ρ + X^ φ in the camera's eyes
                dX_dxi = np.concatenate([-eye, so3.hat(X[:, led])], axis=2)
                A[:, 2 * led:2 * led + 2] = JRl @ dX_dxi
        return r, A, B, Bu, front


_OWN = -1  # the own camera's key in a neighbourhood's frames (neighbours are keyed by node ID ≥ 0)


def frame_observations(frames: list[dict[int, np.ndarray]], index: dict[int, int]):
    """The bundle adjuster's rows (WandObservations) for multi-view frames ({camera: uv (2, 2)} each), cameras
    numbered by `index`, frames by their order."""
    from camnet.calib.bundle import WandObservations

    keys = [k for views in frames for k in views]
    if not keys:
        return WandObservations(np.asarray([]), np.asarray([]), np.asarray([]), np.asarray([], dtype=float))
    # rows in frame, view, LED order: two rows per view
    cam = np.repeat(np.asarray([index[k] for k in keys]), 2)
    frame = np.repeat(np.arange(len(frames)), 2 * np.asarray([len(views) for views in frames]))
    led = np.tile(np.arange(2), len(keys))
    uv = np.asarray([uv for views in frames for uv in views.values()], dtype=float).reshape(-1, 2)
    return WandObservations(cam, frame, led, uv)


def wand_start(obs, cams: list[PinholeCamera], T_cw: np.ndarray, n_frames: int):
    """The bundle adjuster's starting wands: each LED triangulated (ray midpoints) from all its sightings at the
    poses T_cw (T_cam_world by camera index of `obs`, a WandObservations), as (midpoints, unit directions LED2 →
    LED1); None if a wand does not triangulate there."""
    P = []
    for led in (0, 1):
        sels = [(c, (obs.cam == c) & (obs.led == led)) for c in range(len(cams))]
        P.append(_ray_midpoints(n_frames, ((obs.frame[sel], cams[c], se3.inverse(T_cw[c]), obs.uv[sel])
                                           for c, sel in sels if sel.any())))
    d = P[0] - P[1]
    nrm = np.linalg.norm(d, axis=1, keepdims=True)
    if not (np.isfinite(d).all() and (nrm > 1e-9).all()):
        return None
    return 0.5 * (P[0] + P[1]), d / nrm


def _ray_midpoints(n_frames: int, views) -> np.ndarray:
    """Least-squares intersection of rays, per frame: `views` yields (frame index (n,), camera (PinholeCamera),
    T_world_cam, distorted pixels (n, 2)) groups; returns (n_frames, 3) points in world."""
    M = np.zeros((n_frames, 3, 3))
    b = np.zeros((n_frames, 3))
    for frames, cam, Tw, uv in views:
        xy = cam.undistort_pixels(uv)
        d = np.concatenate([xy, np.ones((len(xy), 1))], axis=1) @ Tw[:3, :3].T
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        Pm = np.eye(3) - d[:, :, None] * d[:, None, :]
        if len(frames) < 2 or (frames[1:] > frames[:-1]).all():  # each frame once (the usual case): no np.add.at
            M[frames] += Pm
            b[frames] += Pm @ Tw[:3, 3]
        else:
            np.add.at(M, frames, Pm)
            np.add.at(b, frames, Pm @ Tw[:3, 3])
    return np.linalg.solve(M + 1e-12 * np.eye(3), b[..., None])[..., 0]


def _triangulate(prob: _Problem, T_world: list[np.ndarray], cams: list[PinholeCamera]) -> tuple[np.ndarray, ...]:
    """Midpoint (least-squares ray intersection) of each LED over all the frame's cameras."""
    P = [_ray_midpoints(prob.F, ((prob.f[rows], cams[ci], T_world[ci], prob.uv[rows, led])
                                 for ci, rows in prob.groups)) for led in (0, 1)]
    d = P[0] - P[1]
    n = np.linalg.norm(d, axis=1, keepdims=True)
    ok = np.isfinite(d).all(axis=1) & (n[:, 0] > 1e-9)
    u = np.where(ok[:, None], d / np.maximum(n, 1e-12), np.array([[1.0, 0.0, 0.0]]))
    return 0.5 * (P[0] + P[1]), u, ok


def _huber_w(r: np.ndarray, sigma: float, k: float = 2.5) -> np.ndarray:
    """Per-LED Huber weights (R, 4) from the 2-D residual norm."""
    e = np.sqrt(r[:, 0::2] ** 2 + r[:, 1::2] ** 2)
    w = np.where(e <= k * sigma, 1.0, k * sigma / np.maximum(e, 1e-12))
    return np.repeat(w, 2, axis=1)


def _cost(r: np.ndarray, w: np.ndarray) -> float:
    return float(np.sum(w * r**2))


def refine_own_pose(
    cam_own: PinholeCamera,
    T_world_own: np.ndarray,
    own_uv: list[np.ndarray],
    nbr_uv: list[dict[int, np.ndarray]],
    nbr_cams: dict[int, PinholeCamera],
    nbr_T_world: dict[int, np.ndarray],
    nbr_cov: dict[int, np.ndarray],
    wand_length_m: float,
    sigma_px: float | None = None,
    iterations: int = 10,
    gate_sigma: float = 5.0,
    min_own_rows: int = 10,
    max_sd_m: float = 1.0,
) -> LocalBAResult:
    """Adjust the own pose (and each frame's wand) with the neighbours' poses fixed. Raises LocalBAFailure."""
    peers = sorted({k for d in nbr_uv for k in d})
    if not peers or not own_uv:
        raise LocalBAFailure("no frame shared with a neighbour that has a pose")
    index = {k: j + 1 for j, k in enumerate(peers)}
    cams = [cam_own] + [nbr_cams[k] for k in peers]
    T_world = [np.asarray(T_world_own, dtype=float)] + [np.asarray(nbr_T_world[k], dtype=float) for k in peers]
    F = len(own_uv)
    rows_f = list(range(F))
    rows_c = [0] * F
    rows_uv = list(own_uv)
    for fi, d in enumerate(nbr_uv):
        for k, v in d.items():
            rows_f.append(fi)
            rows_c.append(index[k])
            rows_uv.append(v)
    prob = _Problem(cams, np.asarray(rows_f), np.asarray(rows_c), np.stack(rows_uv), F, wand_length_m)
    m, u, ok = _triangulate(prob, T_world, cams)
    if ok.sum() < 5:
        raise LocalBAFailure("wands do not triangulate")
    # rows flagged out (outliers, a wand behind a camera) get weight 0 but stay, to keep the arrays aligned
    row_ok = ok[prob.f].astype(float)

    def structure_steps(T_world, m, u, row_ok, n=3):
        for _ in range(n):
            r, _, B, Bu, front = prob.evaluate(T_world, m, u, jac=True)
            w = (row_ok * front)[:, None] * np.ones((1, 4))
            V = prob.sum_rows(np.einsum("rki,rk,rkj->rij", B, w, B))
            g = prob.sum_rows(np.einsum("rki,rk,rk->ri", B, w, r))
            ds = -np.linalg.solve(V + 1e-9 * np.eye(5), g[..., None])[..., 0]
            m = m + ds[:, :3]
            u = u + np.einsum("nij,nj->ni", Bu, ds[:, 3:])
            u /= np.linalg.norm(u, axis=1, keepdims=True)
        return m, u

    m, u = structure_steps(T_world, m, u, row_ok, n=2)
    r, *_ , front = prob.evaluate(T_world, m, u, jac=False)
    sig = sigma_px
    if sig is None:
        e = np.abs(r[(row_ok * front) > 0]).ravel()
        sig = max(1.4826 * float(np.median(e)) if len(e) else 1.0, 0.05)

    def gate(r, front):
        e2 = r[:, 0::2] ** 2 + r[:, 1::2] ** 2
        return ((e2.max(axis=1) < (gate_sigma * sig) ** 2) & front).astype(float)

    for round_ in range(2):
        if round_:  # drop rows beyond the gate (a reflection, a neighbour's wrong measurement) and re-solve
            r, *_, front = prob.evaluate(T_world, m, u, jac=False)
            gated = row_ok * gate(r, front)
            if np.array_equal(gated, row_ok):
                break
            row_ok = gated
        lam = 1e-4
        r, A, B, Bu, front = prob.evaluate(T_world, m, u, jac=True)
        w = _huber_w(r, sig) * (row_ok * front)[:, None]
        cost = _cost(r, w)
        for _ in range(iterations):
            U, Wf, V, gc, gf = _normal(prob, A, B, r, w)
            Vi = np.linalg.inv(V + 1e-9 * np.eye(5))
            WVi = Wf @ Vi  # (F, 6, 5)
            S = U - np.einsum("fij,fkj->ik", WVi, Wf)
            rhs = gc - np.einsum("fij,fj->i", WVi, gf)
            improved = False
            for _try in range(6):
                Sd = S + lam * np.diag(np.diag(S) + 1e-9)
                try:
                    delta = -np.linalg.solve(Sd, rhs)
                except np.linalg.LinAlgError as exc:
                    raise LocalBAFailure("singular pose system") from exc
                if _try == 0 and -float(rhs @ delta) < 1e-6 * cost:
                    break  # the predicted decrease is negligible: at the optimum already (a warm start)
                ds = -np.einsum("fij,fj->fi", Vi, gf + np.einsum("fij,i->fj", Wf, delta))
                T_new = [se3.exp(delta) @ T_world[0], *T_world[1:]]
                m_new = m + ds[:, :3]
                u_new = u + np.einsum("nij,nj->ni", Bu, ds[:, 3:])
                u_new /= np.linalg.norm(u_new, axis=1, keepdims=True)
                r_new, A_new, B_new, Bu_new, front_new = prob.evaluate(T_new, m_new, u_new, jac=True)
                w_new = _huber_w(r_new, sig) * (row_ok * front_new)[:, None]
                c_new = _cost(r_new, w_new)
                if c_new < cost:
                    converged = cost - c_new < 1e-7 * cost
                    T_world, m, u, cost = T_new, m_new, u_new, c_new
                    r, A, B, Bu, front, w = r_new, A_new, B_new, Bu_new, front_new, w_new
                    lam = max(lam / 10.0, 1e-9)
                    improved = True
                    break
                lam *= 10.0
            if not improved:
                break
            if converged:
                break
        if sigma_px is None:
            used = (row_ok * front) > 0
            n_res = 4 * int(used.sum())
            dof = n_res - 5 * F - 6
            if dof > 10:
                sig = float(np.sqrt(np.sum(w[used] * r[used] ** 2) / dof))
    if not np.isfinite(T_world[0]).all():
        raise LocalBAFailure("non-finite pose")
    U, Wf, V, gc, gf = _normal(prob, A, B, r, w)
    Vi = np.linalg.inv(V + 1e-9 * np.eye(5))
    WVi = Wf @ Vi
    S = U - np.einsum("fij,fkj->ik", WVi, Wf)
    try:
        S_inv = np.linalg.inv(S)
    except np.linalg.LinAlgError as exc:
        raise LocalBAFailure("singular pose system") from exc
    cov_cond = sig**2 * 0.5 * (S_inv + S_inv.T)
    # sensitivity to each neighbour's pose: S δ_own + S_ok δ_k = 0 with S_ok = −Σ_f W_f V_f⁻¹ W_kfᵀ
    sens: dict[int, np.ndarray] = {}
    nb = np.flatnonzero(prob.c != 0)
    if len(nb):
        Wk = np.einsum("rki,rk,rkj->rij", B[nb], w[nb], A[nb])  # (n, 5, 6): B_kᵀ W A_k of each neighbour row
        cross = -np.einsum("rij,rjk->rik", WVi[prob.f[nb]], Wk)  # (n, 6, 6)
        S_ok = np.zeros((len(cams), 6, 6))
        np.add.at(S_ok, prob.c[nb], cross)
        for k, j in index.items():
            sens[k] = -S_inv @ S_ok[j]
    # the neighbours' uncertainty, carried over one-to-one (a common shift of the neighbours shifts the own pose
    # with it: Σ_k G_k = I), combined by covariance intersection: a soft minimum over the neighbours, so the
    # uncertainty grows with the distance from the reference but not with the number of iterations (a sum over
    # neighbours, correlated through loops, would count my own past uncertainty again at every round)
    # The reference (zero covariance) stays out: CI weights by 1/trace and would give it all the weight, so the
    # other neighbours' uncertainty would vanish (cube50's cluster run at 150 s: a camera adjusted against the
    # reference and one neighbour was off its reported covariance by χ² = 818; 23 with the reference left out)
    covs = [nbr_cov[k] for k in peers if k in nbr_cov and np.trace(nbr_cov[k]) > 0.0]
    cov_prop = fusion.covariance_intersection(covs) if covs else np.zeros((6, 6))
    used = (row_ok * front) > 0
    rms = float(np.sqrt(np.mean(r[used] ** 2))) if used.any() else float("nan")
    cov = 0.5 * (cov_cond + cov_prop + (cov_cond + cov_prop).T)
    n_own = int(used[prob.own_rows].sum())
    if n_own < min_own_rows:
        raise LocalBAFailure(f"{n_own} own frames left after the gate, need {min_own_rows}")
    if not (np.isfinite(cov).all() and np.trace(cov_cond[:3, :3]) < max_sd_m**2):
        raise LocalBAFailure("the frames do not determine the pose")
    return LocalBAResult(T_world[0], cov, cov_cond, sig, rms, F, int(used.sum()), int((~used).sum()), sens)


def _normal(prob: _Problem, A, B, r, w):
    o = prob.own_rows
    Ao, Bo, ro, wo = A[o], B[o], r[o], w[o]
    U = np.einsum("fki,fk,fkj->ij", Ao, wo, Ao)
    Wf = np.einsum("fki,fk,fkj->fij", Ao, wo, Bo)  # (F, 6, 5)
    gc = np.einsum("fki,fk,fk->i", Ao, wo, ro)
    V = prob.sum_rows(np.einsum("rki,rk,rkj->rij", B, w, B))
    gf = prob.sum_rows(np.einsum("rki,rk,rk->ri", B, w, r))
    return U, Wf, V, gc, gf


def resect_own_pose(
    cam_own: PinholeCamera,
    own_uv: list[np.ndarray],
    nbr_uv: list[dict[int, np.ndarray]],
    nbr_cams: dict[int, PinholeCamera],
    nbr_T_world: dict[int, np.ndarray],
    min_points: int = 12,
    reproj_px: float = 4.0,
) -> np.ndarray:
    """An initial own pose T_world_cam for a node with no usable pair edge (PnP on the LEDs triangulated by the
    neighbours that already have poses; frames seen by two or more of them). Raises LocalBAFailure."""
    Xs, xs = _neighbour_points(cam_own, own_uv, nbr_uv, nbr_cams, nbr_T_world)
    if len(Xs) < min_points:
        raise LocalBAFailure(f"{len(Xs)} LEDs triangulated by the neighbours, need {min_points}")
    f = 0.5 * (cam_own.fx + cam_own.fy)
    found = resection.resect(np.asarray(Xs), np.asarray(xs), reproj_px / f, min_points)
    if found is None:
        raise LocalBAFailure("PnP found no consistent pose")
    T_cw = found[0]
    return se3.inverse(T_cw)


def _undistort_each(cam: PinholeCamera, uv: np.ndarray) -> np.ndarray:
    """cam.undistort_pixels of each point (n, 2) on its own, batched: a point stops iterating when its own error
    is below the tolerance, as it would alone (undistort_pixels on a batch iterates until all points are)."""
    xy_d = cam.pixel_to_normalized_distorted(uv)
    if not cam.has_distortion:
        return xy_d.copy()
    xy = xy_d.copy()
    active = np.arange(len(xy))
    for _ in range(20):
        cur = xy[active]
        err = cam.distort(cur) - xy_d[active]
        going = ~np.all(np.abs(err) < 1e-14, axis=1)
        active, cur, err = active[going], cur[going], err[going]
        if not len(active):
            break
        xy[active] = cur - np.linalg.solve(cam.distort_jacobian(cur), err[..., None])[..., 0]
    return xy


def _neighbour_points(cam_own, own_uv, nbr_uv, nbr_cams, nbr_T_world) -> tuple[np.ndarray, np.ndarray]:
    """The LEDs that the posed neighbours triangulate (frames seen by ≥ 2 of them, rays ≥ 2° apart) as world
    points (n, 3), with the own camera's undistorted sightings (n, 2), in frame then LED order. All frames at
    once; every product is the stacked form of the one a single ray or point takes (the same BLAS call per item),
    and sums run in the frame's neighbour order."""
    rf, rk, ruv, frames = [], [], [], []  # one row per (frame, neighbour)
    for fi, d in enumerate(nbr_uv):
        if len(d) < 2:
            continue
        for k, v in d.items():
            rf.append(len(frames))
            rk.append(k)
            ruv.append(v)
        frames.append(fi)
    if not frames:
        return np.zeros((0, 3)), np.zeros((0, 2))
    rf, rk = np.asarray(rf), np.asarray(rk)
    ruv = np.asarray(ruv, dtype=float).reshape(-1, 2, 2)
    n_fr, n = len(frames), len(rf)
    rays = np.empty((n, 2, 3))
    centres = np.empty((n, 3, 1))
    for k in dict.fromkeys(rk.tolist()):
        sel = np.flatnonzero(rk == k)
        Tw = np.asarray(nbr_T_world[k], dtype=float)
        xy = _undistort_each(nbr_cams[k], ruv[sel].reshape(-1, 2))
        h = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)[:, :, None]
        d = (np.broadcast_to(Tw[:3, :3], (len(h), 3, 3)) @ h)[:, :, 0]  # Tw_R @ [x, y, 1] of each ray
        d /= np.sqrt((d[:, None, :] @ d[:, :, None])[:, 0, :])  # its norm, √(d·d)
        rays[sel] = d.reshape(-1, 2, 3)
        centres[sel] = Tw[:3, 3:4]
    slot = np.arange(n) - np.searchsorted(rf, rf)  # position in the frame's neighbour order
    K = int(slot.max()) + 1
    X = np.zeros((n_fr, 2, 3))
    keep = np.zeros((n_fr, 2), dtype=bool)
    for led in (0, 1):
        r = rays[:, led]
        P = np.eye(3) - r[:, :, None] * r[:, None, :]
        M = np.zeros((n_fr, 3, 3))
        b = np.zeros((n_fr, 3))
        np.add.at(M, rf, P)  # row after row: the loop's running sums
        np.add.at(b, rf, (P @ centres)[:, :, 0])
        D = np.zeros((n_fr, K, 3))
        D[rf, slot] = r
        valid = np.zeros((n_fr, K), dtype=bool)
        valid[rf, slot] = True
        ang = np.degrees(np.arccos(np.clip(D @ np.swapaxes(D, 1, 2), -1, 1)))
        ang[~(valid[:, :, None] & valid[:, None, :])] = -np.inf
        # rays close to parallel do not fix the point: skip the LED
        keep[:, led] = ang.reshape(n_fr, -1).max(axis=1) >= 2.0
        if keep[:, led].any():
            X[keep[:, led], led] = np.linalg.solve(M[keep[:, led]], b[keep[:, led]][..., None])[..., 0]
    own = np.asarray([own_uv[fi] for fi in frames], dtype=float).reshape(n_fr, 2, 2)
    return X[keep], _undistort_each(cam_own, own[keep])


@dataclass
class NeighbourhoodEdge:
    T_own_k: np.ndarray  # T_cam_own_cam_k
    cov: np.ndarray  # left perturbation of T_own_k
    n_frames: int  # frames in which both cameras saw the wand


def neighbourhood_edges(
    cam_own: PinholeCamera,
    own_uv: list[np.ndarray],
    nbr_uv: list[dict[int, np.ndarray]],
    nbr_cams: dict[int, PinholeCamera],
    T_own_k: dict[int, np.ndarray],
    wand_length_m: float,
    sigma_px: float | None = None,
    min_frames: int = 30,
    between: dict | None = None,
    residual: dict | None = None,
    held: bool = False,
) -> tuple[dict[int, NeighbourhoodEdge], float]:
    """Bundle adjustment of the node's radio neighbourhood on its multi-view frames: the own camera is the gauge,
    every neighbour with a starting edge T_own_k is free, the wand length exact (the central solve's engine,
    camnet.calib.bundle). Returns the adjusted edges to the neighbours that saw ≥ `min_frames` of the frames,
    with their covariances (the neighbour's block of the inverse reduced camera matrix), and σ. Raises
    LocalBAFailure. With `between` (a dict, filled here), also the edges between two neighbours that saw
    ≥ `min_frames` of the same frames: `between[(a, b)]` (a < b) is T_cam_a_cam_b from the same adjustment,
    its covariance from the pair's joint block (a cluster head's estimate for two members, which do not listen
    to each other). With `residual` (a dict, filled here), the own camera's reprojection residual at the
    adjustment's optimum: `rms_px` (per coordinate, `camnet.calib.bundle.rms_px`) of its sightings within the
    central solve's outlier gate (|e|² < OUTLIER_CHI2_2DOF σ²), `sightings` (LED sightings in it), `outliers`,
    `neighbours` (the cameras adjusted with it).
    With `held`, every pose stays at its starting edge and only the wands are fitted: the own camera's residual
    against the edges as they are, for a node that owns none of them (no edges are returned; a few iterations over
    the frames alone, where the full adjustment also solves the cameras).

    A frame seen by five cameras is triangulated once from all five, so each edge draws on the wand as the
    others see it: on cube50 a pose graph of these edges has its optimum at 10.5–16.5 mm (1000–300 frames per
    node) where the two-view edges' is at 24.7 mm (tests/bench/bench_pose_graph.py)."""
    from camnet.calib.bundle import BAState, WandBundleAdjuster, rms_px
    from camnet.calib.twoview import OUTLIER_CHI2_2DOF

    counts: dict[int, int] = {}
    pair_counts: dict[tuple[int, int], int] = {}
    for d in nbr_uv:
        seen = [k for k in d if k in T_own_k and k in nbr_cams]
        for k in seen:
            counts[k] = counts.get(k, 0) + 1
        if between is not None:
            seen.sort()  # pairs keyed (a, b) with a < b
            for a_i, a in enumerate(seen):
                for b in seen[a_i + 1:]:
                    pair_counts[(a, b)] = pair_counts.get((a, b), 0) + 1
    peers = sorted(k for k, c in counts.items() if c >= min_frames)
    if not peers:
        raise LocalBAFailure("no neighbour with an edge shares enough frames")
    index = {k: j + 1 for j, k in enumerate(peers)}
    cams = [cam_own] + [nbr_cams[k] for k in peers]
    T_cw = np.stack([np.eye(4)] + [se3.inverse(T_own_k[k]) for k in peers])  # world = the own camera
    frames = []
    for u, d in zip(own_uv, nbr_uv, strict=True):
        views = {k: v for k, v in d.items() if k in index}
        if views:
            frames.append({_OWN: u, **views})
    n_f = len(frames)
    if n_f < min_frames:
        raise LocalBAFailure(f"{n_f} frames with a neighbour, need {min_frames}")
    obs = frame_observations(frames, {_OWN: 0, **index})
    wand = wand_start(obs, cams, T_cw, n_f)
    if wand is None:
        raise LocalBAFailure("wands do not triangulate at the starting edges")
    try:
        ba = WandBundleAdjuster(cams, obs, n_f, wand_length_m, set(range(len(cams))) if held else {0})
        res = ba.solve(BAState(T_cw, *wand), sigma_px=sigma_px, max_iterations=30, compute_covariance=not held)
    except np.linalg.LinAlgError as exc:
        raise LocalBAFailure("singular neighbourhood adjustment") from exc
    if (res.cam_cov is None and not held) or not np.isfinite(res.state.T_cam_world).all():
        raise LocalBAFailure("neighbourhood adjustment failed")
    if residual is not None:
        e = res.residuals[ba.obs.cam == 0]  # the own camera's LED sightings (the adjuster's row order)
        inlier = np.sum(e**2, axis=1) < OUTLIER_CHI2_2DOF * float(res.sigma_px) ** 2
        residual.update(rms_px=rms_px(e[inlier]) if inlier.any() else float("nan"), sightings=int(inlier.sum()),
                        outliers=int((~inlier).sum()), neighbours=len(peers))
    if held:
        return {}, float(res.sigma_px)
    out = {}
    Tc = res.state.T_cam_world
    for k, j in index.items():
        T = se3.inverse(Tc[j])  # T_own_k = T_cam_own_world (identity) · T_world_cam_k
        A = se3.adjoint(T)
        # T_cam_k_world = exp(δ) T̄  ⇒  T_own_k = T̄⁻¹ exp(−δ): a right perturbation, carried to the left by Ad(T)
        cov = A @ res.cam_cov[j] @ A.T
        out[k] = NeighbourhoodEdge(T, 0.5 * (cov + cov.T), counts[k])
    if between is not None and res.S_inv is not None:
        slot = {c: i for i, c in enumerate(ba.free)}  # camera index -> block of S⁻¹
        s2 = float(res.sigma_px) ** 2
        for (a, b), n_ab in pair_counts.items():
            if n_ab < min_frames or a not in index or b not in index:
                continue
            ia, ib = slot[index[a]], slot[index[b]]
            T_ab = Tc[index[a]] @ se3.inverse(Tc[index[b]])  # T_cam_a_own · T_own_cam_b
            # Tc_a = exp(δa) T̄a, Tc_b = exp(δb) T̄b  ⇒  T_ab = exp(δa − Ad(T̄_ab) δb) T̄_ab
            J = np.hstack([np.eye(6), -se3.adjoint(T_ab)])
            idx = np.r_[6 * ia:6 * ia + 6, 6 * ib:6 * ib + 6]
            cov = s2 * J @ res.S_inv[np.ix_(idx, idx)] @ J.T
            between[(a, b)] = NeighbourhoodEdge(T_ab, 0.5 * (cov + cov.T), n_ab)
    return out, float(res.sigma_px)
