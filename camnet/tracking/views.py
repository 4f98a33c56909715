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

    def size_px(self, proj: Projection) -> np.ndarray:
        """The targets' height in pixels (N,); 0 behind the camera."""
        return np.where(proj.in_front, proj.camera.fy * self.target_size_m / np.maximum(proj.depth_m, 1e-6), 0.0)

    def noise_px(self, proj: Projection) -> np.ndarray:
        """The pixel noise standard deviation of each target's detection (N,)."""
        return np.sqrt(self.sigma_px**2 + (self.size_fraction * self.size_px(proj)) ** 2)

    def information(self, proj: Projection) -> np.ndarray:
        """Hᵀ C⁻¹ H (N, 4, 4) of one image of each target (C = σ²I), whether or not it is in view."""
        return np.einsum("nki,nkj->nij", proj.H, proj.H) / self.noise_px(proj)[:, None, None] ** 2
