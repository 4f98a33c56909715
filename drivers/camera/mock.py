"""`mock://` cameras: synthetic worlds rendered as a real camera would see them. Deterministic by seed and time.

* `mock://wand?...` renders a scenario camera's view of the LED wand (camnet.world.scenarios): each LED is a
  small disc of its diffuser's size, saturated in its colour's channel, with a Gaussian bloom halo; motion
  blur integrates the wand's continuous trajectory over the exposure; the background has smooth texture,
  coloured clutter (kept below value 150, as with a short LED exposure) and other bright lights (white or
  off-colour lamps and optionally small lights of the LEDs' own colours); sensor noise is Gaussian.
  `Frame.t_capture_ns` is the middle of the exposure on the scenario clock; `Frame.truth` is a `LedTruth`
  with the true (distorted) projections at that time. With `bump_at_s=` the camera is bumped at that instant
  (camnet/world/bump.py): frames from then on see the world from the moved pose (`pose_at(t)`, the ground
  truth); the background is drawn in image space and does not move with it (the detector sees only the LEDs).
* `mock://board?...` renders a chessboard or ChArUco board at random poses through a known, distorted
  camera (`MockBoardCamera.true_camera`) for intrinsics calibration tests.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from dataclasses import dataclass

import numpy as np
from camnet.drivers.camera.base import CameraSource, Frame
from camnet.drivers.camera.url import MockBoardSettings, MockWandSettings

from camnet.errors import InputError
from camnet.geometry.camera import PinholeCamera
from camnet.vision.colours import LedColour, hue_distance_deg, parse_colour
from camnet.world.bump import Bump

_CLUTTER_MAX_VALUE = 150.0
_NOISE_PAD = 64


@dataclass(frozen=True)
class LedTruth:
    """Ground truth of one mock frame. Index 0 is LED 1, index 1 is LED 2."""

    uv: np.ndarray  # (2, 2) true distorted pixel of each LED centre at t_capture (mid-exposure)
    in_image: np.ndarray  # (2,) bool: in front of the camera and inside the image
    occluded: np.ndarray  # (2,) bool: hidden on purpose (occlusion=)
    radius_px: np.ndarray  # (2,) rendered diffuser radius
    blur_px: np.ndarray  # (2,) length of the motion streak over the exposure
    glare: np.ndarray  # (2,) bool: the LED overlaps another light's glow (value > 160 within r + 3 px)
    # render=physical only (empty / False otherwise):
    # the LED's core does not read as its colour (clipped to white, or a neighbouring hue after the colour matrix)
    core_lost: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(2, bool))
    glint_uv: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))  # (k, 2), NaN when not shown
    glint_led: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, int))  # the LED index each mirrors

    @property
    def visible(self) -> np.ndarray:
        return self.in_image & ~self.occluded

    @property
    def clear(self) -> np.ndarray:
        """Visible and not lost in another light's glare: what a detector can be asked to find."""
        return self.visible & ~self.glare

    @property
    def separation_px(self) -> float:
        return float(np.linalg.norm(self.uv[0] - self.uv[1]))


def scale_camera(cam: PinholeCamera, width: int, height: int) -> PinholeCamera:
    """The same lens on a sensor resampled to width × height (pixel-centre convention kept)."""
    sx, sy = width / cam.width, height / cam.height
    return PinholeCamera(width, height, cam.fx * sx, cam.fy * sy, (cam.cx + 0.5) * sx - 0.5,
                         (cam.cy + 0.5) * sy - 0.5, cam.dist)


def splat(img: np.ndarray, centres_px: np.ndarray, radius_px: float, colour_bgr, amplitude: float,
          bloom_amplitude: float, bloom_sigma_px: float, psf_sigma_px: float = 0.8) -> None:
    """Add a glowing disc seen through a Gaussian lens PSF, plus a bloom halo, averaged over `centres_px`
    (n, 2) sub-exposure positions, into float image `img` (before clipping, as light adds on a sensor)."""
    from scipy.special import erfc

    h, w = img.shape[:2]
    reach = radius_px + 3.5 * max(bloom_sigma_px, psf_sigma_px) + 1.5
    x0 = max(int(math.floor(centres_px[:, 0].min() - reach)), 0)
    x1 = min(int(math.ceil(centres_px[:, 0].max() + reach)) + 1, w)
    y0 = max(int(math.floor(centres_px[:, 1].min() - reach)), 0)
    y1 = min(int(math.ceil(centres_px[:, 1].max() + reach)) + 1, h)
    if x1 <= x0 or y1 <= y0:
        return
    xs = np.arange(x0, x1, dtype=np.float32)
    ys = np.arange(y0, y1, dtype=np.float32)
    prof = np.zeros((y1 - y0, x1 - x0), np.float32)
    inv2s2 = 1.0 / (2.0 * bloom_sigma_px**2) if bloom_sigma_px > 0 else 0.0
    for cx, cy in centres_px:
        d2 = (xs[None, :] - cx) ** 2 + (ys[:, None] - cy) ** 2
        d = np.sqrt(d2)
        # disc ⊗ Gaussian PSF: the rim is an error-function edge (exact for r ≫ σ, symmetric always)
        if psf_sigma_px > 0:
            prof += amplitude * 0.5 * erfc((d - radius_px) / (math.sqrt(2.0) * psf_sigma_px))
        else:
            prof += amplitude * np.clip(radius_px + 0.5 - d, 0.0, 1.0)
        if bloom_amplitude > 0:
            prof += bloom_amplitude * np.exp(-d2 * inv2s2)
    prof /= len(centres_px)
    img[y0:y1, x0:x1] += prof[:, :, None] * np.asarray(colour_bgr, np.float32)[None, None, :]


class DevicePlug:
    """A mock camera's device boundary (`device=`, `stall_while=`): unplugged while the `device` file is missing
    (opening and reading raise DeviceError, as a V4L2 node that vanished does), silent while the `stall_while` file
    exists (a read waits its timeout and raises CaptureTimeoutError, as a hung camera's does)."""

    def __init__(self, device: str | None, stall_while: str | None) -> None:
        self.device, self.stall_while = device, stall_while
        self.check_present()

    def check_present(self) -> None:
        import os

        from camnet.errors import DeviceError

        if self.device is not None and not os.path.exists(self.device):
            raise DeviceError(f"mock camera unplugged (no {self.device})")

    def check(self, timeout_s: float) -> None:
        """Before a read: DeviceError while unplugged; CaptureTimeoutError after timeout_s while stalled."""
        import os

        from camnet.errors import CaptureTimeoutError

        self.check_present()
        if self.stall_while is None or not os.path.exists(self.stall_while):
            return
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end and os.path.exists(self.stall_while):
            time.sleep(min(0.05, max(0.0, t_end - time.monotonic())))
        raise CaptureTimeoutError(f"mock camera stalled: no frame within {timeout_s:.1f} s")


class FramePacer:
    """The frame indices 0 … count−1 of a mock stream at `fps`; with `realtime`, paced on the wall clock, and a
    reader that fell behind skips to the frame due now (the source's sequence gap counts the skipped as dropped).
    With `t0_unix_s` frame k is due when the Unix time reaches t0_unix_s + k/fps (a stream on a shared clock: its
    capture stamps are the clock's), else k/fps after the first read."""

    def __init__(self, count: int, fps: float, realtime: bool, t0_unix_s: float | None = None) -> None:
        self.count, self.fps, self.realtime = count, fps, realtime
        self._next = 0
        self._start = t0_unix_s
        self._clock = time.time if t0_unix_s is not None else time.monotonic

    def next(self) -> int | None:
        """The next frame's index (after waiting for it, in real time), or None at the stream's end."""
        if self._next >= self.count:
            return None
        if self.realtime:
            now = self._clock()
            if self._start is None:
                self._start = now
            due = self._start + self._next / self.fps
            if now > due + 1.0 / self.fps:  # fell behind: skip to the frame that is due now
                self._next = min(int((now - self._start) * self.fps), self.count - 1)
            else:
                time.sleep(max(0.0, due - now))
        k = self._next
        self._next += 1
        return k


class PacedMockCamera(CameraSource):
    """A mock camera whose frame k is captured at t0 + k/fps of its scene's time, paced by a FramePacer and behind
    a DevicePlug (the URL's `fps`, `t0`, `realtime`, `epoch`, `device`, `stall_while`); subclasses render frame k."""

    settings: object
    fps: float

    def _pace(self, count: int) -> None:
        """Frames 0 … count−1 at self.fps, on the shared clock from `epoch` when the URL gives one."""
        s = self.settings
        self._pacer = FramePacer(count, self.fps, s.realtime, None if s.epoch is None else s.epoch + s.t0)
        self._plug = DevicePlug(s.device, s.stall_while)

    @property
    def nominal_fps(self) -> float:
        return self.fps

    def time_of(self, k: int) -> float:
        return self.settings.t0 + k / self.fps

    def _next_frame(self, timeout_s: float) -> int | None:
        """The next frame's index once it is due (None at the stream's end); DeviceError while unplugged,
        CaptureTimeoutError after timeout_s while stalled."""
        self._plug.check(timeout_s)
        return self._pacer.next()


@functools.lru_cache(maxsize=4)
def _scenario(name: str, seed: int):
    # building a scenario's trajectory takes seconds; cameras of one scenario share it (read-only)
    from camnet.world.scenarios import build_scenario

    return build_scenario(name, seed)


class MockWandCamera(PacedMockCamera):
    def __init__(self, settings: MockWandSettings, url: str = "") -> None:
        super().__init__()
        self.settings = s = settings
        self.url = url
        self.scenario = _scenario(s.scenario, s.seed)
        if s.camera not in self.scenario.intrinsics:
            raise InputError(f"camera {s.camera!r} is not in scenario {s.scenario!r} (cameras "
                             f"{', '.join(self.scenario.camera_ids)})", where=url or "mock://wand camera=")
        self.camera_id = s.camera
        self.cam_index = self.scenario.camera_ids.index(s.camera)
        cam = self.scenario.intrinsics[s.camera]
        self.camera = scale_camera(cam, s.width, s.height) if s.width else cam
        self.T_world_cam_before = self.scenario.T_world_cam[s.camera]
        self.bump = None if s.bump_at_s is None else Bump(
            s.camera, s.bump_at_s, s.bump_deg, s.bump_axis, (s.bump_dx_m, s.bump_dy_m, s.bump_dz_m))
        self.T_world_cam = self.T_world_cam_before
        self.fps = float(s.fps or self.scenario.config.rate_hz)
        end_s = self.scenario.config.duration_s if s.end_s is None else min(s.end_s, self.scenario.config.duration_s)
        span = end_s - s.t0
        # the frames at t0 + k/fps before the end (1e-9: span·fps of a whole count of frames lands either side)
        self.frame_count = s.frames if s.frames is not None else max(int(math.ceil(span * self.fps - 1e-9)), 0)
        self.led_colours: tuple[LedColour, LedColour] = (parse_colour(s.led1, where=f"{url} led1"),
                                                         parse_colour(s.led2, where=f"{url} led2"))
        self._bg: np.ndarray | None = None
        self._noise: np.ndarray | None = None
        self._physical = None  # mock_physical.PhysicalScene, built on first use
        self._pace(self.frame_count)

    @property
    def resolution(self) -> tuple[int, int]:
        return (self.camera.width, self.camera.height)

    # -- projection ---------------------------------------------------------------------------
    def pose_at(self, t_s: float) -> np.ndarray:
        """T_world_cam at scenario time t_s (the moved pose from the bump on)."""
        return self.T_world_cam_before if self.bump is None else self.bump.pose_at(self.T_world_cam_before, t_s)

    def project(self, p_world: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Distorted pixels, visibility and depth (m) of world points in this (possibly rescaled) camera."""
        T = self.T_world_cam
        p_cam = (np.asarray(p_world) - T[:3, 3]) @ T[:3, :3]
        z = p_cam[..., 2]
        safe = np.where(z[..., None] > 1e-6, p_cam, np.array([0.0, 0.0, 1.0]))
        uv = self.camera.project(safe)
        ideal = self.camera.normalized_to_pixel(safe[..., :2] / safe[..., 2:3])
        vis = (z > 0.05) & self.camera.in_image(uv) & self.camera.in_image(ideal, margin_px=-0.25 * self.camera.width)
        return uv, vis, z

    # -- rendering ----------------------------------------------------------------------------
    def _background(self) -> np.ndarray:
        if self._bg is not None:
            return self._bg
        import cv2

        s = self.settings
        w, h = self.camera.width, self.camera.height
        rng = np.random.default_rng([s.seed, 7, self.cam_index, w, h])
        img = np.empty((h, w, 3), np.float32)
        img[:] = rng.uniform(30, 70, 3).astype(np.float32)
        if s.clutter > 0:
            coarse = rng.uniform(-1, 1, (h // 40 + 2, w // 40 + 2, 3)).astype(np.float32)
            img += 25 * s.clutter * cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
            scale = math.hypot(w, h) / 1468.0
            for _ in range(int(60 * s.clutter)):
                colour = tuple(float(c) for c in rng.uniform(10, _CLUTTER_MAX_VALUE, 3))
                cx, cy = int(rng.uniform(0, w)), int(rng.uniform(0, h))
                a, b = (int(v) for v in rng.uniform(3, 90, 2) * scale)
                if rng.random() < 0.5:
                    cv2.rectangle(img, (cx - a, cy - b), (cx + a, cy + b), colour, -1, cv2.LINE_AA)
                elif rng.random() < 0.7:
                    cv2.ellipse(img, (cx, cy), (a, b), float(rng.uniform(0, 180)), 0, 360, colour, -1,
                                cv2.LINE_AA)
                else:  # thin edges: cables, frames
                    cv2.line(img, (cx - a, cy - b), (cx + a, cy + b), colour, max(1, int(rng.integers(1, 4))),
                             cv2.LINE_AA)
            img = cv2.GaussianBlur(img, (0, 0), 0.7)
            np.clip(img, 12.0, _CLUTTER_MAX_VALUE, out=img)
        led_hues = [c.hue_deg for c in self.led_colours]
        for i in range(s.lights):  # lamps, windows' glints, screens: white or clearly off-colour
            u, v = rng.uniform(0, w), rng.uniform(0, h)
            radius = float(rng.uniform(1.0, 12.0))
            if i % 3 == 2:
                for _ in range(50):
                    hue = float(rng.uniform(0, 360))
                    if min(hue_distance_deg(hue, lh) for lh in led_hues) > 60:
                        break
                colour = LedColour("lamp", hue).emission_bgr
            else:
                colour = (1.0, 1.0, 1.0)
            splat(img, np.array([[u, v]]), radius, colour, float(rng.uniform(400, 800)),
                  float(rng.uniform(40, 160)) * s.bloom, 1.0 + 0.6 * radius)
        for i in range(s.same_colour_lights):  # indicator LEDs of the wand's own colours: ambiguous by colour
            u, v = rng.uniform(0, w), rng.uniform(0, h)
            splat(img, np.array([[u, v]]), float(rng.uniform(0.8, 2.5)), self.led_colours[i % 2].emission_bgr,
                  600.0, 120.0 * s.bloom, 1.8)
        self._bg = img
        return img

    def _noise_bank(self) -> np.ndarray:
        if self._noise is None:
            s = self.settings
            rng = np.random.default_rng([s.seed, 9, self.cam_index])
            h, w = self.camera.height, self.camera.width
            self._noise = (rng.standard_normal((h + _NOISE_PAD, w + _NOISE_PAD, 3), dtype=np.float32)
                           * np.float32(s.noise))
        return self._noise

    def render(self, k: int) -> tuple[np.ndarray, LedTruth]:
        """Frame k (time t0 + k / fps, the middle of the exposure): BGR uint8 image and its truth."""
        return self.render_at(self.time_of(k))

    def render_at(self, t_mid: float) -> tuple[np.ndarray, LedTruth]:
        """The view at scenario time t_mid (the middle of the exposure), deterministic by seed and time."""
        import cv2

        s = self.settings
        self.T_world_cam = self.pose_at(t_mid)  # a bump is instantaneous: one pose for the whole exposure
        if s.render == "physical":
            return self._render_physical(t_mid)
        bg = self._background()
        h, w = bg.shape[:2]
        # keyed by time (µs), not frame index: the same instant renders the same at any fps
        rng = np.random.default_rng([s.seed, 11, self.cam_index, int(round(t_mid * 1e6)) & 0x7FFFFFFFFFFF])
        if s.noise > 0:
            dy, dx = (int(v) for v in rng.integers(0, _NOISE_PAD, 2))
            img = cv2.add(bg, self._noise_bank()[dy:dy + h, dx:dx + w])
        else:
            img = bg.copy()
        occluded = rng.random(2) < s.occlusion
        P1, P2 = self.scenario.wand_at(t_mid)
        uv_mid, vis_mid, z_mid = self.project(np.stack([P1, P2]))
        exp_s = s.exposure * 1e-6
        # sub-exposure samples: enough that consecutive samples are < 0.25 px apart
        probe = np.stack(self.scenario.wand_at(np.array([t_mid - exp_s / 2, t_mid + exp_s / 2])), axis=0)
        uv_probe, _, _ = self.project(probe)
        blur = np.linalg.norm(uv_probe[:, 1] - uv_probe[:, 0], axis=1)
        n_sub = int(np.clip(math.ceil(float(blur.max()) / 0.25) + 1, 1, 64)) if exp_s > 0 else 1
        ts = t_mid + exp_s * (np.arange(n_sub) + 0.5 - n_sub / 2) / n_sub if n_sub > 1 else np.array([t_mid])
        Ps = np.stack(self.scenario.wand_at(ts), axis=0)  # (2, n_sub, 3)
        uv_sub, vis_sub, _ = self.project(Ps)
        radius = np.maximum(s.led_radius_m * self.camera.fx / np.maximum(z_mid, 1e-3), 0.7)
        for i in range(2):
            if occluded[i] or not vis_mid[i] or not vis_sub[i].any():
                continue
            splat(img, uv_sub[i][vis_sub[i]], float(radius[i]), self.led_colours[i].emission_bgr, 700.0,
                  130.0 * s.bloom, max(1.0, 1.2 * float(radius[i])), s.psf)
        out = cv2.convertScaleAbs(img)  # rounds and saturates to 0..255 (all values are ≥ 0)
        glare = np.zeros(2, bool)
        for i in range(2):
            if vis_mid[i]:
                r = int(math.ceil(radius[i] + 3 + blur[i] / 2))
                u, v = int(round(uv_mid[i, 0])), int(round(uv_mid[i, 1]))
                win = bg[max(v - r, 0):v + r + 1, max(u - r, 0):u + r + 1]
                glare[i] = win.size > 0 and float(win.max()) > 160.0  # clutter stays ≤ 150: this is a light
        truth = LedTruth(uv=np.where(vis_mid[:, None], uv_mid, np.nan), in_image=vis_mid, occluded=occluded,
                         radius_px=radius, blur_px=blur, glare=glare)
        return out, truth

    def _render_physical(self, t_mid: float) -> tuple[np.ndarray, LedTruth]:
        """render=physical: drivers/camera/mock_physical.py (sensor, optics and room distractors)."""
        from camnet.drivers.camera.mock_physical import PhysicalScene

        s = self.settings
        if self._physical is None:
            self._physical = PhysicalScene(s, self.camera.width, self.camera.height, self.cam_index,
                                           (self.led_colours[0].hue_deg, self.led_colours[1].hue_deg), s.psf)
        sc = self._physical
        exp_ms = sc.exposure_ms
        key = int(round(t_mid * 1e6)) & 0x7FFFFFFFFFFF
        rng = np.random.default_rng([s.seed, 11, self.cam_index, key])
        occluded = rng.random(2) < s.occlusion
        raw = sc.room * np.float32(exp_ms)
        if sc.static_emit.any():
            raw += sc.static_emit * np.float32(exp_ms)
        sc.dynamic(raw, t_mid)
        # sub-exposure samples over the exposure and (rolling shutter) the readout: < 0.25 px and < E/8 apart
        exp_s, ro_s = exp_ms * 1e-3, s.rolling_shutter_us * 1e-6
        span = exp_s + ro_s
        probe = np.stack(self.scenario.wand_at(np.array([t_mid - span / 2, t_mid + span / 2])), axis=0)
        uv_probe, _, _ = self.project(probe)
        travel = float(np.nan_to_num(np.linalg.norm(uv_probe[:, 1] - uv_probe[:, 0], axis=1), nan=0.0).max())
        n_sub = math.ceil(travel / 0.25) + 1
        if ro_s > 0:
            n_sub = max(n_sub, math.ceil(8 * span / max(exp_s, 1e-6)))
        n_sub = int(np.clip(n_sub, 1, 4000)) if span > 0 else 1
        ts = t_mid - span / 2 + span * (np.arange(n_sub) + 0.5) / n_sub if n_sub > 1 else np.array([t_mid])
        Ps = np.stack(self.scenario.wand_at(ts), axis=0)  # (2, n_sub, 3)
        uv_sub, vis_sub, z_sub = self.project(Ps)
        # truth: the centre when its own row is mid-exposed (the frame's time under a global shutter)
        t_led = np.full(2, t_mid)
        for _ in range(4):
            P = np.stack([self.scenario.wand_at(t_led[i])[i] for i in range(2)])
            uv_mid, vis_mid, z_mid = self.project(P)
            t_led = t_mid + sc.row_time_offset_s(np.nan_to_num(uv_mid[:, 1], nan=self.camera.height / 2))
        radius = np.maximum(s.led_radius_m * self.camera.fx / np.maximum(z_mid, 1e-3), 0.7)
        level = s.led_level * (0.8 + 0.2 * np.sin(2 * math.pi * t_mid / 2.9 + np.array([0.0, 1.7])))
        for i in range(2):
            if occluded[i] or not vis_mid[i] or not vis_sub[i].any():
                continue
            sel = vis_sub[i]
            sc.splat_source(raw, uv_sub[i][sel], ts[sel], t_mid, float(radius[i]), sc.led_bgr[i], float(level[i]))
        glint_uv = np.full((len(sc.glints), 2), np.nan)
        for j, g in enumerate(sc.glints):
            i = g.led
            front = z_sub[i] > 0.05
            if not front.any():
                continue
            gs = g.position(uv_sub[i][front])
            g_mid = g.position(uv_mid[i]) if z_mid[i] > 0.05 else gs[len(gs) // 2]
            if not g.inside(g_mid):
                continue
            glint_uv[j] = g_mid
            sc.splat_source(raw, gs, ts[front], t_mid, 0.0, sc.led_bgr[i], float(level[i] * g.gain),
                            elongated=(g.sigma_long_px, g.sigma_short_px, g.angle_rad), box=g.box)
        out = sc.sensor(raw, t_mid, key)
        blur = np.linalg.norm(uv_probe[:, 1] - uv_probe[:, 0], axis=1) * (exp_s / span if span > 0 else 0.0)
        glare = np.zeros(2, bool)
        for i in range(2):
            if vis_mid[i] and sc.static_emit.any():
                r = int(math.ceil(radius[i] + 3 + blur[i] / 2))
                u, v = int(round(uv_mid[i, 0])), int(round(uv_mid[i, 1]))
                win = sc.static_emit[max(v - r, 0):v + r + 1, max(u - r, 0):u + r + 1]
                glare[i] = win.size > 0 and float(win.max()) * exp_ms > 0.3  # another light's glow
        core_lost = vis_mid & np.array([sc.core_colour_lost(i, float(level[i])) for i in range(2)])
        truth = LedTruth(uv=np.where(vis_mid[:, None], uv_mid, np.nan), in_image=vis_mid, occluded=occluded,
                         radius_px=radius, blur_px=blur, glare=glare, core_lost=core_lost, glint_uv=glint_uv,
                         glint_led=np.array([g.led for g in sc.glints], int))
        return out, truth

    # -- CameraSource ----------------------------------------------------------------------------
    def read(self, timeout_s: float = 2.0) -> Frame | None:
        k = self._next_frame(timeout_s)
        if k is None:
            return None
        image, truth = self.render(k)
        self._account(k)
        return Frame(image, int(round(self.time_of(k) * 1e9)), k, clock="scenario", truth=truth,
                     meta={"camera_id": self.camera_id})


class MockBoardCamera(CameraSource):
    """A calibration board at random poses through `true_camera` (fy = fx, principal point near the centre)."""

    def __init__(self, settings: MockBoardSettings, url: str = "") -> None:
        super().__init__()
        import cv2

        self.settings = s = settings
        self.url = url
        w, h = s.width, s.height
        self.true_camera = PinholeCamera(w, h, s.fx, s.fx, (w - 1) / 2 + 3.0, (h - 1) / 2 - 2.0,
                                         (s.k1, s.k2, 0.0, 0.0, 0.0))
        self._ppsq = 40  # texture pixels per board square
        if s.pattern == "chessboard":
            nx, ny = s.cols + 1, s.rows + 1  # squares
            tex = np.zeros((ny * self._ppsq, nx * self._ppsq), np.uint8)
            for j in range(ny):
                for i in range(nx):
                    if (i + j) % 2 == 0:
                        tex[j * self._ppsq:(j + 1) * self._ppsq, i * self._ppsq:(i + 1) * self._ppsq] = 255
            self.board = None
        else:
            nx, ny = s.cols, s.rows
            self.board = charuco_board(s.cols, s.rows, s.square_m)
            tex = self.board.generateImage((nx * self._ppsq, ny * self._ppsq), marginSize=0, borderBits=1)
        margin = self._ppsq  # a white border one square wide, as printed boards have
        self.texture = cv2.copyMakeBorder(tex, margin, margin, margin, margin, cv2.BORDER_CONSTANT, value=255)
        self._board_size_m = (nx * s.square_m, ny * s.square_m)
        uu, vv = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        pix = np.stack([uu.ravel(), vv.ravel()], axis=1)
        und = self.true_camera.undistort_normalized(self.true_camera.pixel_to_normalized_distorted(pix))
        self._rays = np.concatenate([und, np.ones((w * h, 1))], axis=1)  # undistorted rays of every pixel
        self._next = 0

    @property
    def resolution(self) -> tuple[int, int]:
        return (self.settings.width, self.settings.height)

    def pose(self, k: int) -> np.ndarray:
        """T_cam_board of view k: the board fills a good part of the view at varied tilts."""
        from camnet.geometry import so3

        s = self.settings
        rng = np.random.default_rng([s.seed, 21, k])
        bw, bh = self._board_size_m
        dist = s.fx * bw / (s.width * rng.uniform(0.35, 0.65))
        tilt = rng.uniform(-0.6, 0.6, 2)
        R = so3.exp(np.array([tilt[0], tilt[1], rng.uniform(-0.4, 0.4)]))
        half_x = 0.5 * s.width / s.fx * dist * 0.45
        half_y = 0.5 * s.height / s.fx * dist * 0.45
        centre = np.array([rng.uniform(-half_x, half_x), rng.uniform(-half_y, half_y), dist])
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = centre - R @ np.array([bw / 2, bh / 2, 0.0])
        return T

    def render(self, k: int) -> np.ndarray:
        import cv2

        s = self.settings
        T = self.pose(k)
        R, t = T[:3, :3], T[:3, 3]
        # ray r hits the board plane z_board = 0 at X_board; solve with the plane's homography
        H_cam_board = np.column_stack([R[:, 0], R[:, 1], t])  # board (x, y, 1) -> camera ray
        H_board_cam = np.linalg.inv(H_cam_board)
        b = self._rays @ H_board_cam.T
        front = b[:, 2] > 0
        xy = b[:, :2] / np.where(front, b[:, 2], 1.0)[:, None]
        pix_per_m = self._ppsq / s.square_m
        mx = (xy[:, 0] * pix_per_m + self._ppsq - 0.5).astype(np.float32)
        my = (xy[:, 1] * pix_per_m + self._ppsq - 0.5).astype(np.float32)
        mx[~front] = -1e4
        h, w = s.height, s.width
        img = cv2.remap(self.texture, mx.reshape(h, w), my.reshape(h, w), cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_CONSTANT, borderValue=90)
        img = (img.astype(np.float32) * 0.8 + 20.0)
        rng = np.random.default_rng([s.seed, 22, k])
        img += rng.normal(0.0, s.noise, img.shape).astype(np.float32)
        gray = cv2.convertScaleAbs(np.clip(img, 0, 255))
        return cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)

    def object_corners(self) -> np.ndarray:
        """Chessboard inner corners in the board frame (metres), in OpenCV's row-major detection order."""
        s = self.settings
        gx, gy = np.meshgrid(np.arange(1, s.cols + 1), np.arange(1, s.rows + 1))
        return np.stack([gx.ravel() * s.square_m, gy.ravel() * s.square_m, np.zeros(gx.size)], axis=1)

    def read(self, timeout_s: float = 2.0) -> Frame | None:
        if self._next >= self.settings.views:
            return None
        k = self._next
        self._next += 1
        self._account(k)
        return Frame(self.render(k), int(k * 1e9), k, clock="scenario", truth=self.pose(k))


def charuco_board(cols: int, rows: int, square_m: float):
    import cv2

    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_5X5_100)
    return cv2.aruco.CharucoBoard((cols, rows), square_m, 0.7 * square_m, dictionary)
