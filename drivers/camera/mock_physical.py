"""`mock://wand?render=physical`: the wand world through a colour sensor as real cameras have one.

The basic mock (drivers/camera/mock.py) draws each LED saturated in its own colour channel, so a clipped core
keeps its hue. A real camera does not: this renderer follows the light from the scene to the 8-bit frame.

1. **Scene radiance**, in sensor full-well units per millisecond of exposure, per sensor channel (B, G, R):
   a room (walls, floor, clutter, coloured posters; reflectance × `room_level` × smooth shading), static
   emitters (lamps, windows, exit signs), and what moves or changes: the wand's LEDs, equipment indicator
   LEDs (a share `blink` of them blinking), screens whose content changes, and glints — reflections of the
   LEDs in glossy surfaces, elongated by the surface's roughness, moving with the LED they mirror.
2. **Colour.** An LED's light is a narrow spectrum (Gaussian, σ 12 nm) at its hue's dominant wavelength;
   the sensor's channels have overlapping sensitivities (Gaussians at 460 / 530 / 600 nm), so a green
   LED also reaches the blue channel at ~30 % and the red at ~13 % (`crosstalk` scales these shares).
   With the LED tens of full wells bright, every channel clips in the core: it reads white, or cyan-white
   after the colour matrix; the colour is left in the halo.
3. **Optics.** The lens blurs with a Gaussian PSF (`psf` σ px) plus a wide glare component holding
   3 % × `bloom` of the energy (σ 4 px + the source's size, scaled with the image).
4. **Exposure.** Motion blur integrates the wand's continuous trajectory over `exposure`; with
   `rolling_shutter_us` > 0 each row is exposed `rolling_shutter_us` × row / height later than the first
   (the frame's time is the middle row's mid-exposure). `lighting=lit` auto-exposes for the room (its
   median pixel at 25 % of full well), overriding `exposure`: a normally exposed lit room.
5. **Sensor.** An RGGB Bayer mosaic (`bayer`); shot noise (8000 e⁻ full well) and read noise (`noise`, grey
   levels of the linear 8-bit scale); charge above full well spills into the neighbouring pixels of any
   colour (`blooming`); a soft knee from 85 % of full well to the clip.
6. **ISP.** Edge-aware demosaicing (OpenCV), a colour-correction matrix that undoes typical spectral overlap
   (rows sum to 1, so white stays white), a 1/2.2 tone curve, 8 bits, and JPEG at quality `jpeg` (0 = lossless).

Deterministic by (URL, seed, time). The frame's `LedTruth` carries the true centres (at the LED's row's
mid-exposure under rolling shutter), whether each LED's core clipped to white, and where each glint is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

FULL_WELL_E = 8000.0  # electrons: shot noise σ = √(signal · FULL_WELL_E) / FULL_WELL_E full wells
KNEE = 0.85  # the response compresses from this share of full well to the clip
GLARE_SHARE = 0.03  # of a source's energy spread wide by the lens (× bloom)
AUTO_TARGET = 0.25  # lighting=lit: the room's median raw level (≈ 136/255 after the tone curve)
_NOISE_PAD = 64
# sensor channel sensitivities (B, G, R): Gaussian in wavelength, nm
_QE_MU = np.array([460.0, 530.0, 600.0])
_QE_SIGMA = np.array([40.0, 40.0, 35.0])
_LED_SIGMA_NM = 12.0
# sRGB-like colour correction of such a sensor, rows B, G, R of the output over columns B, G, R of the input
_CCM_BGR = np.array([[1.50, -0.50, 0.00],
                     [-0.20, 1.45, -0.25],
                     [-0.15, -0.45, 1.60]], np.float32)


def hue_to_wavelengths_nm(hue_deg: float) -> list[tuple[float, float]]:
    """An LED of this hue as (wavelength nm, weight) lines: the spectral hues red (0°) … violet (270°) map to
    one dominant wavelength, magenta-like hues past violet to a mix of blue and red lines."""
    h = hue_deg % 360.0
    knots_h = [0.0, 30.0, 60.0, 120.0, 180.0, 240.0, 270.0]
    knots_l = [630.0, 605.0, 585.0, 525.0, 495.0, 465.0, 430.0]
    if h <= 270.0:
        return [(float(np.interp(h, knots_h, knots_l)), 1.0)]
    a = (h - 270.0) / 90.0  # 270 → violet, 360 → red
    return [(455.0, 1.0 - a), (630.0, a)]


def led_raw_bgr(hue_deg: float, crosstalk: float = 1.0) -> np.ndarray:
    """Raw sensor response (B, G, R) to an LED of this hue, brightest channel 1; `crosstalk` scales the other
    channels' share (0 = each LED in one channel, 1 = the modelled sensor)."""
    resp = np.zeros(3)
    for lam, wgt in hue_to_wavelengths_nm(hue_deg):
        s2 = _QE_SIGMA**2 + _LED_SIGMA_NM**2
        resp += wgt * np.exp(-((lam - _QE_MU) ** 2) / (2 * s2)) * _QE_SIGMA / np.sqrt(s2)
    resp /= resp.max()
    k = int(np.argmax(resp))
    out = resp * crosstalk
    out[k] = 1.0
    return out.astype(np.float32)


@dataclass(frozen=True)
class Emitter:
    """A small light drawn every frame (indicator LED): position, radius, raw colour, level per ms, blinking."""

    uv: tuple[float, float]
    radius_px: float
    bgr: np.ndarray
    level: float
    period_s: float  # 0 = steady
    phase: float
    duty: float

    def on(self, t: float) -> bool:
        return self.period_s <= 0 or ((t / self.period_s + self.phase) % 1.0) < self.duty


@dataclass(frozen=True)
class Glint:
    """A reflection of LED `led` in a glossy surface: the LED's image mirrored across the line u = axis
    (vertical surface) or v = axis (horizontal), shown inside `box` (x0, y0, x1, y1), elongated."""

    led: int
    horizontal: bool  # mirror across a horizontal line (a glossy floor or table top)
    axis: float
    offset: float  # shift along the mirror line
    box: tuple[int, int, int, int]
    sigma_long_px: float
    sigma_short_px: float
    angle_rad: float
    gain: float  # the reflection's peak relative to the LED's level

    def position(self, uv: np.ndarray) -> np.ndarray:
        uv = np.asarray(uv, float)
        out = uv.copy()
        if self.horizontal:
            out[..., 1] = 2 * self.axis - uv[..., 1]
            out[..., 0] = uv[..., 0] + self.offset
        else:
            out[..., 0] = 2 * self.axis - uv[..., 0]
            out[..., 1] = uv[..., 1] + self.offset
        return out

    def inside(self, uv: np.ndarray) -> np.ndarray:
        x0, y0, x1, y1 = self.box
        return (uv[..., 0] >= x0) & (uv[..., 0] < x1) & (uv[..., 1] >= y0) & (uv[..., 1] < y1)


@dataclass
class Screen:
    box: tuple[int, int, int, int]
    level: float
    period_s: float
    seed: int


class PhysicalScene:
    """The static part of one camera's physical view (built once) and the per-frame rendering."""

    def __init__(self, settings, width: int, height: int, cam_index: int, led_hues: tuple[float, float],
                 psf_sigma_px: float) -> None:
        s = settings
        self.s = s
        self.w, self.h = width, height
        self.scale = math.hypot(width, height) / 1468.0
        self.psf = max(float(psf_sigma_px), 0.3)
        self.glare_sigma = 4.0 * self.scale
        self.glare_share = GLARE_SHARE * s.bloom
        self.led_bgr = [led_raw_bgr(h, s.crosstalk) for h in led_hues]
        rng = np.random.default_rng([s.seed, 31, cam_index, width, height])
        self.room = self._room(rng)  # raw per ms, already through the lens
        self.static_emit = self._static_emitters(rng, led_hues)
        self.emitters = self._indicators(rng, led_hues)
        self.glints = self._glints(rng)
        self.screens = [Screen(self._box(rng, 0.12, 0.25), float(rng.uniform(0.3, 0.8)),
                               float(rng.uniform(0.7, 3.0)), int(rng.integers(1 << 30))) for _ in range(s.screens)]
        room_median = float(np.median(self.room))
        if s.lighting == "lit":
            self.exposure_ms = AUTO_TARGET / max(room_median, 1e-6)
        else:
            self.exposure_ms = s.exposure * 1e-3
        nrng = np.random.default_rng([s.seed, 32, cam_index])
        cols = width if s.bayer else 3 * width  # the mosaic, or B, G, R interleaved
        self._noise = nrng.standard_normal((height + _NOISE_PAD, cols + _NOISE_PAD), dtype=np.float32)

    # -- the static room ------------------------------------------------------------------------
    def _box(self, rng, lo: float, hi: float) -> tuple[int, int, int, int]:
        bw = int(rng.uniform(lo, hi) * self.w)
        bh = int(bw * rng.uniform(0.5, 0.8))
        x0 = int(rng.uniform(0, max(self.w - bw, 1)))
        y0 = int(rng.uniform(0, max(self.h - bh, 1)))
        return (x0, y0, x0 + bw, y0 + bh)

    def _room(self, rng) -> np.ndarray:
        s, w, h = self.s, self.w, self.h
        rho = np.empty((h, w, 3), np.float32)
        rho[:] = rng.uniform(0.55, 0.85) * rng.uniform(0.9, 1.0, 3)  # a painted wall, slightly tinted
        floor_v = int(h * rng.uniform(0.6, 0.8))
        rho[floor_v:] = rng.uniform(0.15, 0.35) * rng.uniform(0.8, 1.0, 3)
        for _ in range(int(60 * s.clutter)):  # furniture, posters (some strongly coloured), cables, frames
            colour = tuple(float(c) for c in rng.uniform(0.03, 0.9, 3) ** (1.0 + 2.0 * (rng.random() < 0.3)))
            cx, cy = int(rng.uniform(0, w)), int(rng.uniform(0, h))
            a, b = (int(v) for v in rng.uniform(3, 90, 2) * self.scale)
            r = rng.random()
            if r < 0.5:
                cv2.rectangle(rho, (cx - a, cy - b), (cx + a, cy + b), colour, -1, cv2.LINE_AA)
            elif r < 0.8:
                cv2.ellipse(rho, (cx, cy), (a, b), float(rng.uniform(0, 180)), 0, 360, colour, -1, cv2.LINE_AA)
            else:
                cv2.line(rho, (cx - a, cy - b), (cx + a, cy + b), colour, max(1, int(rng.integers(1, 4))),
                         cv2.LINE_AA)
        coarse = rng.uniform(0.6, 1.2, (4, 5)).astype(np.float32)  # lights' falloff over the room
        shade = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
        room = rho * (s.room_level * np.clip(shade, 0.4, 1.4))[:, :, None]
        return cv2.GaussianBlur(room, (0, 0), self.psf)

    def _static_emitters(self, rng, led_hues) -> np.ndarray:
        """Lamps, windows and exit signs: raw per ms through the lens (core PSF and wide glare)."""
        s, w, h = self.s, self.w, self.h
        em = np.zeros((h, w, 3), np.float32)
        for _ in range(s.windows):  # daylight: bright, bluish, with mullions and a textured view
            x0, y0, x1, y1 = self._box(rng, 0.15, 0.3)
            view = rng.uniform(0.5, 1.0, (4, 4)).astype(np.float32)
            view = cv2.resize(view, (x1 - x0, y1 - y0), interpolation=cv2.INTER_CUBIC)
            level = float(rng.uniform(0.5, 2.0))
            em[y0:y1, x0:x1] = (level * np.clip(view, 0.2, 1.2))[:, :, None] * np.array([1.1, 1.0, 0.9], np.float32)
            bar = max(2, int(4 * self.scale))
            em[y0:y1, (x0 + x1) // 2 - bar // 2:(x0 + x1) // 2 + bar // 2 + 1] = 0.0
            em[(y0 + y1) // 2 - bar // 2:(y0 + y1) // 2 + bar // 2 + 1, x0:x1] = 0.0
        for _ in range(s.exit_signs):  # a backlit green panel with white letters (or red, one in three)
            bw = int(70 * self.scale * rng.uniform(0.8, 1.5))
            bh = int(bw * 0.4)
            x0, y0 = int(rng.uniform(0, max(w - bw, 1))), int(rng.uniform(0, h * 0.5))
            hue = 0.0 if rng.random() < 1 / 3 else 120.0
            level = float(rng.uniform(0.3, 1.5))
            em[y0:y0 + bh, x0:x0 + bw] += level * led_raw_bgr(hue, s.crosstalk)
            letters = np.zeros((bh, bw), np.uint8)
            cv2.putText(letters, "EXIT", (int(bw * 0.1), int(bh * 0.8)), cv2.FONT_HERSHEY_SIMPLEX,
                        bh / 32.0, 255, max(1, bh // 10), cv2.LINE_AA)
            sub = em[y0:y0 + bh, x0:x0 + bw]
            sub += (letters[:sub.shape[0], :sub.shape[1], None] / 255.0 * level).astype(np.float32)
        for i in range(s.lights):  # bulbs: white, warm (tungsten ~35°), or cool; tens of full wells per ms
            u, v = rng.uniform(0, w), rng.uniform(0, h)
            r = int(max(1, rng.uniform(2.0, 12.0) * self.scale))
            tint = (np.array([1.0, 1.0, 1.0]) if i % 3 == 0 else
                    np.array([0.45, 0.75, 1.0]) if i % 3 == 1 else np.array([1.0, 0.95, 0.85]))
            cv2.circle(em, (int(u), int(v)), r, tuple(float(c) for c in tint * rng.uniform(3.0, 40.0)), -1,
                       cv2.LINE_AA)
        if not em.any():
            return em
        core = cv2.GaussianBlur(em, (0, 0), self.psf)
        glare = cv2.GaussianBlur(em, (0, 0), self.glare_sigma * 2.0)
        return (1 - self.glare_share) * core + self.glare_share * glare

    def _indicators(self, rng, led_hues) -> list[Emitter]:
        s = self.s
        out = []
        hues = [0.0, 120.0, 240.0, 35.0]  # equipment: red, green, blue, amber
        for i in range(s.indicators + s.same_colour_lights):
            hue = hues[i % 4] if i < s.indicators else led_hues[(i - s.indicators) % 2]
            blinking = rng.random() < s.blink
            out.append(Emitter((float(rng.uniform(0, self.w)), float(rng.uniform(0, self.h))),
                               float(rng.uniform(0.5, 2.0) * self.scale), led_raw_bgr(hue, s.crosstalk),
                               float(rng.uniform(1.0, 10.0)), float(rng.uniform(0.3, 2.0)) if blinking else 0.0,
                               float(rng.random()), float(rng.uniform(0.3, 0.7))))
        return out

    def _glints(self, rng) -> list[Glint]:
        """Glossy panels (a varnished floor, a window pane, a cabinet door) over much of the view, their mirror
        line near the image's middle, so the LED's reflection is in view most of the time."""
        out = []
        for j in range(self.s.glints):
            horizontal = bool(rng.random() < 0.5)
            bw, bh = int(rng.uniform(0.6, 0.95) * self.w), int(rng.uniform(0.6, 0.95) * self.h)
            x0, y0 = int(rng.uniform(0, self.w - bw)), int(rng.uniform(0, self.h - bh))
            axis = rng.uniform(0.45, 0.65) * (self.h if horizontal else self.w)
            along = math.pi / 2 if horizontal else 0.0  # streaks run across the mirror line, or are tilted
            out.append(Glint(j % 2, horizontal, float(axis), float(rng.uniform(-40, 40) * self.scale),
                             (x0, y0, x0 + bw, y0 + bh),
                             float(rng.uniform(2.5, 6.0) * self.scale), float(rng.uniform(0.6, 1.0) * self.scale),
                             float(rng.uniform(0, math.pi)) if rng.random() < 0.3 else along,
                             float(rng.uniform(0.2, 1.0))))
        return out

    # -- per frame ------------------------------------------------------------------------------
    def core_colour_lost(self, i: int, level: float) -> bool:
        """Whether LED i's clipped core, at `level` per ms, leaves the ISP more than 30° off its hue or with
        saturation < 0.4 (the detector's usual colour tolerances): white, cyan-white, yellow."""
        import colorsys

        raw = np.clip(level * self.exposure_ms * self.led_bgr[i], 0.0, 1.0)
        b, g, r = np.clip(_CCM_BGR @ raw, 0.0, 1.0)
        h_out, s_out, _ = colorsys.rgb_to_hsv(float(r), float(g), float(b))
        h_led, _, _ = colorsys.rgb_to_hsv(*(float(c) for c in self.led_bgr[i][::-1]))
        d = abs(h_out - h_led) * 360.0
        return s_out < 0.4 or min(d, 360.0 - d) > 30.0

    def row_time_offset_s(self, v: np.ndarray | float) -> np.ndarray:
        """Exposure-centre delay of row v against the frame's time (the middle row)."""
        ro = self.s.rolling_shutter_us * 1e-6
        return ro * (np.asarray(v, float) / max(self.h - 1, 1) - 0.5)

    def splat_source(self, raw: np.ndarray, uv_s: np.ndarray, t_s: np.ndarray, t_mid: float, radius_px: float,
                     bgr: np.ndarray, level: float, *, elongated: tuple[float, float, float] | None = None,
                     box: tuple[int, int, int, int] | None = None) -> None:
        """Add a disc of radius `radius_px` (or, with `elongated` = (σ long, σ short, angle), an anisotropic
        Gaussian of the same peak) at level `level` raw per ms, sampled at positions uv_s (n, 2) at times t_s,
        each sample counting for the rows whose exposure window holds its time."""
        h, w = raw.shape[:2]
        exp_s = self.exposure_ms * 1e-3
        n = len(uv_s)
        dt = (t_s[1] - t_s[0]) if n > 1 else 0.0
        if elongated is None:
            reach = radius_px + 3.5 * self.psf + 3.0 * (self.glare_sigma + radius_px) + 1.0
        else:
            reach = 3.5 * math.hypot(elongated[0], self.psf) + 1.0
        x0 = max(int(math.floor(uv_s[:, 0].min() - reach)), 0)
        x1 = min(int(math.ceil(uv_s[:, 0].max() + reach)) + 1, w)
        y0 = max(int(math.floor(uv_s[:, 1].min() - reach)), 0)
        y1 = min(int(math.ceil(uv_s[:, 1].max() + reach)) + 1, h)
        if box is not None:
            x0, y0, x1, y1 = max(x0, box[0]), max(y0, box[1]), min(x1, box[2]), min(y1, box[3])
        if x1 <= x0 or y1 <= y0:
            return
        xs = np.arange(x0, x1, dtype=np.float32)
        ys = np.arange(y0, y1, dtype=np.float32)
        row_dt = self.row_time_offset_s(ys)  # (rows,)
        prof = np.zeros((y1 - y0, x1 - x0), np.float32)
        shape = self._shape_kernel(radius_px, elongated)
        for (cx, cy), ts in zip(uv_s, t_s, strict=True):
            if n > 1:  # the rows whose exposure window [t_row − E/2, t_row + E/2] holds this sample
                wr = (np.abs(ts - (t_mid + row_dt)) <= exp_s / 2 + 1e-12).astype(np.float32) * (dt / exp_s)
                if not wr.any():
                    continue
            else:
                wr = np.ones(len(ys), np.float32)
            prof += shape(xs[None, :] - np.float32(cx), ys[:, None] - np.float32(cy)) * wr[:, None]
        raw[y0:y1, x0:x1] += (level * self.exposure_ms) * prof[:, :, None] * bgr[None, None, :]

    def _shape_kernel(self, radius_px: float, elongated):
        from scipy.special import erfc

        psf = self.psf
        if elongated is not None:
            sl, ss, ang = elongated
            sl2, ss2 = sl * sl + psf * psf, ss * ss + psf * psf
            c, s_ = math.cos(ang), math.sin(ang)

            def f(dx, dy):
                a = dx * c + dy * s_
                b = -dx * s_ + dy * c
                return np.exp(-0.5 * (a * a / sl2 + b * b / ss2))
            return f
        # disc ⊗ PSF, renormalised to the disc's energy π r² (the erfc rim is approximate for r ≲ σ); plus glare
        area = math.pi * radius_px**2
        g2 = (self.glare_sigma + radius_px) ** 2
        grid = np.arange(-int(radius_px + 4 * psf + 2), int(radius_px + 4 * psf + 2) + 1, dtype=np.float64)
        dd = np.hypot(grid[None, :], grid[:, None])
        norm = area / float(np.sum(0.5 * erfc((dd - radius_px) / (math.sqrt(2.0) * psf))))
        core_k = np.float32((1 - self.glare_share) * norm)
        glare_k = np.float32(self.glare_share * area / (2 * math.pi * g2))
        inv_g = np.float32(-0.5 / g2)
        inv_p = np.float32(1.0 / (math.sqrt(2.0) * psf))
        r32 = np.float32(radius_px)

        def f(dx, dy):
            d2 = dx * dx + dy * dy
            d = np.sqrt(d2)
            return core_k * 0.5 * erfc((d - r32) * inv_p).astype(np.float32) + glare_k * np.exp(d2 * inv_g)
        return f

    def dynamic(self, raw: np.ndarray, t_mid: float) -> None:
        """Indicators (blinking) and screens at time t_mid."""
        for e in self.emitters:
            if e.on(t_mid):
                self.splat_source(raw, np.array([e.uv]), np.array([t_mid]), t_mid, e.radius_px, e.bgr, e.level)
        for sc in self.screens:
            x0, y0, x1, y1 = sc.box
            slide = int(math.floor(t_mid / sc.period_s))
            rng = np.random.default_rng([sc.seed, slide & 0x7FFFFFFF])
            patch = np.empty((y1 - y0, x1 - x0, 3), np.float32)
            patch[:] = rng.uniform(0.1, 0.3, 3)
            for _ in range(6):  # blocks of content, some in pure primaries (as narrow-band as an LED)
                bx, by = int(rng.uniform(0, x1 - x0)), int(rng.uniform(0, y1 - y0))
                bw, bh = int(rng.uniform(5, 60) * self.scale), int(rng.uniform(5, 40) * self.scale)
                col = np.zeros(3) if rng.random() < 0.4 else rng.uniform(0, 1, 3)
                col[int(rng.integers(3))] = 1.0
                cv2.rectangle(patch, (bx, by), (bx + bw, by + bh), tuple(float(c) for c in col), -1)
            raw[y0:y1, x0:x1] += cv2.GaussianBlur(patch, (0, 0), self.psf) * np.float32(sc.level * self.exposure_ms)

    def sensor(self, raw: np.ndarray, t_mid: float, frame_key: int) -> np.ndarray:
        """Raw scene (full wells, B, G, R) → the 8-bit BGR frame the camera delivers."""
        s = self.s
        h, w = raw.shape[:2]
        rng = np.random.default_rng([s.seed, 33, frame_key])
        dy, dx, dy2, dx2 = (int(v) for v in rng.integers(0, _NOISE_PAD, 4))
        if s.bayer:  # RGGB: R at (0, 0) (OpenCV calls it BayerBG)
            m = np.empty((h, w), np.float32)
            m[0::2, 0::2] = raw[0::2, 0::2, 2]
            m[0::2, 1::2] = raw[0::2, 1::2, 1]
            m[1::2, 0::2] = raw[1::2, 0::2, 1]
            m[1::2, 1::2] = raw[1::2, 1::2, 0]
        else:
            m = raw.reshape(h, w * 3)
        nz = self._noise
        cols = m.shape[1]
        shot = np.sqrt(np.maximum(m, 0) * np.float32(1.0 / FULL_WELL_E))
        m += shot * nz[dy:dy + h, dx:dx + cols] + np.float32(s.noise / 255.0) * nz[dy2:dy2 + h, dx2:dx2 + cols]
        if s.blooming > 0:  # charge above full well spills into the neighbouring pixels, whatever their filter
            excess = np.maximum(m - 1.0, 0)
            if excess.any():
                if s.bayer:
                    m += np.float32(s.blooming) * cv2.GaussianBlur(excess, (0, 0), 0.8)
                else:
                    m += np.float32(s.blooming) * cv2.GaussianBlur(excess.reshape(h, w, 3), (0, 0),
                                                                   0.8).reshape(h, w * 3)
        # soft knee: linear to KNEE, then tanh into the clip
        hi = m > KNEE
        if hi.any():
            m[hi] = KNEE + (1 - KNEE) * np.tanh((m[hi] - KNEE) / (1 - KNEE))
        np.clip(m, 0.0, 1.0, out=m)
        if s.bayer:
            m16 = (m * 65535.0 + 0.5).astype(np.uint16)
            lin = cv2.cvtColor(m16, cv2.COLOR_BayerBG2BGR_EA).astype(np.float32) * np.float32(1 / 65535.0)
        else:
            lin = m.reshape(h, w, 3)
        lin = cv2.transform(lin, _CCM_BGR)
        np.clip(lin, 0.0, 1.0, out=lin)
        out = cv2.convertScaleAbs(cv2.pow(lin, 1 / 2.2), alpha=255.0)
        if s.jpeg > 0:
            _, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(s.jpeg)])
            out = cv2.imdecode(buf, cv2.IMREAD_COLOR)
        return out
