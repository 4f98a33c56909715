"""PinholeCamera against its own inverse, finite differences and the real OpenCV 5.

Cameras are drawn with realistic lenses (k1 in [-0.35, 0.1], k2 compensating, small tangential terms) and
only where the distortion map is one-to-one over the whole image, as it is for a real calibrated lens.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from camnet.geometry import so3
from camnet.geometry.camera import PinholeCamera

FAST = settings(max_examples=60, deadline=None)


def _radial_monotone_over_image(cam: PinholeCamera) -> bool:
    """True when r -> r (1 + k1 r² + k2 r⁴ + k3 r⁶) is increasing up to past the image corners."""
    k1, k2, _, _, k3 = cam.dist
    corners = np.array([[-0.5, -0.5], [cam.width - 0.5, -0.5], [-0.5, cam.height - 0.5],
                        [cam.width - 0.5, cam.height - 0.5]])
    rd_corner = np.linalg.norm(cam.pixel_to_normalized_distorted(corners), axis=1).max()
    r = np.linspace(0.0, 4.0, 4001)
    g = r * (1 + k1 * r**2 + k2 * r**4 + k3 * r**6)
    dg = 1 + 3 * k1 * r**2 + 5 * k2 * r**4 + 7 * k3 * r**6
    bad = np.flatnonzero(dg <= 0.2)  # keep clear of the fold, where no lens is calibrated
    g_max = g[bad[0]] if len(bad) else g[-1]
    return bool(g_max > 1.15 * rd_corner)


@st.composite
def cameras(draw, distorted: bool = True) -> PinholeCamera:
    w, h = draw(st.sampled_from([(640, 480), (1280, 720), (1920, 1080)]))
    f = draw(st.floats(0.55, 1.3)) * w  # ~100° to ~42° horizontal field of view
    fy = f * draw(st.floats(0.98, 1.02))
    cx = (w - 1) / 2 + draw(st.floats(-0.03, 0.03)) * w
    cy = (h - 1) / 2 + draw(st.floats(-0.03, 0.03)) * h
    if distorted:
        k1 = draw(st.floats(-0.35, 0.1))
        k2 = draw(st.floats(0.0, 0.15)) if k1 < 0 else draw(st.floats(-0.02, 0.02))
        p1, p2 = draw(st.floats(-2e-3, 2e-3)), draw(st.floats(-2e-3, 2e-3))
        dist = (k1, k2, p1, p2, draw(st.floats(-0.02, 0.02)))
    else:
        dist = (0.0,) * 5
    cam = PinholeCamera(w, h, f, fy, cx, cy, dist)
    assume(_radial_monotone_over_image(cam))
    return cam


def _pixels_inside(cam: PinholeCamera, seed: int, n: int = 200) -> np.ndarray:
    rng = np.random.default_rng(seed)
    uv = rng.uniform([-0.5, -0.5], [cam.width - 0.5, cam.height - 0.5], size=(n, 2))
    corners = np.array([[-0.5, -0.5], [cam.width - 0.5, cam.height - 0.5], [cam.cx, cam.cy]])
    return np.concatenate([uv, corners])


@FAST
@given(cameras(), st.integers(0, 2**31))
def test_undistort_then_project_returns_the_pixel(cam, seed):
    uv = _pixels_inside(cam, seed)
    xy = cam.undistort_pixels(uv)
    z = np.random.default_rng(seed).uniform(0.2, 30.0, len(uv))
    p_cam = np.concatenate([xy * z[:, None], z[:, None]], axis=1)
    np.testing.assert_allclose(cam.project(p_cam), uv, atol=1e-8)  # px
    np.testing.assert_allclose(cam.undistort_to_pixels(uv), cam.normalized_to_pixel(xy), atol=1e-9)


@FAST
@given(cameras(), st.integers(0, 2**31))
def test_project_then_undistort_returns_the_ray(cam, seed):
    rng = np.random.default_rng(seed)
    xy = cam.undistort_pixels(_pixels_inside(cam, seed))  # rays that land inside the image
    z = rng.uniform(0.2, 30.0, len(xy))
    p_cam = np.concatenate([xy * z[:, None], z[:, None]], axis=1)
    uv = cam.project(p_cam)
    assert cam.in_image(uv, margin_px=-1e-6).all()
    np.testing.assert_allclose(cam.undistort_pixels(uv), p_cam[:, :2] / p_cam[:, 2:], atol=1e-12)


def test_no_distortion_is_plain_pinhole():
    cam = PinholeCamera(640, 480, 500.0, 510.0, 319.5, 239.5)
    assert not cam.has_distortion
    p = np.array([[0.2, -0.1, 2.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(cam.project(p), [[319.5 + 50.0, 239.5 - 25.5], [319.5, 239.5]], atol=1e-12)
    np.testing.assert_allclose(cam.K @ (p[0] / p[0, 2]), [*cam.project(p)[0], 1.0], atol=1e-12)


def _fd_project(cam: PinholeCamera, p: np.ndarray, h: float = 1e-6) -> np.ndarray:
    J = np.empty((len(p), 2, 3))
    for k in range(3):
        d = np.zeros(3)
        d[k] = h
        J[:, :, k] = (cam.project(p + d) - cam.project(p - d)) / (2 * h)
    return J


@FAST
@given(cameras(), st.integers(0, 2**31))
def test_project_with_jacobian_matches_finite_differences(cam, seed):
    rng = np.random.default_rng(seed)
    xy = cam.undistort_pixels(_pixels_inside(cam, seed, 50))
    z = rng.uniform(0.5, 20.0, len(xy))
    p = np.concatenate([xy * z[:, None], z[:, None]], axis=1)
    uv, J = cam.project_with_jacobian(p)
    np.testing.assert_allclose(uv, cam.project(p), atol=1e-12)
    # central differences: truncation ~h² f''' and rounding ~1e-16·|uv|/h, both < 1e-4 px/m here
    np.testing.assert_allclose(J, _fd_project(cam, p), atol=1e-4, rtol=1e-7)


@FAST
@given(cameras(), st.integers(0, 2**31))
def test_distort_jacobian_matches_finite_differences(cam, seed):
    xy = cam.undistort_pixels(_pixels_inside(cam, seed, 50))
    h = 1e-7
    J_fd = np.empty((len(xy), 2, 2))
    for k in range(2):
        d = np.zeros(2)
        d[k] = h
        J_fd[:, :, k] = (cam.distort(xy + d) - cam.distort(xy - d)) / (2 * h)
    np.testing.assert_allclose(cam.distort_jacobian(xy), J_fd, atol=1e-7)


def test_jacobian_of_undistorted_camera():
    cam = PinholeCamera(640, 480, 500.0, 500.0, 320.0, 240.0)
    p = np.array([[0.3, -0.2, 2.5]])
    _, J = cam.project_with_jacobian(p)
    np.testing.assert_allclose(J, _fd_project(cam, p), atol=1e-6)


def test_in_image_follows_the_pixel_centre_convention():
    # pixel (0, 0) is the centre of the top-left pixel: the image spans [-0.5, w - 0.5] x [-0.5, h - 0.5]
    cam = PinholeCamera(640, 480, 500.0, 500.0, 319.5, 239.5)
    e = 1e-9
    inside = [(-0.5, -0.5), (639.5, 479.5), (-0.5, 479.5), (639.5, -0.5), (0.0, 0.0), (319.5, 239.5)]
    outside = [(-0.5 - e, 0.0), (0.0, -0.5 - e), (639.5 + e, 10.0), (10.0, 479.5 + e), (640.0, 240.0)]
    assert cam.in_image(np.array(inside)).all()
    assert not cam.in_image(np.array(outside)).any()
    # a margin shrinks the span on every side
    assert cam.in_image(np.array([[1.5, 1.5], [637.5, 477.5]]), margin_px=2.0).all()
    assert not cam.in_image(np.array([[1.5 - e, 100.0], [100.0, 477.5 + e]]), margin_px=2.0).any()
    # the optical axis of a centred principal point is the middle of the span
    assert np.allclose(cam.project(np.array([0.0, 0.0, 1.0])), [(-0.5 + 639.5) / 2, (-0.5 + 479.5) / 2])


@FAST
@given(cameras(), st.integers(0, 2**31))
def test_project_agrees_with_cv2_projectPoints(cam, seed):
    rng = np.random.default_rng(seed)
    xy = cam.undistort_pixels(_pixels_inside(cam, seed, 100))
    z = rng.uniform(0.3, 25.0, len(xy))
    p_cam = np.concatenate([xy * z[:, None], z[:, None]], axis=1)
    # through a world pose, to pin the rotation-vector convention: p_cam = R_cam_world p_world + t_cam_world
    R_cam_world = so3.exp(rng.normal(size=3))
    t_cam_world = rng.normal(size=3)
    p_world = (p_cam - t_cam_world) @ R_cam_world
    uv_cv, _ = cv2.projectPoints(p_world.reshape(-1, 1, 3), so3.log(R_cam_world), t_cam_world, cam.K,
                                 cam.dist_array)
    np.testing.assert_allclose(cam.project(p_cam), uv_cv[:, 0], atol=1e-8)


_CV_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)


@FAST
@given(cameras(), st.integers(0, 2**31))
def test_undistort_pixels_agrees_with_cv2_undistortPoints(cam, seed):
    uv = _pixels_inside(cam, seed, 100)
    # OpenCV's default is 5 fixed-point iterations (0.4 px off at the corners of a strong lens): iterate
    xy_cv = cv2.undistortPoints(uv.reshape(-1, 1, 2), cam.K, cam.dist_array, criteria=_CV_CRITERIA)[:, 0]
    np.testing.assert_allclose(cam.undistort_pixels(uv), xy_cv, atol=1e-9)  # ~1e-6 px
    uv_ideal_cv = cv2.undistortImagePoints(uv.reshape(-1, 1, 2), cam.K, cam.dist_array,
                                           criteria=_CV_CRITERIA)[:, 0]
    np.testing.assert_allclose(cam.undistort_to_pixels(uv), uv_ideal_cv, atol=1e-6)


def test_four_coefficient_and_dict_forms():
    cam = PinholeCamera(1280, 720, 650.0, 651.0, 640.2, 359.7, (-0.25, 0.07, 1e-4, -2e-4, 0.0))
    d = cam.to_dict()
    assert d == {"width": 1280, "height": 720, "fx": 650.0, "fy": 651.0, "cx": 640.2, "cy": 359.7,
                 "dist": [-0.25, 0.07, 1e-4, -2e-4, 0.0]}
    np.testing.assert_array_equal(cam.K, [[650.0, 0, 640.2], [0, 651.0, 359.7], [0, 0, 1]])
    assert cam.has_distortion
    p = np.array([[0.4, 0.3, 1.0]])
    uv_cv, _ = cv2.projectPoints(p.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cam.K, cam.dist_array[:4])
    np.testing.assert_allclose(cam.project(p), uv_cv[:, 0], atol=1e-9)
    assert math.isclose(float(cam.project(np.array([0.0, 0.0, 3.0]))[0]), 640.2)
