"""How a PTZ camera sees ground targets: pixels, their Jacobian, and the information one image gives
(papers/002, Sec. III-C/D and Eq. 14).

A target is the point ``(x, y, target_height_m)`` of its ground state (the marker's or the person's tracked
point). ``H = ∂uv/∂x`` is 2×4 (zero in the velocity columns). The detector's pixel noise is isotropic with
``σ² = sigma_px² + (size_fraction · r)²``, r the target's height in pixels (``f · target_size_m / depth``): a
floor (pixel quantisation, a small marker's centroid) plus a part that grows with the target's image (a person's
box jitters by a fraction of its size). On the ground the noise is ``σ · depth / f``: it grows with distance and
shrinks with zoom, down to ``size_fraction · target_size_m``. All functions are vectorised over targets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from camnet.geometry.camera import PinholeCamera
from camnet.tracking.ptz_model import PtzCameraModel


@dataclass(frozen=True)
class PtzSetting:
    """Where a head points and how far it zooms: the paper's a_i = (ρ_i, τ_i, ζ_i). ``zoom`` is in the model's
    zoom unit (``PtzCameraModel.focal_px_of_zoom`` maps it to a focal length)."""

    pan_rad: float
    tilt_rad: float
    zoom: float


@dataclass(frozen=True)
class Projection:
    """Targets (N) seen through one camera setting."""

    uv_px: np.ndarray  # (N, 2)
    H: np.ndarray  # (N, 2, 4): d(u, v)/d(x, y, vx, vy)
    depth_m: np.ndarray  # (N,) z in the camera frame
    in_front: np.ndarray  # (N,) bool
    camera: PinholeCamera


@dataclass(frozen=True)
class Projections:
    """Targets (N) seen through each of S settings of one camera: the arrays of `Projection` with a leading S;
    of H its position block (its velocity columns are zero)."""

    uv_px: np.ndarray  # (S, N, 2)
    H_pos: np.ndarray  # (S, N, 2, 2): d(u, v)/d(x, y)
    depth_m: np.ndarray  # (S, N)
    in_front: np.ndarray  # (S, N)
    focal_px: np.ndarray  # (S,)
    width: int
    height: int

    @property
    def H(self) -> np.ndarray:
        """(S, N, 2, 4): d(u, v)/d(x, y, vx, vy)."""
        return np.concatenate([self.H_pos, np.zeros_like(self.H_pos)], axis=-1)


def _rot_y(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((len(a), 3, 3))
    R[:, 0, 0], R[:, 0, 2], R[:, 1, 1], R[:, 2, 0], R[:, 2, 2] = c, s, 1.0, -s, c
    return R


def _rot_x(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((len(a), 3, 3))
    R[:, 0, 0], R[:, 1, 1], R[:, 1, 2], R[:, 2, 1], R[:, 2, 2] = 1.0, c, -s, s, c
    return R


@dataclass(frozen=True)
class TargetCamera:
    """One camera of the network for tracking: its head model and its detector's pixel noise."""

    model: PtzCameraModel
    sigma_px: float = 2.0
    target_height_m: float = 0.0  # the height of the detected point above the floor
    size_fraction: float = 0.0  # the noise part that scales with the target's image, as a fraction of its height
    target_size_m: float = 1.7  # the target's height (a person), for its size in pixels

    def points(self, x: np.ndarray) -> np.ndarray:
        """World points (N, 3) of states or ground positions (N, ≥2)."""
        x = np.atleast_2d(np.asarray(x, float))
        return np.column_stack([x[:, 0], x[:, 1], np.full(len(x), self.target_height_m)])

    def project(self, setting: PtzSetting, x: np.ndarray) -> Projection:
        T_world_cam = self.model.T_world_cam(setting.pan_rad, setting.tilt_rad)
        R_cam_world = T_world_cam[:3, :3].T
        p_cam = (self.points(x) - T_world_cam[:3, 3]) @ R_cam_world.T
        in_front = p_cam[:, 2] > 1e-6
        safe = np.where(in_front[:, None], p_cam, np.array([0.0, 0.0, 1.0]))
        cam = self.model.camera(setting.zoom)
        uv, J_cam = cam.project_with_jacobian(safe)  # (N, 2), (N, 2, 3)
        H = np.zeros((len(p_cam), 2, 4))
        H[:, :, :2] = (J_cam @ R_cam_world)[:, :, :2]
        return Projection(uv, H, p_cam[:, 2], in_front, cam)

    def project_many(self, pan_rad: np.ndarray, tilt_rad: np.ndarray, zoom: np.ndarray, x: np.ndarray
                     ) -> Projections:
        """`project` for S settings at once (the same model: T_world_base · R_y(pan) · offset · R_x(tilt) ·
        T_tilt_cam), for searches that try many. The three arrays broadcast together to the settings' shape
        (flattened to S, C order); the pose and the normalised image point are computed on the broadcast shape of
        ``pan_rad`` and ``tilt_rad`` alone, the focal length on ``zoom``'s: a search's grid of poses times zooms
        (pan and tilt of shape (P, 1), zoom (1, Z)) projects each pose once, and the zoom scales the image point
        and its Jacobian only."""
        pan, tilt = np.broadcast_arrays(*(np.asarray(v, float) for v in (pan_rad, tilt_rad)))
        zoom = np.asarray(zoom, float)
        shape = np.broadcast_shapes(pan.shape, zoom.shape)
        pose_of = np.broadcast_to(np.arange(pan.size).reshape(pan.shape), shape).ravel()
        zoom_of = np.broadcast_to(np.arange(zoom.size).reshape(zoom.shape), shape).ravel()
        pan, tilt, zooms = pan.ravel(), tilt.ravel(), zoom.ravel()
        m = self.model
        T_wb, T_tc = np.asarray(m.T_world_base, float), np.asarray(m.T_tilt_cam, float)
        R_wp = T_wb[:3, :3] @ _rot_y(pan)  # (U, 3, 3): U poses
        t_wt = T_wb[:3, 3] + R_wp @ np.asarray(m.t_pan_tilt_m, float)
        R_wt = R_wp @ _rot_x(tilt)
        R_wc = R_wt @ T_tc[:3, :3]
        t_wc = t_wt + R_wt @ T_tc[:3, 3]
        R_cw = np.swapaxes(R_wc, 1, 2)
        p_cam = np.einsum("uij,unj->uni", R_cw, self.points(x)[None] - t_wc[:, None, :])
        in_front = p_cam[..., 2] > 1e-6
        safe = np.where(in_front[..., None], p_cam, np.array([0.0, 0.0, 1.0]))
        cam0 = m.camera(float(zooms[0]))
        inv_z = 1.0 / safe[..., 2]
        xy = safe[..., :2] * inv_z[..., None]
        dxy = np.zeros((*safe.shape[:-1], 2, 3))
        dxy[..., 0, 0] = dxy[..., 1, 1] = inv_z
        dxy[..., 0, 2] = -xy[..., 0] * inv_z
        dxy[..., 1, 2] = -xy[..., 1] * inv_z
        if cam0.has_distortion:
            dxy = cam0.distort_jacobian(xy) @ dxy
            xy = cam0.distort(xy)
        J_pos = dxy @ R_cw[:, None, :, :2]  # d(normalised xy)/d(world x, y) (U, N, 2, 2)
        f = np.array([m.focal_px(z) for z in zooms])[zoom_of]  # (S,)
        uv = f[:, None, None] * xy[pose_of] + np.array([cam0.cx, cam0.cy])
        H_pos = f[:, None, None, None] * J_pos[pose_of]
        return Projections(uv, H_pos, p_cam[pose_of, :, 2], in_front[pose_of], f, cam0.width, cam0.height)

    def floor_footprint(self, setting: PtzSetting, far_m: float = 30.0, per_side: int = 16) -> np.ndarray:
        """The frame's border on the targets' plane (z = target_height_m) at ``setting``: a closed polygon (M, 2)
        in world x, y. Rays that do not meet the plane within ``far_m`` (above the horizon) end at ``far_m``."""
        cam = self.model.camera(setting.zoom)
        w, h = cam.width, cam.height
        s = np.linspace(0.0, 1.0, per_side, endpoint=False)
        zero, one = np.zeros_like(s), np.ones_like(s)
        border = np.concatenate([np.column_stack([s, zero]), np.column_stack([one, s]),
                                 np.column_stack([1.0 - s, one]), np.column_stack([zero, 1.0 - s])]) * [w, h]
        xy = cam.undistort_pixels(border)
        T = self.model.T_world_cam(setting.pan_rad, setting.tilt_rad)
        rays = np.column_stack([xy, np.ones(len(xy))]) @ T[:3, :3].T
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        c = T[:3, 3]
        down = rays[:, 2] < -1e-9
        reach = np.where(down, (self.target_height_m - c[2]) / np.where(down, rays[:, 2], -1.0), far_m)
        reach = np.minimum(reach, far_m)
        pts = c[:2] + rays[:, :2] * reach[:, None]
        return np.vstack([pts, pts[:1]])

    def size_px(self, proj: Projection) -> np.ndarray:
        """The targets' height in pixels (N,); 0 behind the camera."""
        return np.where(proj.in_front, proj.camera.fy * self.target_size_m / np.maximum(proj.depth_m, 1e-6), 0.0)

    def noise_px(self, proj: Projection) -> np.ndarray:
        """The pixel noise standard deviation of each target's detection (N,)."""
        return np.sqrt(self.sigma_px**2 + (self.size_fraction * self.size_px(proj)) ** 2)

    def information(self, proj: Projection) -> np.ndarray:
        """Hᵀ C⁻¹ H (N, 4, 4) of one image of each target (C = σ²I), whether or not it is in view."""
        return np.einsum("nki,nkj->nij", proj.H, proj.H) / self.noise_px(proj)[:, None, None] ** 2
