"""Rooms to track in, and target walks, for the tracking tests and benchmarks: the paper's three cameras over a
12 m × 12 m floor (papers/002, Sec. VI-C; `ucr3`) and a larger network of camnet's, ten cameras along the long
walls of a 30 m × 12 m hall (`hall10`).

The paper states the camera positions and the area only; the camera itself (a 1" sensor, 640 × 480 pixels of
20 µm, 5-50 mm zoom) and its mounting (5 m up, level, facing the middle of the floor) are camnet's choices, so
focal lengths can be quoted in millimetres beside the paper's. The hall's cameras are the same, each facing
straight across the hall.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from camnet.tracking.ptz_model import PtzCameraModel
from camnet.tracking.views import PtzSetting, TargetCamera

PIXEL_PITCH_MM = 0.02
UCR3_CAMERAS_M = ((6.0, 0.0, 5.0), (0.0, 6.0, 5.0), (12.0, 6.0, 5.0))
UCR3_FLOOR_M = (0.0, 12.0)


def T_world_base(position_m, facing, pitch_down_deg: float = 0.0) -> np.ndarray:
    """A head at ``position_m`` whose zero pan faces the horizontal direction ``facing`` (world z up), level or
    on a wedge mount that pitches its base ``pitch_down_deg`` down (its pan axis leans back by as much)."""
    z = np.array([facing[0], facing[1], 0.0], float)
    z /= np.linalg.norm(z)
    y = np.array([0.0, 0.0, -1.0])
    x = np.cross(y, z)
    a = np.radians(pitch_down_deg)
    y, z = np.cos(a) * y - np.sin(a) * z, np.cos(a) * z + np.sin(a) * y  # about x: the optical axis goes down
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, position_m
    return T


UCR3_VISCA_PITCH_DEG = 45.0  # a VISCA head tilts -30..+90 deg: on a 45 deg wedge it sees the floor below it


def ucr3_ptz_models(focal_px_of_zoom, width_px: int, height_px: int, pitch_down_deg: float = UCR3_VISCA_PITCH_DEG
                    ) -> list[PtzCameraModel]:
    """The paper's three positions with heads on wedge mounts facing the floor's middle (the room of
    `mock://targets` and of a tracking daemon's `cameras = "ucr3"`); ``focal_px_of_zoom`` as in PtzCameraModel."""
    mid = np.array([6.0, 6.0])
    return [PtzCameraModel(T_world_base(p, mid - np.array(p[:2]), pitch_down_deg), width_px, height_px,
                           focal_px_of_zoom) for p in UCR3_CAMERAS_M]


@dataclass(frozen=True)
class Room:
    """Cameras (positions, m) over a floor (x and y ranges, m), each facing its aim point on the floor."""

    cameras_m: tuple[tuple[float, float, float], ...]
    aims_m: tuple[tuple[float, float], ...]
    floor_m: tuple[tuple[float, float], tuple[float, float]]

    def walk_area_m(self, margin_m: float = 1.0) -> tuple[tuple[float, float], tuple[float, float]]:
        """Where people walk: the floor less a margin along the walls."""
        return tuple((lo + margin_m, hi - margin_m) for lo, hi in self.floor_m)


_HALL_X_M = (3.0, 9.0, 15.0, 21.0, 27.0)
ROOMS = {
    "ucr3": Room(UCR3_CAMERAS_M, ((6.0, 6.0),) * 3, (UCR3_FLOOR_M, UCR3_FLOOR_M)),
    "hall10": Room(tuple((x, y, 5.0) for y in (0.0, 12.0) for x in _HALL_X_M),
                   tuple((x, 6.0) for _ in (0, 1) for x in _HALL_X_M), ((0.0, 30.0), (0.0, 12.0))),
}


def room_cameras(room: str, sigma_px: float = 4.0, target_height_m: float = 0.0, size_fraction: float = 0.0
                 ) -> list[TargetCamera]:
    """A room's cameras (`ROOMS`), level heads facing their aims; zoom is the focal length in pixels."""
    r = ROOMS[room]
    return [TargetCamera(PtzCameraModel(T_world_base(p, np.array(a) - np.array(p[:2])), 640, 480,
                                        lambda f: float(f)),
                         sigma_px=sigma_px, target_height_m=target_height_m, size_fraction=size_fraction)
            for p, a in zip(r.cameras_m, r.aims_m, strict=True)]


def ucr3_cameras(sigma_px: float = 4.0, target_height_m: float = 0.0, size_fraction: float = 0.0
                 ) -> list[TargetCamera]:
    """The paper's three cameras, each facing the floor's middle; zoom is the focal length in pixels."""
    return room_cameras("ucr3", sigma_px, target_height_m, size_fraction)


def detect(cam: TargetCamera, setting: PtzSetting, x: np.ndarray, rng: np.random.Generator
           ) -> tuple[np.ndarray, np.ndarray]:
    """What the camera's detector reports of targets at states x (N, ≥2): the pixels (n, 2) of those in its frame,
    with the camera's noise, and which targets they are (N,) bool."""
    proj = cam.project(setting, x)
    seen = proj.in_front & proj.camera.in_image(proj.uv_px)
    uv = proj.uv_px[seen] + rng.normal(0.0, 1.0, (int(seen.sum()), 2)) * cam.noise_px(proj)[seen, None]
    return uv, seen


def _bounds(floor_m) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) per axis of a square floor's range (lo, hi) or of a floor's x and y ranges."""
    f = np.asarray(floor_m, float)
    return (np.full(2, f[0]), np.full(2, f[1])) if f.ndim == 1 else (f[:, 0], f[:, 1])


def waypoint_walk(rng: np.random.Generator, steps: int, dt_s: float, speed_m_s: float = 1.0,
                  floor_m=(1.0, 11.0)) -> np.ndarray:
    """A person walking at constant speed from one random waypoint to the next: states (steps, 4). ``floor_m``:
    where, as one range for both axes or as (x range, y range)."""
    lo, hi = _bounds(floor_m)
    p, goal = rng.uniform(lo, hi), rng.uniform(lo, hi)
    out = np.zeros((steps, 4))
    for k in range(steps):
        d = goal - p
        while np.linalg.norm(d) < speed_m_s * dt_s:
            goal = rng.uniform(lo, hi)
            d = goal - p
        v = d / np.linalg.norm(d) * speed_m_s
        p = p + v * dt_s
        out[k] = np.r_[p, v]
    return out


def wandering_walk(rng: np.random.Generator, steps: int, dt_s: float, speed_m_s: float = 1.0,
                   turn_rad_s: float = 0.6, floor_m=(1.0, 11.0)) -> np.ndarray:
    """A second generator: a walker whose heading drifts as a random walk and who turns back at the walls."""
    lo, hi = _bounds(floor_m)
    p = rng.uniform(lo, hi)
    heading = rng.uniform(0, 2 * np.pi)
    out = np.zeros((steps, 4))
    for k in range(steps):
        heading += rng.normal(0.0, turn_rad_s * np.sqrt(dt_s))
        v = speed_m_s * np.array([np.cos(heading), np.sin(heading)])
        q = p + v * dt_s
        for a in range(2):
            if not lo[a] <= q[a] <= hi[a]:
                v[a] = -v[a]
                heading = np.arctan2(v[1], v[0])
        p = np.clip(p + v * dt_s, lo, hi)
        out[k] = np.r_[p, v]
    return out


WALKS = {"waypoint": waypoint_walk, "wandering": wandering_walk}


class Walkers:
    """`count` targets walking over the floor for `duration_s`, each its own walk of kind `walk` (WALKS), seeded;
    states sampled every `dt_s` and interpolated linearly between samples (`at`)."""

    def __init__(self, count: int, duration_s: float, seed: int = 0, walk: str = "waypoint",
                 speed_m_s: float = 1.0, dt_s: float = 0.1) -> None:
        if walk not in WALKS:
            raise ValueError(f"walk must be one of {', '.join(WALKS)}, found {walk!r}")
        if count < 0 or duration_s < 0 or dt_s <= 0:
            raise ValueError("count and duration_s must be ≥ 0 and dt_s > 0")
        self.dt_s = dt_s
        steps = int(np.ceil(duration_s / dt_s)) + 2
        rng = np.random.default_rng([seed, 31])
        self.states = (np.stack([WALKS[walk](rng, steps, dt_s, speed_m_s) for _ in range(count)], axis=1)
                       if count else np.zeros((steps, 0, 4)))  # (steps, count, 4): x, y, vx, vy

    @property
    def count(self) -> int:
        return self.states.shape[1]

    def at(self, t_s: float) -> np.ndarray:
        """The targets' states (count, 4) at time t_s (held at the ends)."""
        k = float(np.clip(t_s / self.dt_s, 0.0, len(self.states) - 1.0))
        i = min(int(k), len(self.states) - 2)
        a = k - i
        return (1.0 - a) * self.states[i] + a * self.states[i + 1]
