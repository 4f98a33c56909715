"""The LED wand detector: one BGR frame → the image coordinates of LED 1 and LED 2 (or fewer, or none).

Pipeline (docs/detector.md):

1. candidates: pixels whose brightest channel reaches `bright_threshold` (one 3-channel threshold, a grey
   conversion of that mask as a per-pixel OR, external contours) — in the whole frame, or in ROI mode only
   in windows around where the tracker predicts the LEDs;
2. each candidate's small patch: HSV; background = the patch minimum, peak = its maximum; the centroid is
   the first moment of (value − half-maximum) over the patch (sub-pixel, symmetric blobs are unbiased even
   when the core is clipped); area, elongation from the second moments, the share of pixels of each
   configured hue with enough saturation;
3. rejection of implausible blobs (size, shape, saturation / colour, mixed colours of merged LEDs);
4. pairing: one candidate per colour whose separation is plausible (and near the prediction when tracking);
   several plausible pairings → the frame is *ambiguous* and dropped, never guessed.

Pure: no I/O; OpenCV and numpy only.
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
    bright_threshold: int = 200  # a candidate pixel's brightest channel is at least this (0..255)
    hue_tolerance_deg: float = 30.0  # a blob is of an LED's colour within this hue distance
    min_excess_saturation: float = 0.4  # saturation (0..1) of the light a blob adds; below: a white light
    max_white_fraction: float = 0.5  # share of colourless clipped pixels above which a blob is a white light
    half_max_fraction: float = 0.5  # centroid weights: value above background + this × (peak − background)
    min_area_px: int = 2  # lit pixels (above half-maximum)
    max_area_px: int = 600
    max_elongation: float = 5.0  # sqrt of the ratio of second-moment eigenvalues (motion blur stretches blobs)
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
    reject: str | None = None  # why it is not an LED candidate


@dataclass
class Detection:
    uv1: np.ndarray | None
    uv2: np.ndarray | None
    status: str  # "both" | "led1" | "led2" | "none" | "ambiguous" | "too_bright" | "warmup"
    mode: str  # "full" | "roi" (the pass that produced the result)
    blobs: list[Blob]  # every analysed candidate, with its classification or rejection
    blob1: Blob | None = None
    blob2: Blob | None = None

    @property
    def found(self) -> int:
        return (self.uv1 is not None) + (self.uv2 is not None)


class WandDetector:
    """Stateful only for ROI tracking; `reset()` forgets the track. Not thread-safe (reuses buffers)."""

    def __init__(self, config: DetectorConfig | None = None) -> None:
        self.config = cfg = config or DetectorConfig()
        cfg.validate()
        self._m3: np.ndarray | None = None
        self._g: np.ndarray | None = None
        self._prev: tuple[np.ndarray, np.ndarray] | None = None
        self._vel = (np.zeros(2), np.zeros(2))
        self._extent = 3.0
        self.stats = {"full": 0, "roi": 0, "roi_fallback": 0}
        self._static: list[list[float]] = []  # [u, v, led, consecutive full passes seen]
        self._frames = 0  # since start or reset()

    def reset(self) -> None:
        self._prev = None
        self._static = []
        self._frames = 0

    def _update_static(self, blobs: list[Blob], windows, min_count: int) -> set[int]:
        """Match this pass's classified blobs to remembered positions; return the indices of static ones.
        Remembered positions inside the searched windows that were not seen again are forgotten."""
        cfg = self.config
        seen = [False] * len(self._static)
        static = set()
        for bi, b in enumerate(blobs):
            if b.led is None:
                continue
            for si, e in enumerate(self._static):
                if e[2] == b.led and abs(e[0] - b.uv[0]) <= cfg.static_px and abs(e[1] - b.uv[1]) <= cfg.static_px:
                    e[3] += 1
                    seen[si] = True
                    if e[3] >= min_count:
                        static.add(bi)
                    break
            else:
                self._static.append([float(b.uv[0]), float(b.uv[1]), b.led, 1])
                seen.append(True)

        def searched(e) -> bool:
            return any(x0 <= e[0] < x1 and y0 <= e[1] < y1 for x0, y0, x1, y1 in windows)

        for e, s in zip(self._static, seen, strict=True):
            if not s and searched(e):
                e[3] //= 2  # hysteresis: a light missed once (noise, the wand passing over it) stays known
        self._static = [e for e in self._static if e[3] > 0][-256:]
        return static

    # -- public -------------------------------------------------------------------------------
    def detect(self, image: np.ndarray) -> Detection:
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise InputError(f"expected an (H, W, 3) uint8 BGR image, found {image.shape} {image.dtype}",
                             where="detector")
        cfg = self.config
        self._frames += 1
        if cfg.roi and self._prev is not None:
            det = self._detect_roi(image)
            if det is not None and det.status == "both":
                self.stats["roi"] += 1
                self._update(det)
                return det
            self.stats["roi_fallback"] += 1
        det = self._detect_windows(image, [(0, 0, image.shape[1], image.shape[0])], "full")
        self.stats["full"] += 1
        if cfg.warmup and self._frames == 1 and det.found:
            # a static indicator pair would pass every test on the very first frame: see it twice first
            det = Detection(None, None, "warmup", "full", det.blobs)
        self._update(det)
        return det

    # -- tracking -----------------------------------------------------------------------------
    def _update(self, det: Detection) -> None:
        if det.status == "both":
            if self._prev is not None:
                self._vel = (det.uv1 - self._prev[0], det.uv2 - self._prev[1])
            else:
                self._vel = (np.zeros(2), np.zeros(2))
            self._prev = (det.uv1, det.uv2)
            self._extent = max(2.0, math.sqrt(max(det.blob1.area_px, det.blob2.area_px)))
        else:
            self._prev = None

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
            x0, y0 = max(int(u) - half, 0), max(int(v) - half, 0)
            x1, y1 = min(int(u) + half + 1, w), min(int(v) + half + 1, h)
            if x1 - x0 < 3 or y1 - y0 < 3:
                return None
            wins.append((x0, y0, x1, y1))
        a, b = wins
        if a[0] <= b[2] and b[0] <= a[2] and a[1] <= b[3] and b[1] <= a[3]:  # overlapping: one window
            wins = [(min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))]
        return self._detect_windows(image, wins, "roi")

    # -- the detector proper --------------------------------------------------------------------
    def _detect_windows(self, image: np.ndarray, windows, mode: str) -> Detection:
        cfg = self.config
        boxes: list[tuple[int, int, int, int]] = []
        owners = []  # (mask, window origin) each box was found in
        for x0, y0, x1, y1 in windows:
            sub = image[y0:y1, x0:x1]
            if mode == "full":
                if self._m3 is None or self._m3.shape != sub.shape:
                    self._m3 = np.empty_like(sub)
                    self._g = np.empty(sub.shape[:2], np.uint8)
                cv2.threshold(sub, cfg.bright_threshold - 1, 255, cv2.THRESH_BINARY, dst=self._m3)
                cv2.cvtColor(self._m3, cv2.COLOR_BGR2GRAY, dst=self._g)
                g = self._g
            else:
                _, m3 = cv2.threshold(sub, cfg.bright_threshold - 1, 255, cv2.THRESH_BINARY)
                g = cv2.cvtColor(m3, cv2.COLOR_BGR2GRAY)
            contours, _ = cv2.findContours(g, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            if len(contours) > cfg.max_candidates:
                return Detection(None, None, "too_bright", mode, [])
            for c in contours:
                bx, by, bw, bh = cv2.boundingRect(c)
                boxes.append((bx + x0, by + y0, bw, bh))
                owners.append((g, x0, y0))
        colours = (cfg.led1, cfg.led2)
        blobs = [analyse_blob(image, box, boxes, j, cfg, colours, *owners[j]) for j, box in enumerate(boxes)]
        # while warming up, "still at last frame's place" is all the evidence there is
        warming = cfg.warmup and self._frames < cfg.static_frames
        static = self._update_static(blobs, windows, 2 if warming else cfg.static_frames)
        return self._pair(blobs, mode, static)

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
            c = moving or [b for b in c if pred is not None and dist(b, pred[led - 1]) <= gate[led - 1]]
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
