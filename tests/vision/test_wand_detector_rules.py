"""Rejection rules on hand-made frames: each distractor is rejected for its stated reason."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from camnet.drivers.camera.mock import splat

from camnet.errors import InputError
from camnet.vision.colours import LedColour, parse_colour
from camnet.vision.detector import DetectorConfig, WandDetector

RED = parse_colour("red").emission_bgr
SINGLE = DetectorConfig(roi=False, warmup=False, confirm_frames=1)  # one-frame tests: no tracking, warm-up, track
GREEN = parse_colour("green").emission_bgr


def frame(*lights) -> np.ndarray:
    img = np.full((240, 320, 3), 40, np.float32)
    for uv, r, colour in lights:
        splat(img, np.array([uv], float), r, colour, 700.0, 130.0, max(1.0, 1.2 * r))
    return cv2.convertScaleAbs(img)


def test_two_leds_are_found_at_their_centres():
    d = WandDetector(SINGLE).detect(frame(((100.3, 80.7), 2.0, RED), ((180.6, 150.2), 2.0, GREEN)))
    assert d.status == "both"
    assert np.linalg.norm(d.uv1 - (100.3, 80.7)) < 0.1 and np.linalg.norm(d.uv2 - (180.6, 150.2)) < 0.1


@pytest.mark.parametrize(("light", "reason"), [
    (((250.0, 50.0), 3.0, (1.0, 1.0, 1.0)), "saturation"),  # a white lamp
    (((250.0, 50.0), 3.0, parse_colour("blue").emission_bgr), "colour"),  # an off-colour lamp
    (((250.0, 50.0), 25.0, RED), "size"),  # a red sign, far too big
])
def test_distractors_are_rejected_for_their_reason(light, reason):
    d = WandDetector(SINGLE).detect(frame(((100.3, 80.7), 2.0, RED), ((180.6, 150.2), 2.0, GREEN), light))
    assert d.status == "both"
    assert [b.reject for b in d.blobs if np.linalg.norm(b.uv - light[0]) < 5] == [reason]


def test_a_streak_too_long_is_rejected_for_shape():
    img = np.full((240, 320, 3), 40, np.float32)
    # a long exposure of a fast LED: the light spreads over the streak, bright enough to clip
    splat(img, np.stack([np.linspace(60, 120, 120), np.full(120, 100.0)], axis=1), 1.5, RED, 20000.0, 3000.0, 1.5)
    d = WandDetector(SINGLE).detect(cv2.convertScaleAbs(img))
    assert [b.reject for b in d.blobs] == ["shape"]


def test_two_candidates_of_one_colour_make_the_frame_ambiguous_not_a_guess():
    d = WandDetector(SINGLE).detect(frame(((100.0, 80.0), 2.0, RED), ((180.0, 150.0), 2.0, GREEN),
                                          ((260.0, 60.0), 2.0, RED)))
    assert d.status == "ambiguous" and d.uv1 is None and d.uv2 is None


def test_roi_tracking_follows_and_an_unambiguous_pair_is_reported_from_its_first_frame():
    det = WandDetector(DetectorConfig(roi=True, warmup=False))
    statuses = []
    for k in range(5):
        d = det.detect(frame(((100.0 + 3 * k, 80.0), 2.0, RED), ((180.0 + 3 * k, 150.0), 2.0, GREEN)))
        statuses.append((d.status, d.mode))
    # the only two candidates of the LED colours, far from any other light: reported in the first frame
    assert statuses == [("both", "full")] + [("both", "roi")] * 4
    assert np.linalg.norm(d.uv1 - (112.0, 80.0)) < 0.1
    # a pair far from the prediction whose length jumped (120 → 51 px): the ROI falls back to the full frame, and
    # the pair starts no track in this frame; the next frame begins a new one
    d = det.detect(frame(((40.0, 200.0), 2.0, RED), ((90.0, 210.0), 2.0, GREEN)))
    assert d.status == "unconfirmed" and d.mode == "full" and det.stats["roi_fallback"] == 1 and d.uv1 is None
    d = det.detect(frame(((43.0, 200.0), 2.0, RED), ((93.0, 210.0), 2.0, GREEN)))
    assert d.status == "both" and np.linalg.norm(d.uv1 - (43.0, 200.0)) < 0.1


def test_a_new_track_next_to_another_light_waits_for_its_second_frame():
    # a white lamp 10 px from the red LED: its glow could pull the centroid, so the track is confirmed over time
    det = WandDetector(DetectorConfig(roi=True, warmup=False))
    lamp = ((110.0, 80.0), 3.0, (1.0, 1.0, 1.0))
    d = det.detect(frame(((100.0, 80.0), 2.0, RED), ((180.0, 150.0), 2.0, GREEN), lamp))
    assert d.status == "unconfirmed" and d.uv1 is None
    d = det.detect(frame(((97.0, 80.0), 2.0, RED), ((177.0, 150.0), 2.0, GREEN), lamp))
    assert d.status == "both" and np.linalg.norm(d.uv1 - (97.0, 80.0)) < 0.2


def test_a_new_track_whose_leds_are_implausibly_far_apart_waits_for_its_second_frame():
    # 340 px between LEDs ~5 px wide: more than max_length_ratio (30) lit diameters apart, which a wand rarely is
    def wide(k: int) -> np.ndarray:
        img = np.full((240, 480, 3), 40, np.float32)
        for u, v, colour in ((60.0 + 2 * k, 100.0, RED), (400.0 + 2 * k, 120.0, GREEN)):
            splat(img, np.array([(u, v)]), 1.0, colour, 700.0, 130.0, 1.2)
        return cv2.convertScaleAbs(img)

    det = WandDetector(DetectorConfig(roi=True, warmup=False))
    d = det.detect(wide(0))
    assert d.status == "unconfirmed"
    assert 2 * np.sqrt(max(b.area_px for b in d.blobs) / np.pi) * 30 < 340  # the limit really applies
    d = det.detect(wide(1))
    assert d.status == "both" and np.linalg.norm(d.uv2 - (402.0, 120.0)) < 0.1


def test_an_roi_pass_and_its_full_frame_fallback_count_as_one_frame_for_static_lights():
    # the red LED jumps beyond its ROI window: the green one is found in the ROI pass and again in the full-frame
    # fallback of the same frame; it has not been still for two frames, so the new track is reported at once
    det = WandDetector(DetectorConfig(roi=True, warmup=False))
    for k in range(3):
        assert det.detect(frame(((100.0 + 3 * k, 80.0), 2.0, RED), ((180.0 + 3 * k, 150.0), 2.0, GREEN))).status \
            == "both"
    d = det.detect(frame(((136.0, 80.0), 2.0, RED), ((189.0, 150.0), 2.0, GREEN)))
    assert det.stats["roi_fallback"] == 1
    assert d.status == "both" and d.mode == "full" and np.linalg.norm(d.uv1 - (136.0, 80.0)) < 0.1


def test_an_led_that_merges_with_another_light_mid_track_is_not_reported():
    # a green glint touches the moving green LED: one blob of 72 px where the LED's track had 29 px, its centroid
    # 2.4 px off the LED: more than max_area_growth (2) × the track's area, so it is `merged`, not an LED
    det = WandDetector(DetectorConfig(roi=True, warmup=False))
    for k in range(5):
        assert det.detect(frame(((100.0 + 3 * k, 80.0), 2.0, RED), ((180.0 + 3 * k, 150.0), 2.0, GREEN))).status \
            == "both"
    glint = ((199.0, 152.0), 2.5, GREEN)
    d = det.detect(frame(((115.0, 80.0), 2.0, RED), ((195.0, 150.0), 2.0, GREEN), glint))
    assert d.uv2 is None and d.status == "led1"
    assert [b.reject for b in d.blobs if np.linalg.norm(b.uv - (195.0, 150.0)) < 5] == ["merged"]


def test_a_light_paired_with_a_moving_led_is_never_reported():
    # a red indicator stays still while the green LED moves: not the wand, however plausible the pair (the first
    # frame is the warm-up; from the second on the indicator has been still, so no pair with it is taken at once)
    det = WandDetector(DetectorConfig(roi=True))
    reports = [det.detect(frame(((60.0, 60.0), 1.5, RED), ((150.0 + 4 * k, 120.0), 2.0, GREEN))).uv1
               for k in range(8)]
    assert all(uv is None for uv in reports)


def test_config_errors():
    with pytest.raises(InputError, match="closer than twice the hue tolerance"):
        DetectorConfig(led1=parse_colour("red"), led2=parse_colour("orange")).validate()
    with pytest.raises(InputError, match="unknown colour"):
        parse_colour("teal-ish")
    with pytest.raises(InputError, match=r"\(H, W, 3\) uint8"):
        WandDetector().detect(np.zeros((10, 10), np.uint8))


def test_static_lights_are_learnt_during_warmup_then_ignored():
    # a static pair of indicator lights of the LED colours and no wand: it must never be reported
    det = WandDetector(DetectorConfig(roi=True))
    still = frame(((60.0, 60.0), 1.5, RED), ((90.0, 70.0), 1.5, GREEN))
    assert [det.detect(still).status for _ in range(5)] == ["warmup", "none", "none", "none", "none"]
    # the waved wand appears next to them: found, the indicators are rejected as static
    for k in range(4):
        img = frame(((60.0, 60.0), 1.5, RED), ((90.0, 70.0), 1.5, GREEN),
                    ((150.0 + 4 * k, 120.0), 2.0, RED), ((200.0 + 4 * k, 170.0), 2.0, GREEN))
        d = det.detect(img)
        assert d.status == "both" and np.linalg.norm(d.uv1 - (150.0 + 4 * k, 120.0)) < 0.1


def test_led_colours_are_configurable_and_a_wrong_configuration_finds_nothing_rather_than_guessing():
    from camnet.drivers.camera import open_camera

    url = "mock://wand?scenario=room12&camera=0&seed=1&t0=5&frames=20&led1=blue&led2=yellow"
    right = WandDetector(DetectorConfig(led1=parse_colour("blue"), led2=parse_colour("yellow")))
    wrong = WandDetector(DetectorConfig())  # expects red and green
    n_right, n_wrong = 0, 0
    with open_camera(url) as cam:
        for f in cam:
            d = right.detect(f.image)
            if d.status == "both":
                n_right += 1
                assert np.linalg.norm(d.uv1 - f.truth.uv[0]) < 0.5 and np.linalg.norm(d.uv2 - f.truth.uv[1]) < 0.5
            n_wrong += wrong.detect(f.image).found
    assert n_right >= 18 and n_wrong == 0


def test_each_leds_hue_is_learnt_from_confirmed_frames_and_centres_its_colour_window():
    # the "green" LED reads 149° (as a real sensor's cross-talk shifts green towards cyan), a dim green light 89°:
    # both within 40° of green's 120°, so the light is a second green candidate until the LED's hue is learnt;
    # then it lies 60° from it and is rejected for its colour
    led2 = LedColour("as-seen", 135.0).emission_bgr
    light = ((260.0, 200.0), 2.0, LedColour("dim-green", 100.0).emission_bgr)

    def wand(k: int, *extra) -> np.ndarray:
        return frame(((60.0 + 3 * k, 80.0), 2.0, RED), ((140.0 + 3 * k, 150.0), 2.0, led2), *extra)

    for learn, led, reject in ((10, None, "colour"), (10**9, 2, None)):
        det = WandDetector(DetectorConfig(roi=False, colour_learn_frames=learn))
        for k in range(14):
            d = det.detect(wand(k))
        assert abs(d.blob2.hue_deg - 149.0) < 3
        d = det.detect(wand(14, light))
        [b] = [b for b in d.blobs if np.linalg.norm(b.uv - light[0]) < 3]
        assert abs(b.hue_deg - 89.0) < 3 and (b.led, b.reject) == (led, reject)
        if learn == 10:
            assert d.status == "both" and np.linalg.norm(d.uv2 - (182.0, 150.0)) < 0.1
