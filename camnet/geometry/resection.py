"""Resection: a camera's pose from known 3-D points and its sightings of them (PnP), robust to outliers.

OpenCV's `solvePnPRansac` re-fits its final pose on the consensus set with the same solver it samples with and
returns it unchecked: with EPnP on wand points (pairs of LEDs a wand length apart, few distinct places) the re-fit
can land metres away from what its consensus set supports (cube50 seed 4: 35 of 36 points reported inliers, the pose
17 m from the truth, the points triangulated by neighbours posed to 10 cm). SQPnP is a globally optimal solver
(Terzakis & Lourakis 2020) and as fast here; the pose returned is checked: its own inliers are counted and refined
with Levenberg-Marquardt, so a pose is returned only if it explains `min_points` sightings.
"""

from __future__ import annotations

import numpy as np

from camnet.geometry import se3


def resect(X_world: np.ndarray, xy: np.ndarray, reproj: float, min_points: int, iterations: int = 200,
           ) -> tuple[np.ndarray, np.ndarray] | None:
    """T_cam_world and the inlier mask from world points X_world (n, 3) and their undistorted normalised image
    points xy (n, 2), an inlier within `reproj` (normalised units: pixels / focal length); None when no pose
    explains `min_points` of them."""
    import cv2

    X = np.ascontiguousarray(X_world, dtype=np.float64)
    x = np.ascontiguousarray(xy, dtype=np.float64)
    if len(X) < max(min_points, 4):
        return None
    ok, rvec, tvec, _ = cv2.solvePnPRansac(X, x, np.eye(3), None, reprojectionError=reproj,
                                           iterationsCount=iterations, confidence=0.999, flags=cv2.SOLVEPNP_SQPNP)
    if not ok:
        return None
    for _ in range(2):  # verify the returned pose, refine it on what it explains, verify again
        inl = _inliers(X, x, rvec, tvec, reproj)
        if inl.sum() < min_points:
            return None
        rvec, tvec = cv2.solvePnPRefineLM(X[inl], x[inl], np.eye(3), None, rvec.copy(), tvec.copy())
    inl = _inliers(X, x, rvec, tvec, reproj)
    if inl.sum() < min_points:
        return None
    R_cw, _ = cv2.Rodrigues(rvec)
    return se3.make(R_cw, tvec.ravel()), inl


def _inliers(X: np.ndarray, x: np.ndarray, rvec: np.ndarray, tvec: np.ndarray, reproj: float) -> np.ndarray:
    import cv2

    R, _ = cv2.Rodrigues(rvec)
    Xc = X @ R.T + tvec.reshape(1, 3)
    front = Xc[:, 2] > 1e-9
    err = np.full(len(X), np.inf)
    err[front] = np.linalg.norm(Xc[front, :2] / Xc[front, 2:3] - x[front], axis=1)
    return err < reproj
