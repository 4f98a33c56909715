"""The data the vision-graph calibration passes between its stages: point tracks in, cluster estimates out.

A cluster is a node and its vision-graph neighbours. Its calibration (camnet/calib/features.py) returns a
`ClusterEstimate`: every member camera's parameters θ_k = (ω_k, C_k, f_k) — 7 numbers, the minimal
parameterisation the belief propagation needs (never a 3×4 P or a 3×3 R inside a Gaussian) — and their joint
information matrix with the scene points marginalised out, in the cluster's own frame. Frames and scales differ
between clusters; the belief propagation (camnet/vision/bp.py) aligns them.

* ω_k: rotation vector of R_cam_world (world → camera: x_cam = R_cam_world (X_world − C_k));
* C_k: camera centre in the cluster's frame (the cluster's length unit, see `gauge`);
* f_k: focal length in pixels (square pixels; the principal point is taken as known).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from camnet.errors import CalibrationError

THETA_DIM = 7


@dataclass(frozen=True)
class PointTracks:
    """Image measurements of scene points: row r says camera `cam[r]` saw point `point[r]` at pixel `uv[r]`
    (distorted pixels, as the camera delivers them)."""

    cam: np.ndarray  # (n,) int
    point: np.ndarray  # (n,) int
    uv: np.ndarray  # (n, 2) float, px

    def __post_init__(self) -> None:
        n = len(self.cam)
        if len(self.point) != n or np.shape(self.uv) != (n, 2):
            raise CalibrationError(f"point tracks: cam ({n}), point ({len(self.point)}) and uv {np.shape(self.uv)} "
                                   "must have one row per sighting")
        if n and not np.all(np.isfinite(self.uv)):
            raise CalibrationError("point tracks: uv holds a non-finite pixel")

    def __len__(self) -> int:
        return len(self.cam)

    def subset(self, mask: np.ndarray) -> PointTracks:
        return PointTracks(self.cam[mask], self.point[mask], self.uv[mask])


@dataclass(frozen=True)
class ClusterEstimate:
    """One cluster's calibration of its cameras, in its own frame.

    `theta[k]` belongs to camera `cameras[k]`; `info` is the (7m × 7m) information matrix (inverse covariance)
    of all of them, ordered camera by camera as `theta`; `gauge` names how the cluster fixed its frame and scale
    (e.g. "owner-origin, rms-centre-distance=1"), since the information is singular along the gauge directions
    unless the gauge was fixed in the solve."""

    owner: int
    cameras: tuple[int, ...]
    theta: np.ndarray  # (m, 7)
    info: np.ndarray  # (7m, 7m)
    points_world: np.ndarray  # (p, 3), cluster frame
    rms_px: float
    gauge: str = ""

    def __post_init__(self) -> None:
        m = len(self.cameras)
        if self.owner not in self.cameras:
            raise CalibrationError(f"cluster of {self.owner}: its owner is not among its cameras {self.cameras}")
        if len(set(self.cameras)) != m:
            raise CalibrationError(f"cluster of {self.owner}: a camera appears twice in {self.cameras}")
        if np.shape(self.theta) != (m, THETA_DIM) or np.shape(self.info) != (THETA_DIM * m, THETA_DIM * m):
            raise CalibrationError(f"cluster of {self.owner}: theta {np.shape(self.theta)} and info "
                                   f"{np.shape(self.info)} do not fit {m} cameras of {THETA_DIM} parameters")

    def index(self, camera: int) -> int:
        """Position of `camera` in this cluster (raises if it is not a member)."""
        try:
            return self.cameras.index(camera)
        except ValueError:
            raise CalibrationError(f"camera {camera} is not in the cluster of {self.owner}") from None
