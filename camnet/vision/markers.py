"""The target-marker detector: one BGR frame → every glowing coloured marker in it, with its colour.

A marker is a diffused LED a target carries (a cap light, a badge). Candidates and their analysis are the wand
detector's (`camnet.vision.detector.analyse_blob`: bright pixels, the half-maximum centroid, the colour of the light
a blob adds to its surroundings); there is no pairing: every blob of a configured colour is a detection, and several
markers of one colour are several detections (which target each is, is the tracker's data association). Markers
are larger in the image than wand LEDs (a zoomed camera close to a person), so the size limit is wider.

Pure: no I/O; OpenCV and numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from camnet.errors import InputError
from camnet.vision.colours import MARKER_COLOURS, LedColour, hue_distance_deg, parse_colour
from camnet.vision.detector import Blob, analyse_blob


@dataclass(frozen=True)
class MarkerConfig:
    colours: tuple[LedColour, ...] = field(default_factory=lambda: tuple(parse_colour(c) for c in MARKER_COLOURS))
    bright_threshold: int = 200  # a candidate pixel's brightest channel is at least this (0..255)
    hue_tolerance_deg: float = 25.0  # a blob is of a colour within this hue distance (colours 60° apart)
    min_excess_saturation: float = 0.4  # saturation (0..1) of the light a blob adds; below: a white light
    max_white_fraction: float = 0.5  # share of colourless clipped pixels above which a blob is a white light
    half_max_fraction: float = 0.5
    min_area_px: int = 2
    max_area_px: int = 40000  # a 10 cm marker 3 m from a camera zoomed to f = 2000 px is ~ 20 000 px
    max_elongation: float = 3.0  # a marker is round; motion blur at 1-5 images/s of walking people is short
    max_candidates: int = 400  # more bright blobs than this: the frame is reported as too bright

    def validate(self) -> None:
        if not self.colours:
            raise InputError("at least one marker colour is needed", where="markers")
        for i, a in enumerate(self.colours):
            for b in self.colours[i + 1:]:
                if hue_distance_deg(a.hue_deg, b.hue_deg) < 2 * self.hue_tolerance_deg:
                    raise InputError(f"marker colours {a.name} and {b.name} are closer than twice the hue tolerance "
                                     f"({self.hue_tolerance_deg:g}°)", where="markers")
        if self.min_area_px < 1 or self.max_area_px < self.min_area_px:
            raise InputError("need 1 ≤ min_area_px ≤ max_area_px", where="markers")


@dataclass
class MarkerDetection:
    uv: np.ndarray  # (n, 2) sub-pixel centroids (distorted pixels, as seen)
    colour: np.ndarray  # (n,) index into MarkerConfig.colours
    status: str  # "ok" | "too_bright"
    blobs: list[Blob]  # every analysed candidate, with its classification or rejection


class MarkerDetector:
    def __init__(self, config: MarkerConfig | None = None) -> None:
        self.config = config or MarkerConfig()
        self.config.validate()

    def detect(self, image: np.ndarray) -> MarkerDetection:
        cfg = self.config
        _, m3 = cv2.threshold(image, cfg.bright_threshold - 1, 255, cv2.THRESH_BINARY)
        g = cv2.cvtColor(m3, cv2.COLOR_BGR2GRAY)
        contours, _ = cv2.findContours(g, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        if len(contours) > cfg.max_candidates:
            return MarkerDetection(np.zeros((0, 2)), np.zeros(0, int), "too_bright", [])
        boxes = [cv2.boundingRect(c) for c in contours]
        blobs = [analyse_blob(image, box, boxes, j, cfg, cfg.colours, g) for j, box in enumerate(boxes)]
        found = [b for b in blobs if b.led is not None]
        uv = np.array([b.uv for b in found]).reshape(-1, 2)
        return MarkerDetection(uv, np.array([b.led - 1 for b in found], int), "ok", blobs)
