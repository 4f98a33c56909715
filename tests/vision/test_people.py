"""The people detector (OpenCV's HOG) against `mock://targets?bodies=true`' figures: people found where their feet
are, nothing found in an empty room; the figures are where the room's truth says."""

from __future__ import annotations

import math

import numpy as np
import pytest
from camnet.drivers.camera import open_camera
from camnet.drivers.camera.mock_targets import HeadReading

from camnet.errors import InputError
from camnet.vision.people import PeopleConfig, PeopleDetector, hog_people_detector


def _views(seed: int, count: int):
    rng = np.random.default_rng([seed, 9])
    for camera in range(3):
        cam = open_camera(f"mock://targets?camera={camera}&targets=5&bodies=true&seed={seed}")
        for k in range(count):
            t_s = float(rng.uniform(5.0, 300.0))
            P = cam.markers_at(t_s)
            pan, tilt = cam.model.look_at(np.r_[P[rng.integers(len(P)), :2], 0.9])
            head = HeadReading(math.degrees(pan), math.degrees(tilt), 0.0) if k % 2 else cam.head()
            image, truth = cam.render_at(t_s, head)
            yield image, truth, truth.body_in_frame


def test_people_are_found_at_their_feet_and_nearly_every_detection_is_a_person():
    """12 views of the paper's room (5 walkers, people 100-200 px tall): at least a third of the people wholly in
    the frame are found with their feet within a quarter of their height (the benchmark measures 54 %), and at most
    one detection in ten is no person."""
    det = PeopleDetector()
    people = found = detections = wrong = 0
    for image, truth, whole in _views(4, 4):
        d = det.detect(image)
        assert d.uv.shape == (len(d.scores), 2) and np.all(d.height_px > 0)
        for f, h in zip(truth.foot_uv[whole], truth.body_height_px[whole], strict=True):
            people += 1
            found += bool(len(d.uv)) and np.linalg.norm(d.uv - f, axis=1).min() < 0.25 * h
        seen = ~np.isnan(truth.foot_uv[:, 0])
        for uv in d.uv:
            detections += 1
            dist = np.linalg.norm(truth.foot_uv[seen] - uv, axis=1)
            wrong += not (len(dist) and dist.min() < 0.25 * truth.body_height_px[seen][np.argmin(dist)])
    assert people >= 20
    assert found >= people / 3, (found, people)
    assert wrong <= max(1, detections // 10), (wrong, detections)


def test_an_empty_room_has_no_people():
    cam = open_camera("mock://targets?camera=1&targets=0&bodies=true&frames=3&fps=1")
    det = PeopleDetector()
    for f in cam:
        assert len(det.detect(f.image).uv) == 0


def test_the_figures_stand_where_the_truth_says():
    """The figure's feet project where the room's floor point does, its height shrinks with distance, and without
    bodies the frame is the markers' alone."""
    cam = open_camera("mock://targets?camera=0&targets=3&bodies=true&noise=0&seed=2")
    plain = open_camera("mock://targets?camera=0&targets=3&noise=0&seed=2")
    head = cam.head()
    img, truth = cam.render_at(30.0, head)
    img0, truth0 = plain.render_at(30.0, head)
    assert np.array_equal(np.nan_to_num(truth.foot_uv), np.nan_to_num(truth0.foot_uv))
    c, T = cam.camera(head), cam.T_world_cam(head)
    P = cam.markers_at(30.0)
    feet, _ = cam.project_world(c, T, np.column_stack([P[:, :2], np.zeros(len(P))]))
    shown = ~np.isnan(truth.foot_uv[:, 0])
    assert shown.any() and np.allclose(truth.foot_uv[shown], feet[shown])
    depth = np.linalg.norm(P[:, :2] - T[:2, 3], axis=1)
    order = np.argsort(depth)
    assert np.all(np.diff(truth.body_height_px[order]) < 0)  # farther is smaller
    diff = np.abs(img.astype(int) - img0.astype(int)).sum(axis=2)
    torso, _ = cam.project_world(c, T, np.column_stack([P[:, :2], np.full(len(P), 1.1)]))
    checked = 0
    for j in np.flatnonzero(shown):  # each body's torso, 1.1 m above its feet, is drawn
        u, v = np.round(torso[j]).astype(int)
        if 0 <= u < c.width and 0 <= v < c.height:
            assert diff[v, u] > 0
            checked += 1
    assert checked >= 1


def test_a_build_without_hog_is_a_clear_error(monkeypatch):
    import cv2

    monkeypatch.delattr(cv2, "HOGDescriptor")
    with pytest.raises(InputError, match="opencv-contrib-python-headless"):
        hog_people_detector()


@pytest.mark.parametrize(("key", "value"), [("scale", 1.0), ("upsample", 0.5), ("win_stride_px", 0),
                                            ("foot_fraction", 1.5)])
def test_bad_people_settings_are_refused(key, value):
    with pytest.raises(InputError, match="people"):
        PeopleDetector(PeopleConfig(**{key: value}))
