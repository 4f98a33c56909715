"""The LED wand detector: one BGR frame → the image coordinates of LED 1 and LED 2 (or fewer, or none).

Pipeline (docs/detector.md):

1. candidates by local contrast, at half resolution: each 2 × 2 block's brightest channel (its maximum, so a
   one-pixel LED keeps its peak) at least `bright_threshold` and `min_contrast` above its box mean — in the
   whole frame, or in ROI mode only in windows around where the tracker predicts the LEDs (an absolute
   threshold alone finds a lit room's bright wall). Half resolution quarters the per-frame image work;
2. each candidate measured at full resolution (`analyse_led`): background = the patch border's median; the
   centroid is the first moment of (brightest channel − half-maximum) (sub-pixel, unbiased on a clipped
   plateau); area and elongation from the moments; the colour is the LED's light where it outshines the
   background (weighted by its excess over a ring just outside the blob, pixels where two channels clip left
   out: a real sensor's core clips white, cyan-white or yellow and its colour lives in the halo; a small LED
   over a poster's corner is compared with the corner's colours in proportion). A known static light found
   again in the same candidate box is not measured again (lamps and screens cost nothing per frame);
3. rejection of implausible blobs (size, shape: round as a blurred disc, not a glint's streak; saturation,
   colour — around each LED's hue as learned from confirmed frames, once known; static lights, remembered
   through blinking; an LED merged with a known light);
4. pairing: one candidate per colour whose separation is plausible (and near the prediction when tracking);
   several plausible pairings → the frame is *ambiguous* and dropped, never guessed;
5. confirmation over time: an LED is reported only where it continues its own track (found in the last
   `max_gap_frames` frames, within the gate of its predicted position), a pair also once its pair track
   (consistent separation) has `confirm_frames` frames, or in its first frame when its LEDs are at most
   `max_length_ratio` lit diameters apart and both continue their tracks or the pair is unambiguous (the
   frame's only two LED candidates, neither still since the last frame, each clear of other lights); a pair
   with an LED off its track whose length jumped from the last frame's pair starts no track; a pair one end of
   which stays still while the other moves is a light paired with an LED and is dropped. What is not reported
   is `unconfirmed`.

Pure: no I/O; OpenCV and numpy only. `analyse_blob` (the brightness-threshold analysis) is kept for
camnet.vision.markers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from camnet.errors import InputError
from camnet.vision.colours import LedColour, hue_distance_deg, parse_colour


@dataclass(frozen=True)
class DetectorConfig:
    led1: LedColour = field(default_factory=lambda: parse_colour("red"))
    led2: LedColour = field(default_factory=lambda: parse_colour("green"))
    bright_threshold: int = 200  # a candidate's peak (its brightest channel) reaches at least this (0..255)
    min_contrast: int = 30  # a candidate pixel's grey is this far above the mean of its contrast window
    contrast_window_px: int = 15  # side of that window: a few times an LED's blurred diameter
    hue_tolerance_deg: float = 40.0  # a blob is of an LED's colour within this hue distance (a sensor's channel
    # cross-talk pulls a saturated green's halo ~30° towards cyan; red, green, blue are 120° apart)
    min_excess_saturation: float = 0.4  # saturation (0..1) of the light a blob adds; below: a white light
    max_white_fraction: float = 0.5  # share of colourless clipped pixels above which a blob is a white light
    half_max_fraction: float = 0.5  # centroid weights: value above background + this × (peak − background)
    min_area_px: int = 2  # lit pixels (above half-maximum)
    max_area_px: int = 600
    max_elongation: float = 1.8  # sqrt of the ratio of second-moment eigenvalues: a blurred disc is round; glints
    # and reflections are streaks (motion blur stretches an LED too: 1.8 leaves it a streak as long as its width)
    min_separation_px: float = 4.0
    max_separation_px: float = 1e9  # default: no limit
    max_candidates: int = 200  # more bright blobs than this: the frame is reported as too bright
    roi: bool = True  # follow the wand between frames in small windows
    roi_min_half_px: int = 12
    roi_max_half_px: int = 64
    gate_px: float = 20.0  # with a prediction, a candidate farther than this (+ motion) is not that LED
    max_separation_change: float = 1.5  # ratio between consecutive frames' pair separation when tracking
    static_frames: int = 3  # a candidate at the same place (±static_px) in this many consecutive frames is
    static_px: float = 0.4  # static, and rejected: indicator LEDs, lamps (a wand held still is ignored)
    static_sigmas: float = 3.0  # a dim light's place is known only to its centroid noise: the static test's
    max_static_px: float = 1.5  # tolerance is max(static_px, this many × Blob.centroid_sigma_px), at most max_static_px
    min_track_travel_px: float = 10.0  # a tracked LED that has moved this far may slow down to a standstill
    confirm_frames: int = 2  # a pair is reported once its track has this many consecutive consistent frames;
    # 1: no confirmation, every frame's result is reported as found (single frames)
    max_length_ratio: float = 30.0  # a new pair track's first frame is reported only with its LEDs at most this many
    # lit diameters (the larger blob's) apart (a wand seen by a camera: ≤ 17.4 on both mocks; a light far from the
    # LED of the other colour: often more)
    max_area_growth: float = 2.0  # an LED blob more than this × its track's recent lit area has merged with another
    # light (a glint, a lamp's glow): its centroid is the mixture's (motion blur within max_elongation grows less)
    colour_learn_frames: int = 10  # confirmed pair frames after which each LED's hue, as this camera sees it
    # (learned online), replaces the configured one as the centre of its hue_tolerance_deg window
    max_gap_frames: int = 3  # an LED's track continues over at most this many frames (occlusion, a missed frame)
    static_memory_frames: int = 900  # a light once known static stays known this long unseen (blinking lights)

    warmup: bool = True  # the first frame after start/reset only learns where lights are (see docs/detector.md)

    def validate(self) -> None:
        if not 1 <= self.bright_threshold <= 255:
            raise InputError(f"bright_threshold must be in 1..255, found {self.bright_threshold}",
                             where="detector")
        if hue_distance_deg(self.led1.hue_deg, self.led2.hue_deg) < 2 * self.hue_tolerance_deg:
            raise InputError(f"LED colours {self.led1.name} and {self.led2.name} are closer than twice the hue "
                             f"tolerance ({self.hue_tolerance_deg:g}°): pick colours farther apart",
                             where="detector")
        if self.min_area_px < 1 or self.max_area_px < self.min_area_px:
            raise InputError("need 1 ≤ min_area_px ≤ max_area_px", where="detector")
        if not 1 <= self.min_contrast <= 255:
            raise InputError(f"min_contrast must be in 1..255, found {self.min_contrast}", where="detector")
        if self.contrast_window_px < 3 or self.contrast_window_px % 2 == 0:
            raise InputError(f"contrast_window_px must be odd and ≥ 3, found {self.contrast_window_px}",
                             where="detector")


@dataclass(eq=False)
class Blob:
    uv: np.ndarray  # (2,) sub-pixel centroid, pixels (distorted, as seen)
    area_px: int
    peak: int  # brightest value in the blob (255 = saturated)
    saturated_px: int  # pixels at value ≥ 250
    white_px: int  # clipped pixels without colour (value ≥ 250, saturation < 60): a white core
    hue_deg: float  # hue of the light the blob adds to its surroundings
    saturation: float  # saturation (0..1) of that added light
    elongation: float
    led: int | None = None  # 1 or 2 when classified
    centroid_sigma_px: float = 0.0  # the centroid's noise (per axis) from the background's pixel noise
    followed: bool = False  # an LED by its track, its colour lost (WandDetector._follow_colourless)
    reject: str | None = None  # why it is not an LED candidate


@dataclass
class Detection:
    uv1: np.ndarray | None
    uv2: np.ndarray | None
    status: str  # "both" | "led1" | "led2" | "none" | "ambiguous" | "unconfirmed" | "too_bright" | "warmup"
    mode: str  # "full" | "roi" (the pass that produced the result)
    blobs: list[Blob]  # every analysed candidate, with its classification or rejection
    blob1: Blob | None = None
    blob2: Blob | None = None

    @property
    def found(self) -> int:
        return (self.uv1 is not None) + (self.uv2 is not None)


class WandDetector:
    """Stateful: the tracks, the static lights and the LEDs' learned hues; `reset()` forgets them. Not thread-safe
    (reuses buffers)."""

    def __init__(self, config: DetectorConfig | None = None) -> None:
        self.config = cfg = config or DetectorConfig()
        cfg.validate()
        self._bufs: list[np.ndarray] | None = None  # full-frame buffers of the local-contrast pass
        self._travel = [0.0, 0.0]  # px each LED of the current track has moved since the track began
        self._track = 0  # consecutive consistent pair frames of the current track
        self._seen: list = [None, None]  # per LED: (uv, velocity px/frame, frame) where last found
        self._prev: tuple[np.ndarray, np.ndarray] | None = None
        self._vel = (np.zeros(2), np.zeros(2))
        self._extent = 3.0
        self.stats = {"full": 0, "roi": 0, "roi_fallback": 0}
        self._static: list[list[float]] = []  # [u, v, led, consecutive full passes seen]
        self._still: set[int] = set()  # ids of the last pass's blobs already at their place in the pass before
        self._frames = 0  # since start or reset()
        self._hue = [[0, 0.0, 0.0], [0, 0.0, 0.0]]  # per LED: [confirmed samples, mean cos, mean sin] of its hue
        self._area: list[float | None] = [None, None]  # per LED: its track's recent lit area (px, smoothed)

    def reset(self) -> None:
        self._prev = None
        self._track = 0
        self._seen = [None, None]
        self._static = []
        self._frames = 0
        self._hue = [[0, 0.0, 0.0], [0, 0.0, 0.0]]
        self._area = [None, None]

    def _learn_colours(self, det: Detection) -> None:
        """A confirmed pair's blob hues update each LED's hue model, an exponentially weighted circular mean
        (weights 1/n for the first colour_learn_frames samples, then 1/colour_learn_frames)."""
        for m, b in zip(self._hue, (det.blob1, det.blob2), strict=True):
            if b.followed:
                continue  # its hue is not the LED's
            m[0] += 1
            a = 1.0 / min(m[0], self.config.colour_learn_frames)
            h = math.radians(b.hue_deg)
            m[1] += a * (math.cos(h) - m[1])
            m[2] += a * (math.sin(h) - m[2])

    def _classify(self, blobs: list[Blob]) -> None:
        """Classify the analysed blobs again around each LED's learned hue (the configured one while not yet
        learned): a candidate is the LED whose hue is nearest, within hue_tolerance_deg; otherwise `colour`.
        A real sensor shifts an LED's hue (cross-talk pulls a green LED's halo ~30° towards cyan, a blue one's
        towards cyan too), while a dim indicator of the nominal colour keeps it: centred on what this camera
        sees, the window keeps the LED and leaves out more of those."""
        cfg = self.config
        hues = [math.degrees(math.atan2(m[2], m[1])) % 360.0 if m[0] >= cfg.colour_learn_frames else c.hue_deg
                for m, c in zip(self._hue, (cfg.led1, cfg.led2), strict=True)]
        for b in blobs:
            if b.reject not in (None, "colour") or b.saturation < cfg.min_excess_saturation:
                continue
            d = [hue_distance_deg(b.hue_deg, h) for h in hues]
            k = 0 if d[0] <= d[1] else 1
            if d[k] <= cfg.hue_tolerance_deg:
                b.led, b.reject = k + 1, None
            else:
                b.led, b.reject = None, "colour"

    def _update_static(self, blobs: list[Blob], boxes, windows, min_count: int) -> set[int]:
        """Match this pass's blobs to remembered positions; return the indices of static ones. An entry is
        [u, v, led (unused), consecutive passes seen, frame last seen, known, candidate box, area]: once seen
        `min_count` times in a row it is *known* and stays so for static_memory_frames frames unseen (a blinking
        indicator is static the moment it lights again); an unknown one missed in a searched window decays."""
        cfg = self.config
        seen = [False] * len(self._static)
        static = set()
        self._still = set()  # ids of this pass's blobs that were at the same place in the previous pass
        for bi, (b, box) in enumerate(zip(blobs, boxes, strict=True)):
            if b.area_px == 0 or b.reject == "size":
                continue  # not analysed, or not a light's centre: no reliable position
            # every light counts, whatever its classification: a lamp whose colour flickers across a threshold
            # between frames is still one light at one place
            tol = min(max(cfg.static_px, cfg.static_sigmas * b.centroid_sigma_px), cfg.max_static_px)
            for si, e in enumerate(self._static):
                if abs(e[0] - b.uv[0]) <= tol and abs(e[1] - b.uv[1]) <= tol:
                    if e[4] != self._frames:  # a frame counts once (an ROI pass and its full-frame fallback)
                        e[3] += 1
                        e[4] = self._frames
                        if b.centroid_sigma_px > 0:  # the place: the running mean of its sightings (noise averages)
                            a = 1.0 / min(e[3], 8)
                            e[0] += a * (float(b.uv[0]) - e[0])
                            e[1] += a * (float(b.uv[1]) - e[1])
                    e[6] = box
                    seen[si] = True
                    if e[3] >= 2:
                        self._still.add(id(b))
                    if e[3] >= min_count:
                        e[5] = True
                    if e[5]:
                        static.add(bi)
                    break
            else:
                self._static.append([float(b.uv[0]), float(b.uv[1]), b.led, 1, self._frames, False, box, b.area_px])
                seen.append(True)

        def searched(e) -> bool:
            return any(x0 <= e[0] < x1 and y0 <= e[1] < y1 for x0, y0, x1, y1 in windows)

        for e, s in zip(self._static, seen, strict=True):
            if not s and not e[5] and searched(e):
                e[3] //= 2  # hysteresis: a light missed once (noise, the wand passing over it) stays known
        self._static = [e for e in self._static
                        if (e[3] > 0 and not e[5]) or (e[5] and self._frames - e[4] <= cfg.static_memory_frames)]
        if len(self._static) > 512:
            self._static = [e for e in self._static if e[5]][-256:] + [e for e in self._static if not e[5]][-256:]
        return static

    # -- public -------------------------------------------------------------------------------
    def detect(self, image: np.ndarray) -> Detection:
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise InputError(f"expected an (H, W, 3) uint8 BGR image, found {image.shape} {image.dtype}",
                             where="detector")
        cfg = self.config
        self._frames += 1
        det = None
        if cfg.roi and self._prev is not None:
            det = self._detect_roi(image)
            if det is not None and det.status == "both":
                self.stats["roi"] += 1
            else:
                det = None
                self.stats["roi_fallback"] += 1
        if det is None:
            det = self._detect_windows(image, [(0, 0, image.shape[1], image.shape[0])], "full")
            self.stats["full"] += 1
            if cfg.warmup and self._frames == 1 and det.found:
                # a static indicator pair would pass every test on the very first frame: see it twice first
                det = Detection(None, None, "warmup", "full", det.blobs)
        return self._confirm(det)

    # -- tracking -----------------------------------------------------------------------------
    def _similar_separation(self, det: Detection) -> bool:
        """The pair's separation is within max_separation_change× of the last frame's pair's, or differs from it by
        at most two blob sizes (a wand seen nearly end-on changes its short image length fast in ratio)."""
        sep, prev_sep = math.hypot(*(det.uv1 - det.uv2)), math.hypot(*(self._prev[0] - self._prev[1]))
        k = self.config.max_separation_change
        return abs(sep - prev_sep) <= 2 * self._extent or prev_sep / k <= sep <= prev_sep * k

    def _consistent(self, det: Detection) -> bool:
        """A pair continues the track: each LED within the gate of its prediction, the separation similar
        (`_similar_separation`)."""
        pred = self._predicted()
        if pred is None:
            return False
        cfg = self.config
        for i, uv in enumerate((det.uv1, det.uv2)):
            if math.hypot(*(uv - pred[i])) > cfg.gate_px + math.hypot(*self._vel[i]):
                return False
        return self._similar_separation(det)

    def _confirm(self, det: Detection) -> Detection:
        """Update the tracks with this frame's result and decide what is reported. Each LED has a track: where
        it was last found (reported or not) and its motion. An LED is reported only where it continues its track
        — found within the last max_gap_frames frames, and now within the gate of that position moved on at its
        velocity. A pair is also reported once its pair track (consistent separation, both within the gate of
        their predictions) has confirm_frames consecutive frames, or in the first frame of its track when its
        length is plausible (`_plausible_length`) and both LEDs continue their tracks or the pair is unambiguous
        (`_unambiguous`). A pair that does not continue the last frame's pair, one LED of
        which left its own track, and whose separation jumped from the last pair's (`_similar_separation`) starts
        no track: a wand's image length changes little in a frame, so one of the two is not the wand. A pair
        track whose one end stays still
        (moved less than static_px in all) while the other travels 4 × static_px is a light paired with an LED
        (a hand-held wand never pivots that exactly): it is dropped and the light remembered as static.
        Everything not reported is `unconfirmed`: dropped and counted, never guessed."""
        cfg = self.config
        if cfg.confirm_frames <= 1:  # no confirmation: every result as found (single-frame use, tests)
            self._prev = (det.uv1, det.uv2) if det.status == "both" else None
            return det
        found = (det.uv1, det.uv2) if det.status in ("both", "led1", "led2") else (None, None)
        continues = [uv is not None and self._continues(i, uv) for i, uv in enumerate(found)]
        for i, uv in enumerate(found):
            if uv is not None:
                area = (det.blob1, det.blob2)[i].area_px
                a = self._area[i]
                self._area[i] = a + 0.3 * (area - a) if continues[i] and a is not None else float(area)
                last = self._seen[i]
                gap = self._frames - last[2] if last is not None else 0
                vel = (uv - last[0]) / gap if last is not None and 0 < gap <= cfg.max_gap_frames else np.zeros(2)
                self._seen[i] = (uv, vel, self._frames)
        if det.status == "both":
            if self._consistent(det):
                self._vel = (det.uv1 - self._prev[0], det.uv2 - self._prev[1])
                self._travel = [self._travel[i] + math.hypot(*self._vel[i]) for i in range(2)]
                self._track += 1
            else:
                if self._prev is not None and not all(continues) and not self._similar_separation(det):
                    # an LED left its track and the pair's length jumped from the last frame's pair: a wand's image
                    # length changes little in a frame, so one of them is not the wand — neither starts a track
                    self._prev, self._track = None, 0
                    return Detection(None, None, "unconfirmed", det.mode, det.blobs)
                self._vel = (np.zeros(2), np.zeros(2))
                self._travel = [0.0, 0.0]
                self._track = 1
            self._prev = (det.uv1, det.uv2)
            self._extent = max(2.0, math.sqrt(max(det.blob1.area_px, det.blob2.area_px)))
            still = [i for i in range(2) if self._travel[i] < cfg.static_px]
            if len(still) == 1 and self._travel[1 - still[0]] > 4 * cfg.static_px:
                uv = self._prev[still[0]]
                self._static.append([float(uv[0]), float(uv[1]), None, cfg.static_frames, self._frames, True, None, 1])
                self._prev, self._track, self._seen = None, 0, [None, None]
                return Detection(None, None, "unconfirmed", det.mode, det.blobs)
            for i, uv in enumerate(self._prev):
                if self._travel[i] > cfg.min_track_travel_px:  # a moving LED slowing down must not become a light
                    self._static = [e for e in self._static if math.hypot(e[0] - uv[0], e[1] - uv[1]) > 1.0]
            if self._track >= cfg.confirm_frames:
                self._learn_colours(det)
                return det
            if self._plausible_length(det) and (all(continues) or self._unambiguous(det)):
                return det
            return Detection(None, None, "unconfirmed", det.mode, det.blobs)
        self._prev, self._track = None, 0
        if det.status in ("led1", "led2") and any(continues):
            return det
        if det.found:
            return Detection(None, None, "unconfirmed", det.mode, det.blobs)
        return det

    def _plausible_length(self, det: Detection) -> bool:
        """The LEDs are at most max_length_ratio of the larger blob's lit diameters apart."""
        diameter = 2 * math.sqrt(max(det.blob1.area_px, det.blob2.area_px) / math.pi)
        return math.hypot(*(det.uv1 - det.uv2)) <= self.config.max_length_ratio * diameter

    def _unambiguous(self, det: Detection) -> bool:
        """The whole frame was searched, its only LED candidates are the pair's two blobs, neither was already at
        its place in the previous frame (a light, not a waved LED), and each is clear of every other light
        (the gap between their lit regions at least the LED's own lit radius: its glow reaches about that far)."""
        if det.mode != "full" or sum(b.led is not None and b.reject is None for b in det.blobs) != 2:
            return False
        if id(det.blob1) in self._still or id(det.blob2) in self._still:
            return False
        for a in (det.blob1, det.blob2):
            ra = math.sqrt(a.area_px / math.pi)
            for b in det.blobs:
                if b is not det.blob1 and b is not det.blob2 and (
                        math.hypot(a.uv[0] - b.uv[0], a.uv[1] - b.uv[1]) < 2 * ra + math.sqrt(b.area_px / math.pi)):
                    return False
        return True

    def _continues(self, i: int, uv: np.ndarray) -> bool:
        """LED i was found within the last max_gap_frames frames and uv is within the gate of that position
        moved on at its velocity."""
        last = self._seen[i]
        if last is None:
            return False
        p, vel, frame = last
        gap = self._frames - frame
        if not 0 < gap <= self.config.max_gap_frames:
            return False
        return (math.hypot(uv[0] - p[0] - gap * vel[0], uv[1] - p[1] - gap * vel[1])
                <= self.config.gate_px + gap * math.hypot(*vel))

    def _predicted(self) -> tuple[np.ndarray, np.ndarray] | None:
        if self._prev is None:
            return None
        return (self._prev[0] + self._vel[0], self._prev[1] + self._vel[1])

    def _detect_roi(self, image: np.ndarray) -> Detection | None:
        cfg = self.config
        h, w = image.shape[:2]
        pred = self._predicted()
        wins = []
        for i in range(2):
            speed = math.hypot(self._vel[i][0], self._vel[i][1])
            half = int(min(max(3 * self._extent + speed + 6, cfg.roi_min_half_px), cfg.roi_max_half_px))
            u, v = pred[i]
            x0, y0 = max(int(u) - half, 0) & ~1, max(int(v) - half, 0) & ~1  # even: the full frame's half-res grid
            x1, y1 = min(int(u) + half + 1, w), min(int(v) + half + 1, h)
            if x1 - x0 < 3 or y1 - y0 < 3:
                return None
            wins.append((x0, y0, x1, y1))
        a, b = wins
        if a[0] <= b[2] and b[0] <= a[2] and a[1] <= b[3] and b[1] <= a[3]:  # overlapping: one window
            wins = [(min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))]
        return self._detect_windows(image, wins, "roi")

    # -- the detector proper --------------------------------------------------------------------
    def _contrast_mask(self, sub: np.ndarray, full: bool) -> tuple[np.ndarray, np.ndarray]:
        """The brightest channel V of `sub` (cv2.split + two cv2.max: a red or blue LED is dim in grey) and, at
        half resolution, the mask of candidate pixels: each 2 × 2 block's maximum (cv2.dilate, every
        second pixel: a one-pixel LED keeps its peak) at least bright_threshold and min_contrast above the mean of
        its contrast_window_px box — lights small against their surroundings, on a dark room or a bright wall
        alike (an absolute threshold alone finds the wall; a dark room's clutter edges have contrast but no
        light). Half resolution quarters the cost of the box filter and contour pass, the per-frame part of
        the detector; every candidate is then measured at full resolution. The full frame's go into reused
        buffers."""
        cfg = self.config
        h, w = sub.shape[:2]
        hh, wh = (h + 1) // 2, (w + 1) // 2
        if full:
            if self._bufs is None or self._bufs[0].shape != (h, w):
                self._bufs = [np.empty((h, w), np.uint8) for _ in range(4)] + [np.empty((hh, wh), np.uint8)
                                                                               for _ in range(3)]
            b, g, r, V, Vh, mean, mask = self._bufs
            cv2.split(sub, [b, g, r])
        else:
            b, g, r = cv2.split(sub)
            V = b
            Vh, mean, mask = (np.empty((hh, wh), np.uint8) for _ in range(3))
        cv2.max(b, g, dst=V)
        cv2.max(V, r, dst=V)
        cv2.dilate(V, _BLOCK2, dst=g, anchor=(0, 0), borderType=cv2.BORDER_REPLICATE)
        np.copyto(Vh, g[::2, ::2])  # Vh[i, j] = max V[2i:2i+2, 2j:2j+2]
        k = max(3, cfg.contrast_window_px // 2 | 1)
        cv2.boxFilter(Vh, -1, (k, k), dst=mean, borderType=cv2.BORDER_REPLICATE)
        cv2.subtract(Vh, mean, dst=mean)
        cv2.threshold(mean, cfg.min_contrast - 1, 255, cv2.THRESH_BINARY, dst=mean)
        cv2.threshold(Vh, cfg.bright_threshold - 1, 255, cv2.THRESH_BINARY, dst=mask)
        cv2.bitwise_and(mask, mean, dst=mask)
        return V, mask

    def _candidates(self, mask: np.ndarray, x0: int, y0: int, boxes: list, big: list) -> None:
        """Candidate boxes (frame pixels) of the half-resolution mask's external contours; the rims of large
        lights (boxes over 4 × max_area_px: a window's edge, a screen) are only listed, as `size`."""
        cfg = self.config
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        for c in contours:
            bx, by, bw, bh = cv2.boundingRect(c)
            bx, by, bw, bh = 2 * bx + x0, 2 * by + y0, 2 * bw, 2 * bh
            if bw * bh > 4 * cfg.max_area_px:
                big.append(Blob(np.array([bx + bw / 2, by + bh / 2]), bw * bh, 255, 0, 0, 0.0, 0.0, 1.0,
                                reject="size"))
            else:
                boxes.append((bx, by, bw, bh))

    def _detect_windows(self, image: np.ndarray, windows, mode: str) -> Detection:
        cfg = self.config
        boxes: list[tuple[int, int, int, int]] = []
        owners: list[tuple[np.ndarray, int, int]] = []  # (brightest channel, its origin) each box was found in
        big: list[Blob] = []
        for x0, y0, x1, y1 in windows:
            V, mask = self._contrast_mask(image[y0:y1, x0:x1], full=mode == "full")
            n = len(boxes)
            self._candidates(mask, x0, y0, boxes, big)
            owners += [(V, x0, y0)] * (len(boxes) - n)
        colours = (cfg.led1, cfg.led2)
        # a known static light's candidate box found again where it was: the same light, not analysed again
        # (a lamp, a screen, an indicator cost nothing per frame; an LED over one changes its box)
        cached = {e[6]: e for e in self._static if e[5] and e[6] is not None}
        blobs, blob_boxes = [], []
        for box, owner, others in zip(boxes, owners, _overlaps(boxes), strict=True):
            e = cached.get(box)
            if e is not None:
                b = Blob(np.array([e[0], e[1]]), e[7], 255, 0, 0, 0.0, 0.0, 1.0, reject="static")
            else:
                b = analyse_led(image, box, cfg, colours, *owner, others=others)
            if b.reject != "dim":  # "dim": not a light (texture, an edge, noise on a bright wall)
                blobs.append(b)
                blob_boxes.append(box)
                if len(blobs) > cfg.max_candidates:
                    return Detection(None, None, "too_bright", mode, [])
        if any(m[0] >= cfg.colour_learn_frames for m in self._hue):
            self._classify(blobs)
        blobs += big
        blob_boxes += [None] * len(big)
        # while warming up, "still at last frame's place" is all the evidence there is
        warming = cfg.warmup and self._frames < cfg.static_frames
        static = self._update_static(blobs, blob_boxes, windows, 2 if warming else cfg.static_frames)
        known = [(e[0], e[1]) for e in self._static if e[5]]
        for bi, b in enumerate(blobs):  # an LED passing over a known light merges with it: its centre is not the LED's
            if b.led is not None and bi not in static and known:
                r = math.sqrt(max(b.area_px, 1) / math.pi) + 1.0
                if any(math.hypot(ku - b.uv[0], kv - b.uv[1]) <= r for ku, kv in known):
                    b.led, b.reject = None, "merged"
        for b in blobs:  # an LED that suddenly grew where its track continues has merged with another light
            if b.led is not None and b.reject is None:
                a = self._area[b.led - 1]
                if a is not None and b.area_px > cfg.max_area_growth * a and self._continues(b.led - 1, b.uv):
                    b.led, b.reject = None, "merged"
        self._follow_colourless(blobs, static)
        return self._pair(blobs, mode, static)

    def _follow_colourless(self, blobs: list[Blob], static: set[int]) -> None:
        """An LED its track follows whose colour is lost in this frame: a real sensor's core clips white, and over a
        background of the LED's own colour (a green LED on a green poster) the halo adds no hue either. Where an
        LED has no candidate of its colour, the one blob rejected for its colour alone (`saturation`, `colour`)
        that continues the LED's own track (within the gate of its prediction) and not the other LED's, with the
        track's lit area (within 1 / max_area_growth .. max_area_growth ×), is taken as that LED; two such: none.
        Its hue does not update the LED's colour model."""
        cfg = self.config
        for i in range(2):
            a = self._area[i]
            if a is None or self._seen[i] is None or any(b.led == i + 1 and b.reject is None for b in blobs):
                continue
            follow = [b for bi, b in enumerate(blobs) if b.reject in ("saturation", "colour") and bi not in static
                      and a / cfg.max_area_growth <= b.area_px <= cfg.max_area_growth * a
                      and self._continues(i, b.uv) and not self._continues(1 - i, b.uv)]
            if len(follow) == 1:
                follow[0].led, follow[0].reject, follow[0].followed = i + 1, None, True

    def _pair(self, blobs: list[Blob], mode: str, static: set[int]) -> Detection:
        cfg = self.config
        pred = self._predicted()
        gate = [cfg.gate_px + math.hypot(self._vel[i][0], self._vel[i][1]) for i in range(2)]

        def dist(b: Blob, p) -> float:
            return math.hypot(b.uv[0] - p[0], b.uv[1] - p[1])

        static_ids = {id(blobs[i]) for i in static}
        cands: list[list[Blob]] = []
        for led in (1, 2):
            c = [b for b in blobs if b.led == led]
            moving = [b for b in c if id(b) not in static_ids]
            # the wand is waved: moving candidates beat static ones; a static light is only an LED that
            # the tracker followed as it slowed down
            # the wand is waved: moving candidates beat static ones; a static one is kept only where the tracker
            # predicts an LED that has moved during the track (it slowed down) — never a track that began on a light
            c = moving or [b for b in c if pred is not None and self._travel[led - 1] > cfg.min_track_travel_px
                           and dist(b, pred[led - 1]) <= gate[led - 1]]
            for b in blobs:
                if b.led == led and id(b) in static_ids and b not in c:
                    b.reject = "static"
            if pred is not None:
                near = [b for b in c if dist(b, pred[led - 1]) <= gate[led - 1]]
                c = near if (near or mode == "roi") else c
            cands.append(c)
        c1, c2 = cands
        prev_sep = (math.hypot(*(self._prev[0] - self._prev[1]))) if self._prev is not None else None

        def plausible(a: Blob, b: Blob, strict: bool) -> bool:
            if id(a) in static_ids and id(b) in static_ids:
                return False  # both ends still: not a wand being waved
            sep = math.hypot(a.uv[0] - b.uv[0], a.uv[1] - b.uv[1])
            if not cfg.min_separation_px <= sep <= cfg.max_separation_px:
                return False
            if strict and prev_sep:
                return 1 / cfg.max_separation_change <= sep / prev_sep <= cfg.max_separation_change
            return True

        pairs = [(a, b) for a in c1 for b in c2 if plausible(a, b, False)]
        if len(pairs) > 1:  # tie-break with the tracked pair's separation
            pairs = [(a, b) for a, b in pairs if plausible(a, b, True)]
        if len(pairs) == 1:
            a, b = pairs[0]
            return Detection(a.uv, b.uv, "both", mode, blobs, a, b)
        if len(pairs) > 1:
            return Detection(None, None, "ambiguous", mode, blobs)
        if len(c1) == 1 and not c2:
            return Detection(c1[0].uv, None, "led1", mode, blobs, c1[0], None)
        if len(c2) == 1 and not c1:
            return Detection(None, c2[0].uv, "led2", mode, blobs, None, c2[0])
        if not c1 and not c2:
            return Detection(None, None, "none", mode, blobs)
        return Detection(None, None, "ambiguous", mode, blobs)


def analyse_blob(image: np.ndarray, box, boxes, j: int, cfg, colours, g=None, ox: int = 0, oy: int = 0) -> Blob:
    """Candidate `box` (x, y, w, h; j-th of `boxes`, whose light is kept out of it) of a BGR image: its sub-pixel
    centroid, size, shape and the colour of the light it adds, classified as the nearest of `colours` (Blob.led =
    its index + 1) or rejected. `cfg` carries the thresholds (DetectorConfig's names); `g` is the grey of the
    3-channel threshold mask the box was found in (origin ox, oy), for the white-core early out."""
    bx, by, bw, bh = box
    if bw * bh > 4 * cfg.max_area_px:  # far too large to be an LED: skip the analysis
        return Blob(np.array([bx + bw / 2, by + bh / 2]), bw * bh, 255, 0, 0, 0.0, 0.0, 1.0, reject="size")
    if g is not None:  # cheap early out: grey of the 3-channel mask is 255 where all channels clip (white)
        gb = g[by - oy:by - oy + bh, bx - ox:bx - ox + bw]
        n_white = cv2.countNonZero(cv2.inRange(gb, 255, 255))
        if n_white > cfg.max_white_fraction * cv2.countNonZero(gb) and n_white >= 4:
            return Blob(np.array([bx + bw / 2, by + bh / 2]), bw * bh, 255, n_white, n_white, 0.0, 0.0, 1.0,
                        reject="saturation")
    h, w = image.shape[:2]
    pad = 3  # the half-maximum region reaches ~1 px beyond the bright-threshold box
    x0, y0 = max(bx - pad, 0), max(by - pad, 0)
    x1, y1 = min(bx + bw + pad, w), min(by + bh + pad, h)
    hsv = cv2.cvtColor(image[y0:y1, x0:x1], cv2.COLOR_BGR2HSV)
    V = cv2.extractChannel(hsv, 2)
    for k, (qx, qy, qw, qh) in enumerate(boxes if len(boxes) > 1 else ()):  # keep neighbours' light out
        if k != j and qx < x1 and qx + qw > x0 and qy < y1 and qy + qh > y0:
            V[max(qy - y0, 0):max(qy + qh - y0, 0), max(qx - x0, 0):max(qx + qw - x0, 0)] = 0
    vmin, vmax, _, _ = cv2.minMaxLoc(V)
    half = int(vmin + cfg.half_max_fraction * (vmax - vmin))
    W = cv2.subtract(V, half)
    m = cv2.moments(W)
    if m["m00"] <= 0:
        return Blob(np.array([bx + bw / 2, by + bh / 2]), 0, int(vmax), 0, 0, 0.0, 0.0, 1.0, reject="size")
    u = m["m10"] / m["m00"] + x0
    v = m["m01"] / m["m00"] + y0
    mu20, mu02, mu11 = m["mu20"] / m["m00"], m["mu02"] / m["m00"], m["mu11"] / m["m00"]
    tr, det = mu20 + mu02, mu20 * mu02 - mu11 * mu11
    disc = math.sqrt(max(tr * tr / 4 - det, 0.0))
    elong = math.sqrt((tr / 2 + disc) / max(tr / 2 - disc, 1e-6))
    area = cv2.countNonZero(W)
    # the blob's colour is the light it adds to its surroundings (mean inside minus mean around), so a
    # green LED in front of a red poster is still green; a white-clipped core carries no colour
    patch = image[y0:y1, x0:x1]
    inside = cv2.mean(patch, mask=W)
    around = cv2.mean(patch, mask=cv2.compare(W, 0, cv2.CMP_EQ)) if area < W.size else (0.0, 0.0, 0.0)
    eb, eg, er = (max(inside[c] - around[c], 0.0) for c in range(3))
    hue_deg, excess_sat, _ = _hsv_deg(er, eg, eb)
    dists = [hue_distance_deg(hue_deg, c.hue_deg) for c in colours]
    nearest = int(np.argmin(dists))
    blob = Blob(np.array([u, v]), area, int(vmax), 0, 0, hue_deg, excess_sat, elong)
    if area < cfg.min_area_px or area > cfg.max_area_px:
        blob.reject = "size"
    elif elong > cfg.max_elongation:
        blob.reject = "shape"
    elif excess_sat < cfg.min_excess_saturation:
        blob.reject = "saturation"
    elif dists[nearest] > cfg.hue_tolerance_deg:
        blob.reject = "colour"
    else:
        blob.white_px = cv2.countNonZero(cv2.inRange(hsv, (0, 0, 250), (179, 60, 255)))
        if blob.white_px > cfg.max_white_fraction * area:
            blob.reject = "saturation"
        else:
            blob.led = nearest + 1
            blob.saturated_px = cv2.countNonZero(cv2.inRange(V, 250, 255))
    return blob


_BLOCK2 = np.ones((2, 2), np.uint8)
_DISC5 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
_DISC9 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (9, 9))
_SUM3 = np.ones((1, 3), np.float32)  # cv2.transform: a 3-channel pixel's channel sum
_PAD = 5  # an analysed patch is the candidate's box + this: room for its half-maximum region, a ring, a border


def _overlaps(boxes: list[tuple[int, int, int, int]]) -> list[list[tuple[int, int, int, int]]]:
    """For each box, the other boxes that reach into its padded patch (their light is kept out of it)."""
    if len(boxes) < 2:
        return [[] for _ in boxes]
    if len(boxes) <= 8:  # the ROI windows' few candidates: plain loops beat the array set-up
        pads = [(x - _PAD, y - _PAD, x + w + _PAD, y + h + _PAD) for x, y, w, h in boxes]
        return [[q for k, q in enumerate(boxes) if k != i and q[0] < x1 and q[0] + q[2] > x0 and q[1] < y1
                 and q[1] + q[3] > y0] for i, (x0, y0, x1, y1) in enumerate(pads)]
    a = np.array(boxes)
    x0, y0, x1, y1 = a[:, 0] - _PAD, a[:, 1] - _PAD, a[:, 0] + a[:, 2] + _PAD, a[:, 1] + a[:, 3] + _PAD
    hit = ((a[None, :, 0] < x1[:, None]) & (a[None, :, 0] + a[None, :, 2] > x0[:, None])
           & (a[None, :, 1] < y1[:, None]) & (a[None, :, 1] + a[None, :, 3] > y0[:, None]))
    np.fill_diagonal(hit, False)
    out: list[list[tuple[int, int, int, int]]] = [[] for _ in boxes]
    for i, k in zip(*np.nonzero(hit), strict=True):
        out[i].append(boxes[k])
    return out


def analyse_led(image: np.ndarray, box, cfg: DetectorConfig, colours, V: np.ndarray | None = None,
                ox: int = 0, oy: int = 0, others=()) -> Blob:
    """Candidate `box` (x, y, w, h, frame pixels) of a BGR image as an LED: what is physically there, not what an
    ideal sensor would show. `V` is the image's brightest channel, or a window of it at origin (ox, oy) that
    the patch stays inside (None: computed); `others` are neighbouring candidates' boxes, whose light is kept
    out. Classified as the nearest of `colours` (Blob.led = its index + 1) or rejected (Blob.reject).

    * patch: the box + 4 px. Reject "dim" (peak below bright_threshold, or less than min_contrast above the
      patch minimum — one OpenCV call, which drops noise specks on a bright wall before anything else — or
      above the background, the median of the patch border's brightest channel: a bright wall is not light);
    * weights: brightest channel − (background + half_max_fraction × (peak − background)), clipped at 0: the
      centroid is their first moment (a clipped plateau is symmetric, so it stays unbiased), area (pixels
      > 0) and elongation (√ of the second moments' eigenvalue ratio) come from them. A patch border more
      than 20 % above half-maximum is part of something larger (`size`);
    * colour: the weighted mean (the same weights) of the light the blob adds: pixel − the mean of a ring 1–2
      px outside the lit region, leaving out pixels where two or more channels clip (a real sensor's
      saturated core reads white, cyan-white or yellow there: its hue is lost). The ring surrounds the
      centroid evenly, so an LED on a poster's corner is compared with the corner's colours in the
      proportions it covers them (a patch border's median picks one of them: a small red LED over a
      blue-and-green corner read 45° off); the weights put the colour where the LED's own light dominates:
      the core where it keeps its hue, the inner halo where the core clipped to white;
    * reject size, shape (glints and reflections are streaks), saturation (white lamps), colour."""
    bx, by, bw, bh = box
    if V is None:
        V, ox, oy = image.max(axis=2), 0, 0
    h, w = V.shape
    x0, y0 = max(bx - _PAD, ox), max(by - _PAD, oy)
    x1, y1 = min(bx + bw + _PAD, ox + w), min(by + bh + _PAD, oy + h)
    patch = image[y0:y1, x0:x1]
    Vp = V[y0 - oy:y1 - oy, x0 - ox:x1 - ox]
    vlow, vmax, _, _ = cv2.minMaxLoc(Vp)
    if vmax < cfg.bright_threshold or vmax - vlow < cfg.min_contrast:
        return Blob(np.array([bx + bw / 2, by + bh / 2]), 0, int(vmax), 0, 0, 0.0, 0.0, 1.0, reject="dim")
    vb = np.concatenate((Vp[0], Vp[-1], Vp[1:-1, 0], Vp[1:-1, -1]))
    mid = len(vb) // 2
    vbg = float(np.partition(vb, mid)[mid])
    if others:  # keep neighbours' light out (a copy: Vp is a view of the frame's brightest channel)
        Vp = Vp.copy()
        others = [(max(qx - x0, 0), max(qy - y0, 0), max(qx + qw - x0, 0), max(qy + qh - y0, 0))
                  for qx, qy, qw, qh in others]
        for ax0, ay0, ax1, ay1 in others:
            Vp[ay0:ay1, ax0:ax1] = 0
        vmax = cv2.minMaxLoc(Vp)[1]
        vb = np.concatenate((Vp[0], Vp[-1], Vp[1:-1, 0], Vp[1:-1, -1]))
    if vmax - vbg < cfg.min_contrast:
        return Blob(np.array([bx + bw / 2, by + bh / 2]), 0, int(vmax), 0, 0, 0.0, 0.0, 1.0, reject="dim")
    half = int(vbg + cfg.half_max_fraction * (vmax - vbg))
    if np.count_nonzero(vb > half) > 0.2 * len(vb):  # part of something larger: a corner, an edge
        return Blob(np.array([bx + bw / 2, by + bh / 2]), 0, int(vmax), 0, 0, 0.0, 0.0, 1.0, reject="size")
    W = cv2.subtract(Vp, half)
    m = cv2.moments(W)
    m00 = m["m00"]
    if m00 <= 0:
        return Blob(np.array([bx + bw / 2, by + bh / 2]), 0, int(vmax), 0, 0, 0.0, 0.0, 1.0, reject="size")
    mu20, mu02, mu11 = m["mu20"] / m00, m["mu02"] / m00, m["mu11"] / m00
    tr, det = mu20 + mu02, mu20 * mu02 - mu11 * mu11
    disc = math.sqrt(max(tr * tr / 4 - det, 0.0))
    elong = math.sqrt((tr / 2 + disc) / max(tr / 2 - disc, 1e-6))
    area = cv2.countNonZero(W)
    blob = Blob(np.array([m["m10"] / m00 + x0, m["m01"] / m00 + y0]), area, int(vmax), 0, 0, 0.0, 0.0, elong)
    if area < cfg.min_area_px or area > cfg.max_area_px:
        blob.reject = "size"
        return blob
    # centroid noise: each lit pixel's weight carries the pixel noise σ_V (the border's robust spread, an upper
    # bound where the border has texture), so σ_u² = σ_V² Σ (x − u)² / m00² over the lit pixels
    mad = float(np.median(np.abs(vb.astype(np.float32) - vbg)))
    if mad > 0:
        ml = cv2.moments(W, binaryImage=True)
        cu, cv_ = m["m10"] / m00, m["m01"] / m00
        spread = (ml["m20"] - 2 * cu * ml["m10"] + cu * cu * ml["m00"]
                  + ml["m02"] - 2 * cv_ * ml["m01"] + cv_ * cv_ * ml["m00"]) / 2
        blob.centroid_sigma_px = 1.4826 * mad * math.sqrt(max(spread, 0.0)) / m00
    if elong > cfg.max_elongation:
        blob.reject = "shape"
        return blob
    # colour: the LED's light, weighted by its excess over the ring, inside the lit region + 2 px (a clipped
    # core's halo); the ring, 2-4 px outside the lit region, is the background under it
    lit = cv2.threshold(W, 0, 255, cv2.THRESH_BINARY)[1]
    inner = cv2.dilate(lit, _DISC5)
    ring = cv2.subtract(cv2.dilate(lit, _DISC9), inner)
    for ax0, ay0, ax1, ay1 in others:
        ring[ay0:ay1, ax0:ax1] = 0
    if cv2.countNonZero(ring) >= 4:
        ref = cv2.mean(patch, mask=ring)
        vref = max(ref[:3])
    else:  # no room for a ring: the border's per-channel median
        border = np.concatenate((patch[0], patch[-1], patch[1:-1, 0], patch[1:-1, -1]))
        ref = np.partition(border, mid, axis=0)[mid].tolist()
        vref = vbg
    Wt = cv2.bitwise_and(cv2.subtract(Vp, int(vref)), inner)
    n_clipped = None
    if vmax >= 250:
        n_clipped = cv2.transform(cv2.threshold(patch, 249, 1, cv2.THRESH_BINARY)[1], _SUM3)
        Wt = cv2.subtract(Wt, cv2.compare(n_clipped, 2, cv2.CMP_GE))  # two or more channels clipped: no hue
    wf = Wt.reshape(-1).astype(np.float32)
    wsum = float(wf.sum())
    if wsum <= 0:
        blob.reject = "saturation"  # every lit pixel clipped in two or more channels: no colour left
        return blob
    sb, sg, sr = (wf @ patch.reshape(-1, 3).astype(np.float32)).tolist()
    eb, eg, er = max(sb / wsum - ref[0], 0.0), max(sg / wsum - ref[1], 0.0), max(sr / wsum - ref[2], 0.0)
    blob.hue_deg, blob.saturation, _ = _hsv_deg(er, eg, eb)
    dists = [hue_distance_deg(blob.hue_deg, c.hue_deg) for c in colours]
    nearest = min(range(len(dists)), key=dists.__getitem__)
    if blob.saturation < cfg.min_excess_saturation:
        blob.reject = "saturation"
    elif dists[nearest] > cfg.hue_tolerance_deg:
        blob.reject = "colour"
    else:
        blob.led = nearest + 1
        if n_clipped is not None:
            blob.saturated_px = cv2.countNonZero(n_clipped)
            blob.white_px = cv2.countNonZero(cv2.compare(n_clipped, 3, cv2.CMP_EQ))
    return blob


def _hsv_deg(r: float, g: float, b: float) -> tuple[float, float, float]:
    """Hue (degrees), saturation (0..1), value of a non-negative RGB triple."""
    mx, mn = max(r, g, b), min(r, g, b)
    if mx <= 0:
        return 0.0, 0.0, 0.0
    d = mx - mn
    if d <= 0:
        return 0.0, 0.0, mx
    if mx == r:
        h = ((g - b) / d) % 6.0
    elif mx == g:
        h = (b - r) / d + 2.0
    else:
        h = (r - g) / d + 4.0
    return 60.0 * h, d / mx, mx
