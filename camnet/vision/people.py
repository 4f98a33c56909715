"""The people detector: one BGR frame → every standing person in it, as the point on the floor between their feet.

OpenCV's HOG descriptor with its built-in people detector (Dalal and Triggs' linear SVM, trained on upright
pedestrians; its weights ship inside OpenCV, nothing is downloaded; in OpenCV 5 it is in the contrib build,
`opencv-contrib-python-headless`). Windows of 64 × 128 pixels slide over the image at scales `scale` apart and
overlapping hits are grouped (`detectMultiScale`). A detection's feet are at `foot_fraction` of its window's
height (the point on the floor the tracker measures, height 0) and the person is `height_fraction` of it tall.

Defaults, measured by tests/bench/bench_people.py on `mock://targets?bodies=true` frames (3 cameras × 10 views,
widest to a quarter of the zoom range, people 100-200 px tall; chosen on seed 1's walks, checked on seed 2's):
the feet sit at 0.805 of the window, the person is 0.61 of it tall; on seed 2, 54 % of the people wholly in the
frame are found (seed 1: 54 %), 1 of 44 detections is no person (seed 1: 2 of 46), the feet's error is −0.01 /
−0.004 of the person's height (bias u, v) with sd 0.083 / 0.056 (the tracker's `size_fraction` ≈ 0.07). The
detector's own training crops put the feet at 112/128 = 0.875 with people 96/128 tall: real people in a real
camera's frames may sit differently in the window (check with hil/ before trusting the feet's row). People seen
from above lean towards the image's nadir, which the upright-trained SVM misses more often. ~0.1 s per
640 × 480 frame.

People shorter than ~80 pixels are below the window's scale; `upsample` enlarges the image first (the cost grows
with its square).

Pure: no I/O; OpenCV and numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from camnet.errors import InputError


@dataclass(frozen=True)
class PeopleConfig:
    hit_threshold: float = -0.3  # the SVM margin a window needs (OpenCV's 0 finds 48 % / 41 %, seeds 1 / 2)
    min_score: float = 0.25  # a grouped detection's score below this is dropped (it held most wrong ones)
    win_stride_px: int = 8
    padding_px: int = 8
    scale: float = 1.05  # between the pyramid's levels
    group_threshold: float = 2.0  # hits a group needs (OpenCV's finalThreshold)
    upsample: float = 1.0  # enlarge the image by this first, for people under ~80 px
    foot_fraction: float = 0.805  # the feet's row in a detection's window, as a fraction of its height
    height_fraction: float = 0.61  # the person's height in the window

    def validate(self) -> None:
        if not self.scale > 1.0:
            raise InputError(f"people.scale must be > 1, found {self.scale}", where="people")
        if not self.upsample >= 1.0:
            raise InputError(f"people.upsample must be ≥ 1, found {self.upsample}", where="people")
        if not (0.0 < self.foot_fraction <= 1.0 and 0.0 < self.height_fraction <= 1.0):
            raise InputError("people.foot_fraction and height_fraction must be in (0, 1]", where="people")
        if self.win_stride_px < 1 or self.padding_px < 0:
            raise InputError("people.win_stride_px must be ≥ 1 and padding_px ≥ 0", where="people")


@dataclass
class PeopleDetection:
    uv: np.ndarray  # (n, 2) the feet's point in pixels (distorted, as seen)
    height_px: np.ndarray  # (n,) the person's height in the image
    boxes: np.ndarray  # (n, 4) the detector's windows: x, y, width, height (pixels)
    scores: np.ndarray  # (n,) their SVM scores


def hog_people_detector():
    """OpenCV's HOG descriptor armed with its default people detector; a clear error where the build lacks it."""
    import cv2

    if not hasattr(cv2, "HOGDescriptor"):
        raise InputError(f"this OpenCV ({cv2.__version__}) has no HOGDescriptor: OpenCV 5 keeps it in the contrib "
                         "build; install opencv-contrib-python-headless (camnet's requirement) instead of "
                         "opencv-python-headless", where="people detector")
    hog = cv2.HOGDescriptor()
    hog.setSVMDetector(cv2.HOGDescriptor_getDefaultPeopleDetector())
    return hog


class PeopleDetector:
    def __init__(self, config: PeopleConfig | None = None) -> None:
        self.config = config or PeopleConfig()
        self.config.validate()
        self._hog = hog_people_detector()

    def detect(self, image: np.ndarray) -> PeopleDetection:
        import cv2

        cfg = self.config
        img = image
        if cfg.upsample > 1.0:
            img = cv2.resize(image, None, fx=cfg.upsample, fy=cfg.upsample, interpolation=cv2.INTER_LINEAR)
        rects, weights = self._hog.detectMultiScale(img, hitThreshold=cfg.hit_threshold,
                                                    winStride=(cfg.win_stride_px, cfg.win_stride_px),
                                                    padding=(cfg.padding_px, cfg.padding_px), scale=cfg.scale,
                                                    groupThreshold=cfg.group_threshold)
        boxes = np.asarray(rects, float).reshape(-1, 4) / cfg.upsample
        scores = np.asarray(weights, float).reshape(-1)
        keep = scores >= cfg.min_score
        boxes, scores = boxes[keep], scores[keep]
        uv = np.column_stack([boxes[:, 0] + 0.5 * boxes[:, 2], boxes[:, 1] + cfg.foot_fraction * boxes[:, 3]])
        return PeopleDetection(uv.reshape(-1, 2), cfg.height_fraction * boxes[:, 3], boxes, scores)
