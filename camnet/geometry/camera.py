"""Pinhole camera with OpenCV's 5-coefficient distortion (k1, k2, p1, p2, k3).

Pixel (0, 0) is the centre of the top-left pixel; camera frame x right, y down, z forward.
All functions are vectorised over points (..., 2) or (..., 3).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class PinholeCamera:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    dist: tuple[float, float, float, float, float] = field(default=(0.0, 0.0, 0.0, 0.0, 0.0))

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_array(self) -> np.ndarray:
        return np.asarray(self.dist, dtype=float)

    @property
    def has_distortion(self) -> bool:
        return any(abs(d) > 0.0 for d in self.dist)

    # --- distortion on normalised coordinates -------------------------------------------------
    def distort(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=float)
        k1, k2, p1, p2, k3 = self.dist
        x, y = xy[..., 0], xy[..., 1]
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        return np.stack([xd, yd], axis=-1)

    def distort_jacobian(self, xy: np.ndarray) -> np.ndarray:
        """d(x_d, y_d)/d(x, y), shape (..., 2, 2)."""
        xy = np.asarray(xy, dtype=float)
        k1, k2, p1, p2, k3 = self.dist
        x, y = xy[..., 0], xy[..., 1]
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dradial_dr2 = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
        J = np.empty((*xy.shape[:-1], 2, 2))
        J[..., 0, 0] = radial + 2.0 * x * x * dradial_dr2 + 2.0 * p1 * y + 6.0 * p2 * x
        J[..., 0, 1] = 2.0 * x * y * dradial_dr2 + 2.0 * p1 * x + 2.0 * p2 * y
        J[..., 1, 0] = 2.0 * x * y * dradial_dr2 + 2.0 * p1 * x + 2.0 * p2 * y
        J[..., 1, 1] = radial + 2.0 * y * y * dradial_dr2 + 6.0 * p1 * y + 2.0 * p2 * x
        return J

    def undistort_normalized(self, xy_d: np.ndarray, iterations: int = 20) -> np.ndarray:
        """Invert `distort` by Gauss-Newton from the distorted point (exact to ~1e-12 inside the image)."""
        xy_d = np.asarray(xy_d, dtype=float)
        if not self.has_distortion:
            return xy_d.copy()
        xy = xy_d.copy()
        for _ in range(iterations):
            err = self.distort(xy) - xy_d
            if np.all(np.abs(err) < 1e-14):
                break
            J = self.distort_jacobian(xy)
            xy = xy - np.linalg.solve(J, err[..., None])[..., 0]
        return xy

    # --- pixels ---------------------------------------------------------------------------------
    def normalized_to_pixel(self, xy_d: np.ndarray) -> np.ndarray:
        xy_d = np.asarray(xy_d, dtype=float)
        return np.stack([self.fx * xy_d[..., 0] + self.cx, self.fy * xy_d[..., 1] + self.cy], axis=-1)

    def pixel_to_normalized_distorted(self, uv: np.ndarray) -> np.ndarray:
        uv = np.asarray(uv, dtype=float)
        return np.stack([(uv[..., 0] - self.cx) / self.fx, (uv[..., 1] - self.cy) / self.fy], axis=-1)

    def undistort_pixels(self, uv: np.ndarray) -> np.ndarray:
        """Distorted pixels -> undistorted normalised image coordinates (x, y) = (X/Z, Y/Z)."""
        return self.undistort_normalized(self.pixel_to_normalized_distorted(uv))

    def undistort_to_pixels(self, uv: np.ndarray) -> np.ndarray:
        """Distorted pixels -> ideal (undistorted) pixels with the same K."""
        return self.normalized_to_pixel(self.undistort_pixels(uv))

    def project(self, p_cam: np.ndarray) -> np.ndarray:
        """Points in the camera frame (..., 3) -> distorted pixels (..., 2). Points must have z > 0."""
        p_cam = np.asarray(p_cam, dtype=float)
        xy = p_cam[..., :2] / p_cam[..., 2:3]
        return self.normalized_to_pixel(self.distort(xy))

    def project_with_jacobian(self, p_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (..., 2) and d(u, v)/d(p_cam) (..., 2, 3)."""
        p_cam = np.asarray(p_cam, dtype=float)
        z = p_cam[..., 2]
        inv_z = 1.0 / z
        xy = p_cam[..., :2] * inv_z[..., None]
        uv = self.normalized_to_pixel(self.distort(xy))
        # d(x, y)/d(X, Y, Z)
        dxy = np.zeros((*p_cam.shape[:-1], 2, 3))
        dxy[..., 0, 0] = inv_z
        dxy[..., 1, 1] = inv_z
        dxy[..., 0, 2] = -xy[..., 0] * inv_z
        dxy[..., 1, 2] = -xy[..., 1] * inv_z
        if self.has_distortion:
            dxy = self.distort_jacobian(xy) @ dxy
        dxy[..., 0, :] *= self.fx
        dxy[..., 1, :] *= self.fy
        return uv, dxy

    def in_image(self, uv: np.ndarray, margin_px: float = 0.0) -> np.ndarray:
        uv = np.asarray(uv, dtype=float)
        return (
            (uv[..., 0] >= -0.5 + margin_px)
            & (uv[..., 0] <= self.width - 0.5 - margin_px)
            & (uv[..., 1] >= -0.5 + margin_px)
            & (uv[..., 1] <= self.height - 0.5 - margin_px)
        )

    def to_dict(self) -> dict:
        return {
            "width": int(self.width),
            "height": int(self.height),
            "fx": float(self.fx),
            "fy": float(self.fy),
            "cx": float(self.cx),
            "cy": float(self.cy),
            "dist": [float(d) for d in self.dist],
        }


class CameraRows:
    """The intrinsics of `cameras[index[j]]` for each point row j, to project the points of several cameras in
    one pass with PinholeCamera's arithmetic, operation for operation (a camera without distortion goes through
    the distortion polynomial as in `project`, and skips the Jacobian's distortion factor as it does there)."""

    def __init__(self, cameras: list[PinholeCamera], index: np.ndarray) -> None:
        index = np.asarray(index, dtype=np.int64)
        P = np.array([[c.fx, c.fy, c.cx, c.cy, *c.dist] for c in cameras], dtype=float).reshape(-1, 9)
        self.fx, self.fy, self.cx, self.cy, self.k1, self.k2, self.p1, self.p2, self.k3 = (
            np.ascontiguousarray(col) for col in P[index].T)
        has = np.array([c.has_distortion for c in cameras], dtype=bool)
        self.distorted_rows = np.flatnonzero(has[index]) if len(cameras) else np.zeros(0, dtype=np.int64)
        self.all_distorted = len(self.distorted_rows) == len(index)

    def _pixels(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """PinholeCamera.normalized_to_pixel(distort(xy))."""
        k1, k2, p1, p2, k3 = self.k1, self.k2, self.p1, self.p2, self.k3
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        return np.stack([self.fx * xd + self.cx, self.fy * yd + self.cy], axis=-1)

    def project(self, p_cam: np.ndarray) -> np.ndarray:
        """PinholeCamera.project of each row (z > 0)."""
        xy = p_cam[:, :2] / p_cam[:, 2:3]
        return self._pixels(xy[:, 0], xy[:, 1])

    def project_with_jacobian(self, p_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """PinholeCamera.project_with_jacobian of each row."""
        inv_z = 1.0 / p_cam[:, 2]
        xy = p_cam[:, :2] * inv_z[:, None]
        x, y = xy[:, 0], xy[:, 1]
        uv = self._pixels(x, y)
        dxy = np.zeros((len(p_cam), 2, 3))
        dxy[:, 0, 0] = inv_z
        dxy[:, 1, 1] = inv_z
        dxy[:, 0, 2] = -x * inv_z
        dxy[:, 1, 2] = -y * inv_z
        d = slice(None) if self.all_distorted else self.distorted_rows
        if len(self.distorted_rows):
            xd, yd = x[d], y[d]
            k1, k2, p1, p2, k3 = self.k1[d], self.k2[d], self.p1[d], self.p2[d], self.k3[d]
            r2 = xd * xd + yd * yd
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            dradial_dr2 = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
            J = np.empty((len(xd), 2, 2))
            J[:, 0, 0] = radial + 2.0 * xd * xd * dradial_dr2 + 2.0 * p1 * yd + 6.0 * p2 * xd
            J[:, 0, 1] = 2.0 * xd * yd * dradial_dr2 + 2.0 * p1 * xd + 2.0 * p2 * yd
            J[:, 1, 0] = 2.0 * xd * yd * dradial_dr2 + 2.0 * p1 * xd + 2.0 * p2 * yd
            J[:, 1, 1] = radial + 2.0 * yd * yd * dradial_dr2 + 6.0 * p1 * yd + 2.0 * p2 * xd
            dxy[d] = J @ dxy[d]
        dxy[:, 0, :] *= self.fx[:, None]
        dxy[:, 1, :] *= self.fy[:, None]
        return uv, dxy
