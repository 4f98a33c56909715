"""The PTZ camera model: a camera's pose as a function of its head's mounting pose, pan and tilt, and its
focal length as a function of zoom (papers/002, Sec. II: R(ρ, τ) and F(ζ)).

Frames (docs/ptz.md):

* ``base``: the head's fixed base. Axes as the OpenCV camera frame at pan = tilt = 0 (x right, y down,
  z forward); ``T_world_base`` is the mounting pose.
* ``pan``: turns with the pan stage about the base's vertical axis (-y, up): ``R_base_pan = R_y(pan)``, so
  +pan turns the view to the right.
* ``tilt``: the pan frame shifted by ``t_pan_tilt_m`` (the tilt axis need not cross the pan axis) and turned
  about its x axis: ``R_pan_tilt = R_x(tilt)``, so +tilt turns the view up.
* ``cam``: the camera on the tilt stage, ``T_tilt_cam`` (the optical centre's offset from the axes and any
  small mounting rotation).

``T_world_cam(pan, tilt) = T_world_base · Rot_y(pan) · Trans(t_pan_tilt) · Rot_x(tilt) · T_tilt_cam``.
Angles in radians here; degrees only at the VISCA edge (the driver).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from camnet.geometry.camera import PinholeCamera


def R_y(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def R_x(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _T(R: np.ndarray, t: np.ndarray | None = None) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    if t is not None:
        T[:3, 3] = t
    return T


@dataclass(frozen=True)
class PtzCameraModel:
    """A camera on a pan-tilt head with a zoom lens.

    ``focal_px_of_zoom`` maps the zoom setting (raw VISCA units, or any monotonic zoom parameter) to the focal
    length in pixels, e.g. ``profile.zoom.focal_px`` from ``camnet.drivers.ptz.profiles``. The principal point
    defaults to the image centre; the lens is taken as distortion-free unless ``dist`` is given.
    """

    T_world_base: np.ndarray
    width_px: int
    height_px: int
    focal_px_of_zoom: Callable[[float], float]
    t_pan_tilt_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    T_tilt_cam: np.ndarray = field(default_factory=lambda: np.eye(4))
    cx_px: float | None = None
    cy_px: float | None = None
    dist: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    # ---------------------------------------------------------------- pose
    def T_base_cam(self, pan_rad: float, tilt_rad: float) -> np.ndarray:
        return (
            _T(R_y(pan_rad))
            @ _T(np.eye(3), np.asarray(self.t_pan_tilt_m, float))
            @ _T(R_x(tilt_rad))
            @ np.asarray(self.T_tilt_cam, float)
        )

    def T_world_cam(self, pan_rad: float, tilt_rad: float) -> np.ndarray:
        return np.asarray(self.T_world_base, float) @ self.T_base_cam(pan_rad, tilt_rad)

    def R_world_cam(self, pan_rad: float, tilt_rad: float) -> np.ndarray:
        return self.T_world_cam(pan_rad, tilt_rad)[:3, :3]

    # ---------------------------------------------------------------- optics
    def focal_px(self, zoom: float) -> float:
        return float(self.focal_px_of_zoom(zoom))

    def camera(self, zoom: float) -> PinholeCamera:
        f = self.focal_px(zoom)
        cx = (self.width_px - 1) / 2 if self.cx_px is None else self.cx_px
        cy = (self.height_px - 1) / 2 if self.cy_px is None else self.cy_px
        return PinholeCamera(self.width_px, self.height_px, f, f, cx, cy, self.dist)

    # ---------------------------------------------------------------- projection
    def point_in_cam(self, p_world: np.ndarray, pan_rad: float, tilt_rad: float) -> np.ndarray:
        T_cam_world = np.linalg.inv(self.T_world_cam(pan_rad, tilt_rad))
        p = np.asarray(p_world, float)
        return p @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]

    def project(
        self, p_world: np.ndarray, pan_rad: float, tilt_rad: float, zoom: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (..., 2) of world points (..., 3) and a mask of points in front of the camera (z > 0)."""
        p_cam = self.point_in_cam(p_world, pan_rad, tilt_rad)
        in_front = p_cam[..., 2] > 0
        safe = np.where(in_front[..., None], p_cam, np.array([0.0, 0.0, 1.0]))
        return self.camera(zoom).project(safe), in_front

    def visible(
        self, p_world: np.ndarray, pan_rad: float, tilt_rad: float, zoom: float, margin_px: float = 0.0
    ) -> np.ndarray:
        uv, front = self.project(p_world, pan_rad, tilt_rad, zoom)
        return front & self.camera(zoom).in_image(uv, margin_px)

    def look_at(self, p_world: np.ndarray, iterations: int = 50, tol_rad: float = 1e-12) -> tuple[float, float]:
        """(pan_rad, tilt_rad) that put ``p_world`` on the optical axis.

        Exact in one step when the camera sits on the axes; with offsets, a fixed-point iteration on the
        remaining angle error in the camera frame (converges when the point is much farther than the offsets).
        """
        T_base_world = np.linalg.inv(np.asarray(self.T_world_base, float))
        d = T_base_world[:3, :3] @ np.asarray(p_world, float) + T_base_world[:3, 3]
        pan = float(np.arctan2(d[0], d[2]))
        tilt = float(np.arctan2(-d[1], np.hypot(d[0], d[2])))
        for _ in range(iterations):
            p = self.point_in_cam(p_world, pan, tilt)
            dpan = float(np.arctan2(p[0], p[2]))
            dtilt = float(np.arctan2(-p[1], np.hypot(p[0], p[2])))
            pan, tilt = pan + dpan, tilt + dtilt
            if abs(dpan) < tol_rad and abs(dtilt) < tol_rad:
                break
        return pan, tilt

    def image_jacobian(
        self, p_world: np.ndarray, pan_rad: float, tilt_rad: float, zoom: float, step_rad: float = 1e-6
    ) -> np.ndarray:
        """d(u, v)/d(pan, tilt) in px/rad (2, 2), by central differences: how the head moves the image."""
        J = np.zeros((2, 2))
        for j, (dp, dt) in enumerate(((step_rad, 0.0), (0.0, step_rad))):
            up, _ = self.project(p_world, pan_rad + dp, tilt_rad + dt, zoom)
            um, _ = self.project(p_world, pan_rad - dp, tilt_rad - dt, zoom)
            J[:, j] = (up - um) / (2 * step_rad)
        return J
