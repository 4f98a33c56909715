"""A bumped camera: at one instant of the world's clock a camera turns (and optionally shifts) and stays there.

The motion is given in the camera's own frame before the bump (OpenCV axes: x right, y down, z forward), so
`axis="y"` is a pan, `"x"` a tilt and `"z"` a roll: T_world_cam(t) = T_world_cam for t < t_s and
T_world_cam · T_cam_before_cam_after from t_s on. The mock wand camera (`mock://wand?bump_at_s=...`) renders the
world from the moved pose; `bumped_observations` gives the simulator the same world's observations
(camnet/sim/bumped.py; docs/p2p.md, "A moved camera").
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from camnet.calib.formats import Observations
from camnet.errors import ConfigError
from camnet.geometry import so3

AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


@dataclass(frozen=True)
class Bump:
    camera: str
    t_s: float  # the world's clock (the scenario's time, the daemons' shared clock)
    angle_deg: float
    axis: str = "y"  # the camera's own axis the turn is about: x (tilt), y (pan), z (roll)
    shift_cam_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # the camera centre's move, in its own frame

    def __post_init__(self) -> None:
        if self.axis not in AXES:
            raise ConfigError(f"bump axis must be one of x, y, z (the camera's own axes), found {self.axis!r}")
        if not np.isfinite([self.t_s, self.angle_deg, *self.shift_cam_m]).all():
            raise ConfigError(f"a bump's time, angle and shift must be finite, found {self}")

    @property
    def T_cam_before_cam_after(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = so3.exp(np.radians(self.angle_deg) * np.asarray(AXES[self.axis]))
        T[:3, 3] = self.shift_cam_m
        return T

    def moved(self, T_world_cam: np.ndarray) -> np.ndarray:
        """The camera's pose after the bump."""
        return np.asarray(T_world_cam, dtype=float) @ self.T_cam_before_cam_after

    def pose_at(self, T_world_cam: np.ndarray, t_s: float) -> np.ndarray:
        """The camera's pose at time t_s of the world's clock."""
        return self.moved(T_world_cam) if t_s >= self.t_s else np.asarray(T_world_cam, dtype=float)


def bumped_scenario(sc, bump: Bump):
    """The scenario with the bumped camera at its pose after the bump, for all time."""
    if bump.camera not in sc.T_world_cam:
        raise ConfigError(f"camera {bump.camera!r} is not in the scenario (cameras {', '.join(sc.camera_ids)})")
    return replace(sc, T_world_cam={**sc.T_world_cam, bump.camera: bump.moved(sc.T_world_cam[bump.camera])})


def bumped_observations(sc, bump: Bump) -> Observations:
    """The scenario's observations with the bumped camera's rows from `bump.t_s` on seen from its moved pose
    (their pixel noise drawn as the scenario draws it, for the moved view)."""
    before, _ = sc.observations()
    after, _ = bumped_scenario(sc, bump).observations()
    keep_b = ~((before.camera_id == bump.camera) & (before.timestamp >= bump.t_s))
    keep_a = (after.camera_id == bump.camera) & (after.timestamp >= bump.t_s)
    return Observations(np.concatenate([before.camera_id[keep_b], after.camera_id[keep_a]]),
                        np.concatenate([before.timestamp[keep_b], after.timestamp[keep_a]]),
                        np.concatenate([before.uv1[keep_b], after.uv1[keep_a]]),
                        np.concatenate([before.uv2[keep_b], after.uv2[keep_a]])).sorted_by_time()
