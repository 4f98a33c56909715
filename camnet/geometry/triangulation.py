"""Triangulation from normalised (undistorted) image coordinates.

Views are given as T_cam_world (4×4 or 3×4 [R|t]) so that p_cam = R p_world + t.
"""

from __future__ import annotations

import numpy as np


def triangulate_dlt(T_cams_world: list[np.ndarray] | np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Linear N-view triangulation of one point. xy: (n_views, 2) normalised coordinates. Returns (3,)."""
    P = np.asarray(T_cams_world, dtype=float)[:, :3, :]
    xy = np.asarray(xy, dtype=float)
    A = np.concatenate([xy[:, 0:1] * P[:, 2] - P[:, 0], xy[:, 1:2] * P[:, 2] - P[:, 1]], axis=0)
    _, _, Vt = np.linalg.svd(A)
    X = Vt[-1]
    return X[:3] / X[3]


def triangulate_two_view(T_cam1_world: np.ndarray, T_cam2_world: np.ndarray, xy1: np.ndarray,
                         xy2: np.ndarray) -> np.ndarray:
    """Batched linear two-view triangulation. xy1, xy2: (n, 2). Returns (n, 3) world points."""
    P1 = np.asarray(T_cam1_world, dtype=float)[:3]
    P2 = np.asarray(T_cam2_world, dtype=float)[:3]
    xy1 = np.asarray(xy1, dtype=float)
    xy2 = np.asarray(xy2, dtype=float)
    A = np.stack(
        [
            xy1[:, 0:1] * P1[2] - P1[0],
            xy1[:, 1:2] * P1[2] - P1[1],
            xy2[:, 0:1] * P2[2] - P2[0],
            xy2[:, 1:2] * P2[2] - P2[1],
        ],
        axis=1,
    )
    # Row-normalise for conditioning; the null vector is unchanged.
    A = A / np.linalg.norm(A, axis=2, keepdims=True)
    _, _, Vt = np.linalg.svd(A)
    X = Vt[:, -1, :]
    return X[:, :3] / X[:, 3:4]


def depths(T_cam_world: np.ndarray, p_world: np.ndarray) -> np.ndarray:
    """z of world points in a camera."""
    T = np.asarray(T_cam_world, dtype=float)
    return np.asarray(p_world) @ T[2, :3] + T[2, 3]


def refine_point(T_cams_world: np.ndarray, xy: np.ndarray, X0: np.ndarray, iterations: int = 5) -> np.ndarray:
    """Gauss-Newton refinement of one point on normalised reprojection error."""
    T = np.asarray(T_cams_world, dtype=float)
    R, t = T[:, :3, :3], T[:, :3, 3]
    X = np.asarray(X0, dtype=float).copy()
    for _ in range(iterations):
        pc = R @ X + t
        z = pc[:, 2]
        proj = pc[:, :2] / z[:, None]
        r = (proj - xy).reshape(-1)
        J = np.zeros((len(z), 2, 3))
        J[:, 0] = (R[:, 0] - proj[:, 0:1] * R[:, 2]) / z[:, None]
        J[:, 1] = (R[:, 1] - proj[:, 1:2] * R[:, 2]) / z[:, None]
        J = J.reshape(-1, 3)
        try:
            dX = np.linalg.solve(J.T @ J, -J.T @ r)
        except np.linalg.LinAlgError:
            break
        X += dX
        if np.linalg.norm(dX) < 1e-12 * (1.0 + np.linalg.norm(X)):
            break
    return X
