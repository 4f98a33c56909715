"""The issue's acceptance figures, measured against the mock camera's true projections.

Tolerances (issue 5): at 1280×720, median centroid error < 0.1 px and p95 < 0.3 px; both LEDs found in
> 99 % of frames where both are visible and apart; wrong detections (an accepted blob > 2 px from the
truth) < 0.1 % of frames with clutter and bright distractors. room12 camera 0 is a 1280×720 camera with
visible radial distortion (k1 ≈ -0.22) at 3–7 m from the wand.
"""

from __future__ import annotations

import numpy as np
import pytest
from camnet.drivers.camera import open_camera

from camnet.vision.commands import errors_against_truth
from camnet.vision.detector import DetectorConfig, WandDetector


def _run(url: str, n: int, roi: bool = True):
    det = WandDetector(DetectorConfig(roi=roi))
    errors, eligible, found, wrong, frames = [], 0, 0, 0, 0
    with open_camera(url) as cam:
        assert cam.resolution == (1280, 720)
        for f in cam:
            frames += 1
            d = det.detect(f.image)
            t = f.truth
            errs, bad = errors_against_truth((d.uv1, d.uv2), t)
            errors += errs
            wrong += bad
            if t.clear.all() and t.separation_px > 4 * float(t.radius_px.max()) + 6:
                eligible += 1
                found += d.status == "both"
    assert frames == n
    return np.array(errors), eligible, found, wrong, det


@pytest.mark.parametrize("roi", [True, False])
def test_accuracy_and_detection_rate_at_720p(roi):
    errors, eligible, found, wrong, det = _run(
        "mock://wand?scenario=room12&camera=0&seed=1&t0=5&frames=300&lights=12", 300, roi)
    assert eligible >= 250
    assert np.median(errors) < 0.1
    assert np.percentile(errors, 95) < 0.3
    assert found / eligible > 0.99
    assert wrong == 0  # < 0.1 % of 300 frames
    if roi:
        assert det.stats["roi"] > 250  # it really tracked


def test_distractors_of_the_leds_own_colours_and_occlusion_give_no_wrong_detections():
    # two static indicator LEDs of the wand's colours, twenty lamps, and each LED hidden in 10 % of frames:
    # frames are dropped (ambiguous) until the indicators are known to be static, never guessed
    errors, eligible, found, wrong, det = _run(
        "mock://wand?scenario=room12&camera=0&seed=4&t0=30&frames=300&lights=20&same_colour_lights=2"
        "&occlusion=0.1", 300)
    assert wrong == 0
    assert det.stats["roi_fallback"] > 10  # occlusion made the tracker fall back to the full frame
    assert found / eligible > 0.85
    assert np.median(errors) < 0.1
