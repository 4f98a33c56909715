"""Resection (camnet.geometry.resection) against known poses: synthetic wand points, and a set on which OpenCV's
EPnP RANSAC returned a pose 17 m from the truth."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from camnet.geometry import se3, so3
from camnet.geometry.resection import resect

DATA = Path(__file__).resolve().parent / "data"


def _look_at(c: np.ndarray) -> np.ndarray:
    z = -c / np.linalg.norm(c)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    return se3.make(np.stack([x, np.cross(z, x), z], axis=1), c)


@pytest.mark.parametrize("seed", range(10))
def test_a_camera_is_resected_from_wand_points_with_outliers(seed):
    """15 wand positions (two LEDs 1 m apart) 6-10 m from the camera, 0.5 px noise, a fifth of the points moved
    by a metre: the pose within 5 cm / 0.5°, and the moved points are not inliers."""
    rng = np.random.default_rng(seed)
    f = 800.0
    c = rng.normal(size=3)
    c *= rng.uniform(6.0, 10.0) / np.linalg.norm(c)
    T_world_cam = _look_at(c)
    mid = rng.normal(0.0, 1.0, (15, 3))
    u = rng.normal(size=(15, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    X = np.concatenate([mid + 0.5 * u, mid - 0.5 * u])
    T_cw = se3.inverse(T_world_cam)
    Xc = X @ T_cw[:3, :3].T + T_cw[:3, 3]
    xy = Xc[:, :2] / Xc[:, 2:3] + rng.normal(0.0, 0.5 / f, (30, 2))
    bad = rng.choice(30, 6, replace=False)
    X[bad] += rng.normal(size=(6, 3)) * 1.0
    got = resect(X, xy, 3.0 / f, 12)
    assert got is not None
    T_est, inliers = got
    dt, dr = se3.distance(se3.inverse(T_est), T_world_cam)
    assert dt < 0.05 and np.degrees(dr) < 0.5
    assert not inliers[bad].any() and inliers.sum() >= 20


def test_the_pose_returned_is_the_one_its_inliers_support():
    """cube50 seed 4, camera 32 (data/resection_cube50_s4_cam32.json, its source inside): 36 LEDs triangulated by
    neighbours posed to 2-11 cm, 1-4 px from where camera 32 sees them at its true pose. EPnP RANSAC reported 35
    inliers and returned a pose 17 m away; the resection is within 1 m (the neighbours' triangulation error, which
    the adjustment that follows removes) and 3°."""
    d = json.loads((DATA / "resection_cube50_s4_cam32.json").read_text())
    X, xy, T_true = np.array(d["X_world_m"]), np.array(d["xy"]), np.array(d["T_world_cam_truth"])
    got = resect(X, xy, 4.0 / d["focal_px"], 12)
    assert got is not None
    T_est, inliers = got
    T_world_cam = se3.inverse(T_est)
    assert np.linalg.norm(T_world_cam[:3, 3] - T_true[:3, 3]) < 1.0
    assert np.degrees(so3.angle_between(T_world_cam[:3, :3], T_true[:3, :3])) < 3.0
    assert inliers.sum() >= 30


def test_too_few_points_or_no_consistent_pose_gives_none():
    rng = np.random.default_rng(0)
    assert resect(rng.normal(size=(5, 3)) + np.array([0.0, 0.0, 8.0]), rng.normal(size=(5, 2)) * 0.1, 0.005, 12) is None
    X = rng.normal(size=(30, 3)) + np.array([0.0, 0.0, 8.0])
    assert resect(X, rng.uniform(-0.5, 0.5, (30, 2)), 0.002, 12) is None  # sightings unrelated to the points
