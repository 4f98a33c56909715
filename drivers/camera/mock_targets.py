"""`mock://targets`: a PTZ camera of a room watching people walk, rendered through its head's current pan, tilt and
zoom. Deterministic by seed and time.

* The room is `camnet.world.rooms`' (ucr3: three heads 5 m up around a 12 m × 12 m floor, on 45° wedge mounts so a
  VISCA head's -30..+90° of tilt sees the floor; `ucr3_ptz_models`); the people are its
  `Walkers`, each carrying a glowing marker (a diffused LED, `marker_radius_m`, at `marker_height_m`) of its own
  colour, six colours 60° apart, repeating beyond six people.
* The view follows a head: `follow(reading)` takes a function that returns the head's `HeadReading` (pan and tilt
  in degrees, +pan right, +tilt up, and zoom in the profile's raw units), called once per frame at its capture.
  `emulator_head` reads a VISCA emulator's state, `driver_head` a real head's position and zoom inquiries, so the
  loop detector → tracker → controller → VISCA → head → camera closes with the head's real motion time. Without a
  head the view rests on the floor's middle at the widest zoom.
* The image: a ray-cast floor (1 m checker squares, darker beyond the tracked area), walls above the horizon, the
  markers as discs through a Gaussian PSF with a bloom halo (the wand mock's `splat`), Gaussian sensor noise.
  With `bodies=true` each walker is also drawn as a person 1.7 m tall (`BODY_*`: head, torso, arms and legs as
  world points across the line of sight, projected through the camera, so they shrink with distance, grow with
  zoom and foreshorten under a tilted head), far to near so that nearer people hide farther ones; the marker
  sits on the head. `Frame.truth` is a `TargetTruth`; `Frame.meta["head"]` the reading the frame was rendered at.

Not rendered: motion blur of a moving head, walking people's leg swing (the figures stand).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from camnet.drivers.camera.base import Frame
from camnet.drivers.camera.mock import PacedMockCamera, splat
from camnet.drivers.camera.url import MockTargetsSettings

from camnet.geometry.camera import PinholeCamera
from camnet.vision.colours import MARKER_COLOURS, parse_colour

_NOISE_PAD = 64
# A standing person (m): (height above the floor, offset across the line of sight) of each part's ends, and each
# part's width. Shirts take the walker's marker colour, pale; trousers and skin are the same for all.
BODY_HEAD = (1.60, 0.11)  # centre height, radius
BODY_TOP_M = BODY_HEAD[0] + BODY_HEAD[1]  # the figure's height
BODY_TORSO = ((1.46, 0.20), (0.92, 0.16))  # shoulders and hips: height, half-width
BODY_ARMS = ((1.42, 0.24), (0.86, 0.28), 0.08)  # shoulder, hand, thickness
BODY_LEGS = ((0.92, 0.09), (0.04, 0.12), 0.13)  # hip, foot, thickness
SKIN_BGR, TROUSERS_BGR = (120.0, 150.0, 190.0), (55.0, 45.0, 40.0)


class HeadReading(NamedTuple):
    pan_deg: float  # +pan turns the view right
    tilt_deg: float  # +tilt turns the view up
    zoom_units: float  # the profile's raw zoom position


def emulator_head(emulator) -> Callable[[], HeadReading]:
    """The head of a `ViscaEmulator` (or the state dict of a `ViscaCameraModel` via its `state()`)."""

    def read() -> HeadReading:
        st = emulator.state()
        return HeadReading(float(st["pan_deg"]), float(st["tilt_deg"]), float(st["zoom_units"]))

    return read


def driver_head(ptz) -> Callable[[], HeadReading]:
    """A head read through its driver (`ViscaPtz`): a position and a zoom inquiry per frame."""

    def read() -> HeadReading:
        p = ptz.position()
        return HeadReading(float(p.pan_deg), float(p.tilt_deg), float(ptz.zoom_units()))

    return read


@dataclass(frozen=True)
class TargetTruth:
    """Ground truth of one frame. Index i is walker i (`MockTargetCamera.walkers`)."""

    p_world: np.ndarray  # (N, 3) the markers' centres, world (m)
    uv: np.ndarray  # (N, 2) their projections (pixels), NaN where not visible
    visible: np.ndarray  # (N,) bool: in front of the camera and inside the image
    colour: np.ndarray  # (N,) index into camnet.vision.colours.MARKER_COLOURS
    radius_px: np.ndarray  # (N,) rendered marker radius
    foot_uv: np.ndarray  # (N, 2) the floor point under each walker (pixels), NaN where it is not in the image
    body_height_px: np.ndarray  # (N,) the figure's height in the image (0 behind the camera)
    body_in_frame: np.ndarray  # (N,) bool: the figure's feet and the top of its head are both in the image
    head: HeadReading
    focal_px: float
    T_world_cam: np.ndarray


class MockTargetCamera(PacedMockCamera):
    def __init__(self, settings: MockTargetsSettings, url: str = "") -> None:
        from camnet.drivers.ptz.profiles import load_profile

        from camnet.world.rooms import UCR3_FLOOR_M, Walkers, ucr3_ptz_models

        super().__init__()
        self.settings = s = settings
        self.url = url
        self.camera_id = str(s.camera)
        self.profile = load_profile(s.profile)
        middle = np.full(2, 0.5 * sum(UCR3_FLOOR_M))
        zoom = self.profile.zoom
        self.model = ucr3_ptz_models(lambda z: zoom.focal_px(z, s.width), s.width, s.height)[s.camera]
        self.floor_m = UCR3_FLOOR_M
        self.walkers = Walkers(s.targets, s.duration_s, s.seed, s.walk, s.speed)
        self.colours = [parse_colour(MARKER_COLOURS[i % len(MARKER_COLOURS)]) for i in range(s.targets)]
        self.fps = float(s.fps)
        span = s.duration_s - s.t0
        self.frame_count = s.frames if s.frames is not None else max(int(math.ceil(span * self.fps - 1e-9)), 0)
        pan, tilt = self.model.look_at(np.r_[middle, 0.0])
        self._rest = HeadReading(math.degrees(pan), math.degrees(tilt), float(zoom.min_units))
        self._head: Callable[[], HeadReading] | None = None
        self._bg_key: HeadReading | None = None
        self._bg: np.ndarray | None = None
        self._noise: np.ndarray | None = None
        self._pace(self.frame_count)

    # -- the head ---------------------------------------------------------------------------------
    def follow(self, reading: Callable[[], HeadReading] | None) -> None:
        """Render through the head `reading()` reports at each frame (None: rest on the floor's middle)."""
        self._head = reading

    def head(self) -> HeadReading:
        return self._head() if self._head is not None else self._rest

    def camera(self, head: HeadReading) -> PinholeCamera:
        return self.model.camera(head.zoom_units)

    def T_world_cam(self, head: HeadReading) -> np.ndarray:
        return self.model.T_world_cam(math.radians(head.pan_deg), math.radians(head.tilt_deg))

    @property
    def resolution(self) -> tuple[int, int]:
        return (self.settings.width, self.settings.height)

    # -- rendering --------------------------------------------------------------------------------
    def markers_at(self, t_s: float) -> np.ndarray:
        """The markers' centres (N, 3) at room time t_s."""
        x = self.walkers.at(t_s)
        return np.column_stack([x[:, 0], x[:, 1], np.full(len(x), self.settings.marker_height_m)])

    def _background(self, head: HeadReading) -> np.ndarray:
        """The room through `head`: floor checker, the area beyond the floor darker, walls above the horizon."""
        if self._bg is not None and self._bg_key == head:
            return self._bg
        s = self.settings
        cam = self.camera(head)
        T = self.T_world_cam(head)
        u, v = np.meshgrid(np.arange(s.width, dtype=np.float32), np.arange(s.height, dtype=np.float32))
        rays = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones_like(u)], axis=-1)
        d = rays @ T[:3, :3].T.astype(np.float32)  # world directions
        c = T[:3, 3].astype(np.float32)
        down = d[..., 2] < -1e-4
        t = np.where(down, -c[2] / np.where(down, d[..., 2], -1.0), 0.0)
        x, y = c[0] + t * d[..., 0], c[1] + t * d[..., 1]
        lo, hi = self.floor_m
        inside = (x >= lo) & (x <= hi) & (y >= lo) & (y <= hi)
        checker = (np.floor(x) + np.floor(y)) % 2
        grey = np.where(inside, 70.0 + 25.0 * checker, 45.0 + 8.0 * checker)
        wall = 55.0 + 30.0 * np.clip(d[..., 2] / np.linalg.norm(d, axis=-1), 0.0, 1.0)
        img = np.where(down, grey, wall).astype(np.float32)
        self._bg = np.repeat(img[..., None], 3, axis=2) * np.array([1.0, 0.97, 0.92], np.float32)
        self._bg_key = head
        return self._bg

    def _noise_bank(self) -> np.ndarray:
        if self._noise is None:
            s = self.settings
            rng = np.random.default_rng([s.seed, 19, s.camera])
            self._noise = (rng.standard_normal((s.height + _NOISE_PAD, s.width + _NOISE_PAD, 3), dtype=np.float32)
                           * np.float32(s.noise))
        return self._noise

    def render_at(self, t_s: float, head: HeadReading) -> tuple[np.ndarray, TargetTruth]:
        """The view at room time t_s through `head`: BGR uint8 image and its truth."""
        import cv2

        s = self.settings
        img = self._background(head).copy()
        cam = self.camera(head)
        T = self.T_world_cam(head)
        P = self.markers_at(t_s)
        p_cam = (P - T[:3, 3]) @ T[:3, :3]
        z = p_cam[:, 2]
        safe = np.where(z[:, None] > 1e-6, p_cam, np.array([0.0, 0.0, 1.0]))
        uv = cam.project(safe) if len(P) else np.zeros((0, 2))
        radius = np.maximum(s.marker_radius_m * cam.fx / np.maximum(z, 1e-3), 0.7)
        visible = (z > 0.05) & cam.in_image(uv) if len(P) else np.zeros(0, bool)
        foot = np.column_stack([P[:, :2], np.zeros(len(P))])
        foot_uv, foot_z = self.project_world(cam, T, foot)
        foot_seen = (foot_z > 0.05) & cam.in_image(foot_uv) if len(P) else np.zeros(0, bool)
        head_uv, head_z = self.project_world(cam, T, np.column_stack([P[:, :2], np.full(len(P), BODY_TOP_M)]))
        body_in_frame = foot_seen & (head_z > 0.05) & cam.in_image(head_uv) if len(P) else np.zeros(0, bool)
        body_px = np.where(foot_z > 0.05, np.linalg.norm(head_uv - foot_uv, axis=1), 0.0)
        for i in np.argsort(-z):  # far to near: a nearer person and marker over a farther one's
            if s.bodies and foot_z[i] > 0.3:
                self._draw_body(img, cam, T, P[i], i)
            if visible[i]:
                splat(img, uv[i:i + 1], float(radius[i]), self.colours[i].emission_bgr, 700.0, 110.0,
                      max(1.0, 1.2 * float(radius[i])))
        if s.noise > 0:
            rng = np.random.default_rng([s.seed, 23, s.camera, int(round(t_s * 1e6)) & 0x7FFFFFFFFFFF])
            dy, dx = (int(q) for q in rng.integers(0, _NOISE_PAD, 2))
            img += self._noise_bank()[dy:dy + s.height, dx:dx + s.width]
        np.maximum(img, 0.0, out=img)
        truth = TargetTruth(P, np.where(visible[:, None], uv, np.nan), visible,
                            np.arange(len(P)) % len(MARKER_COLOURS), radius,
                            np.where(foot_seen[:, None], foot_uv, np.nan), body_px, body_in_frame, head,
                            float(cam.fx), T)
        return cv2.convertScaleAbs(img), truth

    @staticmethod
    def project_world(cam: PinholeCamera, T: np.ndarray, p_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (N, 2) and depths (N,) of world points; points behind the camera get the centre's pixel."""
        p_cam = (np.asarray(p_world, float).reshape(-1, 3) - T[:3, 3]) @ T[:3, :3]
        z = p_cam[:, 2]
        safe = np.where(z[:, None] > 1e-6, p_cam, np.array([0.0, 0.0, 1.0]))
        return (cam.project(safe) if len(z) else np.zeros((0, 2))), z

    def _draw_body(self, img: np.ndarray, cam: PinholeCamera, T: np.ndarray, p_marker: np.ndarray, i: int) -> None:
        """Walker i as a standing figure: every part's ends are world points across the line of sight."""
        import cv2

        base = np.array([p_marker[0], p_marker[1], 0.0])
        sight = base[:2] - T[:2, 3]
        n = np.linalg.norm(sight)
        across = np.array([-sight[1], sight[0], 0.0]) / n if n > 1e-6 else np.array([1.0, 0.0, 0.0])

        def at(height_m: float, offset_m: float) -> np.ndarray:
            return base + np.array([0.0, 0.0, height_m]) + offset_m * across

        def px(points) -> tuple[np.ndarray, np.ndarray]:
            return self.project_world(cam, T, np.array(points))

        def width_px(width_m: float, z: float) -> int:
            return max(1, int(round(width_m * cam.fx / max(z, 1e-3))))

        shirt = tuple(60.0 + 120.0 * np.asarray(self.colours[i].emission_bgr, float))

        def limbs(part, colour) -> None:
            (top_m, top_off), (end_m, end_off), thick_m = part
            for side in (-1.0, 1.0):
                uv, z = px([at(top_m, side * top_off), at(end_m, side * end_off)])
                if np.all(z > 0.05):
                    ends = np.round(uv).astype(int)
                    cv2.line(img, tuple(ends[0]), tuple(ends[1]), colour, width_px(thick_m, float(z.mean())),
                             cv2.LINE_AA)

        limbs(BODY_LEGS, TROUSERS_BGR)
        (shoulder_m, shoulder_off), (hip_m, hip_off) = BODY_TORSO
        uv, z = px([at(shoulder_m, -shoulder_off), at(shoulder_m, shoulder_off), at(hip_m, hip_off),
                    at(hip_m, -hip_off)])
        if np.all(z > 0.05):
            cv2.fillConvexPoly(img, np.round(uv).astype(np.int32), shirt, cv2.LINE_AA)
        limbs(BODY_ARMS, shirt)
        head_m, head_r = BODY_HEAD
        uv, z = px([at(head_m, 0.0)])
        if z[0] > 0.05:
            cv2.circle(img, tuple(np.round(uv[0]).astype(int)), width_px(head_r, float(z[0])), SKIN_BGR, -1,
                       cv2.LINE_AA)

    # -- CameraSource -----------------------------------------------------------------------------
    def read(self, timeout_s: float = 2.0) -> Frame | None:
        k = self._next_frame(timeout_s)
        if k is None:
            return None
        head = self.head()  # where the head is at the capture
        image, truth = self.render_at(self.time_of(k), head)
        self._account(k)
        return Frame(image, int(round(self.time_of(k) * 1e9)), k, clock="scenario", truth=truth,
                     meta={"camera_id": self.camera_id, "head": head})
