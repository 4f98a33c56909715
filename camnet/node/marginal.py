"""Bounded sufficient statistics of an edge: the information of frames evicted from the bounded pair set.

A frame leaving the set is not thrown away: its wand is triangulated and adjusted with the edge pose fixed, the
5 structure parameters (midpoint, 2-dof direction; the wand length exact) are eliminated (Schur complement),
and what is left is a 6×6 information H_j and a gradient g_j on the edge pose, added to a running sum. The
sum is the Gauss–Newton (first-order) marginal of all evicted frames: 42 numbers per edge however long the run.
The evicted frames are disjoint from the frames still in the set, so the set's estimate and this prior combine
by adding information: nothing is counted twice.

Pose: the left perturbation ξ of T_cam_i_cam_k (camera i is the gauge), T = exp(ξ) T_lin.
"""

from __future__ import annotations

import numpy as np

from camnet.calib.bundle import tangent_basis
from camnet.geometry import se3, so3
from camnet.geometry.camera import PinholeCamera
from camnet.geometry.triangulation import triangulate_two_view


def _system(cam_i, cam_k, T_i_k, uv_i, uv_k, m, u, L):
    """Residuals r (n, 8), pose Jacobian A (n, 8, 6), structure Jacobian B (n, 8, 5)."""
    n = len(m)
    T_k_i = se3.inverse(T_i_k)
    R = T_k_i[:3, :3]
    Bu = tangent_basis(u)
    h = 0.5 * L
    r = np.empty((n, 8))
    A = np.zeros((n, 8, 6))
    B = np.zeros((n, 8, 5))
    for led, sgn in ((0, 1.0), (1, -1.0)):
        X = m + sgn * h * u
        dX_ds = np.concatenate([np.broadcast_to(np.eye(3), (n, 3, 3)), sgn * h * Bu], axis=2)  # (n, 3, 5)
        p_i, J_i = cam_i.project_with_jacobian(X)
        Xk = X @ R.T + T_k_i[:3, 3]
        p_k, J_k = cam_k.project_with_jacobian(Xk)
        r[:, 2 * led:2 * led + 2] = p_i - uv_i[:, led]
        r[:, 4 + 2 * led:4 + 2 * led + 2] = p_k - uv_k[:, led]
        B[:, 2 * led:2 * led + 2] = J_i @ dX_ds
        JkR = J_k @ R
        B[:, 4 + 2 * led:4 + 2 * led + 2] = JkR @ dX_ds
        dX_dxi = np.concatenate([-np.broadcast_to(np.eye(3), (n, 3, 3)), so3.hat(X)], axis=2)  # exp(−ξ) X
        A[:, 4 + 2 * led:4 + 2 * led + 2] = JkR @ dX_dxi
    return r, A, B, Bu


def evicted_information(cam_i: PinholeCamera, cam_k: PinholeCamera, T_i_k: np.ndarray, uv_i: np.ndarray,
                        uv_k: np.ndarray, wand_length_m: float, sigma_px: float, gate_chi2: float = 13.82 * 4
                        ) -> tuple[np.ndarray, np.ndarray, int]:
    """(H, g, frames used) of frames (uv_i, uv_k: (n, 2, 2)) at T_i_k: cost ≈ ½ ξᵀHξ − gᵀξ. Frames whose
    adjusted residuals fail the gate (outliers, or a wand behind a camera) contribute nothing."""
    uv_i = np.asarray(uv_i, dtype=float)
    uv_k = np.asarray(uv_k, dtype=float)
    L = wand_length_m
    xy_i = cam_i.undistort_pixels(uv_i)
    xy_k = cam_k.undistort_pixels(uv_k)
    T_k_i = se3.inverse(T_i_k)
    X1 = triangulate_two_view(np.eye(4), T_k_i, xy_i[:, 0], xy_k[:, 0])
    X2 = triangulate_two_view(np.eye(4), T_k_i, xy_i[:, 1], xy_k[:, 1])
    d = X1 - X2
    ok = np.isfinite(d).all(axis=1) & (np.linalg.norm(d, axis=1) > 1e-9)
    ok &= (X1[:, 2] > 0) & (X2[:, 2] > 0)
    if not ok.any():
        return np.zeros((6, 6)), np.zeros(6), 0
    uv_i, uv_k, X1, X2, d = uv_i[ok], uv_k[ok], X1[ok], X2[ok], d[ok]
    m = 0.5 * (X1 + X2)
    u = d / np.linalg.norm(d, axis=1, keepdims=True)
    for _ in range(4):  # Gauss–Newton on each wand with the pose fixed
        r, A, B, Bu = _system(cam_i, cam_k, T_i_k, uv_i, uv_k, m, u, L)
        BtB = np.einsum("nki,nkj->nij", B, B) + 1e-12 * np.eye(5)
        ds = -np.linalg.solve(BtB, np.einsum("nki,nk->ni", B, r)[..., None])[..., 0]
        m = m + ds[:, :3]
        u = u + np.einsum("nij,nj->ni", Bu, ds[:, 3:])
        u /= np.linalg.norm(u, axis=1, keepdims=True)
    r, A, B, _ = _system(cam_i, cam_k, T_i_k, uv_i, uv_k, m, u, L)
    good = np.sum(r**2, axis=1) / sigma_px**2 < gate_chi2
    if not good.any():
        return np.zeros((6, 6)), np.zeros(6), 0
    r, A, B = r[good], A[good], B[good]
    BtB = np.einsum("nki,nkj->nij", B, B) + 1e-12 * np.eye(5)
    BtA = np.einsum("nki,nkj->nij", B, A)
    Btr = np.einsum("nki,nk->ni", B, r)
    X = np.linalg.solve(BtB, BtA)  # (n, 5, 6)
    y = np.linalg.solve(BtB, Btr[..., None])[..., 0]  # (n, 5)
    H = np.einsum("nki,nkj->ij", A, A) - np.einsum("nij,nik->jk", BtA, X)
    grad = np.einsum("nki,nk->i", A, r) - np.einsum("nij,ni->j", BtA, y)
    s2 = sigma_px**2
    return 0.5 * (H + H.T) / s2, -grad / s2, int(good.sum())


class EdgePrior:
    """Running sum of evicted frames' information, centred at T_lin: cost(ξ) ≈ ½ ξᵀHξ − gᵀξ, T = exp(ξ) T_lin."""

    def __init__(self) -> None:
        self.T_lin: np.ndarray | None = None
        self.H = np.zeros((6, 6))
        self.g = np.zeros(6)
        self.frames = 0

    def add(self, T_at: np.ndarray, H: np.ndarray, g: np.ndarray, n: int) -> None:
        if self.T_lin is None:
            self.T_lin = np.array(T_at, dtype=float)
        else:  # re-centre the new term at T_lin: T_lin = exp(d) T_at
            d = se3.log(self.T_lin @ se3.inverse(T_at))
            g = g - H @ d
        self.H += H
        self.g += g
        self.frames += n

    def recentre(self, T_new: np.ndarray) -> None:
        if self.T_lin is None:
            return
        d = se3.log(T_new @ se3.inverse(self.T_lin))  # T_new = exp(d) T_lin
        self.g = self.g - self.H @ d
        self.T_lin = np.array(T_new, dtype=float)

    def combine(self, T_set: np.ndarray, cov_set: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The estimate from the set (T_set, cov_set) together with the evicted frames' information."""
        if self.T_lin is None or self.frames == 0:
            return T_set, cov_set
        self.recentre(T_set)
        Lam = np.linalg.inv(cov_set)
        info = Lam + self.H
        xi = np.linalg.solve(info, self.g)
        T = se3.exp(xi) @ T_set
        cov = np.linalg.inv(info)
        return T, 0.5 * (cov + cov.T)

    def to_json(self) -> dict:
        return {"T_lin": None if self.T_lin is None else self.T_lin.tolist(), "H": self.H.tolist(),
                "g": self.g.tolist(), "frames": self.frames}

    @classmethod
    def from_json(cls, d: dict) -> EdgePrior:
        p = cls()
        p.T_lin = None if d["T_lin"] is None else np.asarray(d["T_lin"], dtype=float)
        p.H = np.asarray(d["H"], dtype=float)
        p.g = np.asarray(d["g"], dtype=float)
        p.frames = int(d["frames"])
        return p
