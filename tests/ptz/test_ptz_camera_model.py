"""The PTZ camera model: a projected world point follows the head as it pans, tilts and zooms."""

from __future__ import annotations

import numpy as np
import pytest
from camnet.drivers.ptz.profiles import load_profile

from camnet.geometry import se3, so3
from camnet.tracking.ptz_model import PtzCameraModel

# A head on a post 2.5 m up, looking along world +x; world z up. Base axes: x right, y down, z forward.
R_world_base = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
T_WORLD_BASE = se3.make(R_world_base, np.array([1.0, 2.0, 2.5]))
ZOOM = load_profile("evi-d70").zoom


def model(**kw) -> PtzCameraModel:
    return PtzCameraModel(T_WORLD_BASE, 768, 494, ZOOM.focal_px, **kw)


def test_pose_at_zero_and_rotations_are_proper():
    m = model()
    assert np.allclose(m.T_world_cam(0.0, 0.0), T_WORLD_BASE)
    for pan, tilt in [(0.3, -0.2), (-2.5, 1.2), (3.0, 0.0)]:
        R = m.R_world_cam(pan, tilt)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-12) and np.linalg.det(R) == pytest.approx(1.0)


def test_pan_right_and_tilt_up_move_the_optical_axis_right_and_up():
    m = model()
    z0 = m.R_world_cam(0.0, 0.0)[:, 2]  # optical axis in the world: +x
    right = -np.array([0.0, 1.0, 0.0])  # world -y is the camera's right (x_cam = -y_world)
    assert np.allclose(z0, [1.0, 0.0, 0.0])
    assert m.R_world_cam(0.2, 0.0)[:, 2] @ right > 0  # +pan: to the right
    assert m.R_world_cam(0.0, 0.2)[:, 2][2] > 0  # +tilt: up (world +z)
    assert np.allclose(m.R_world_cam(0.2, 0.0)[:, 1], m.R_world_cam(0.0, 0.0)[:, 1])  # pan about vertical


def test_a_point_centred_by_look_at_stays_centred_as_it_moves():
    m = model(t_pan_tilt_m=np.array([0.0, -0.03, 0.0]), T_tilt_cam=se3.make(np.eye(3), np.array([0.0, 0.02, 0.06])))
    cam = m.camera(0x2000)
    for t in np.linspace(0.0, 1.0, 11):  # a target walking past the head, 3..12 m away
        p = np.array([4.0 + 8.0 * t, 2.0 - 6.0 + 12.0 * t, 1.0 + 0.5 * t])
        pan, tilt = m.look_at(p)
        uv, front = m.project(p, pan, tilt, 0x2000)
        assert front and np.allclose(uv, [cam.cx, cam.cy], atol=1e-6)


def test_image_motion_for_pan_and_zoom_is_exact_for_a_camera_on_the_axes():
    m = model()
    p = T_WORLD_BASE[:3, :3] @ np.array([0.0, 0.0, 10.0]) + T_WORLD_BASE[:3, 3]  # 10 m straight ahead
    for zoom in (0, 0x3000):
        cam = m.camera(zoom)
        f = m.focal_px(zoom)
        for delta in np.radians([0.5, 2.0, 10.0]):
            uv, _ = m.project(p, delta, 0.0, zoom)
            assert uv[0] == pytest.approx(cam.cx - f * np.tan(delta), abs=1e-9)  # pan right: point goes left
            assert uv[1] == pytest.approx(cam.cy, abs=1e-9)
            uv, _ = m.project(p, 0.0, delta, zoom)
            assert uv[1] == pytest.approx(cam.cy + f * np.tan(delta), abs=1e-9)  # tilt up: point goes down
    # zoom scales offsets from the principal point by the focal-length ratio
    q = p + np.array([0.0, -1.0, 0.5])
    uv_w, _ = m.project(q, 0.0, 0.0, 0)
    uv_t, _ = m.project(q, 0.0, 0.0, 0x3000)
    c = np.array([m.camera(0).cx, m.camera(0).cy])
    assert np.allclose((uv_t - c), (uv_w - c) * m.focal_px(0x3000) / m.focal_px(0), atol=1e-9)


def test_offset_from_the_axes_causes_parallax_and_matches_explicit_composition():
    off = se3.make(so3.exp(np.array([0.01, -0.02, 0.005])), np.array([0.05, -0.04, 0.08]))
    m0, m1 = model(), model(T_tilt_cam=off, t_pan_tilt_m=np.array([0.0, -0.1, 0.02]))
    base = T_WORLD_BASE[:3, 3]
    ray = T_WORLD_BASE[:3, :3] @ np.array([0.1, -0.05, 1.0])
    near, far = base + 1.5 * ray, base + 40.0 * ray
    pan, tilt = 0.4, -0.1
    uv0n, _ = m0.project(near, pan, tilt, 0)
    uv0f, _ = m0.project(far, pan, tilt, 0)
    assert np.allclose(uv0n, uv0f, atol=1e-9)  # on the axes: same ray, same pixel
    uv1n, _ = m1.project(near, pan, tilt, 0)
    uv1f, _ = m1.project(far, pan, tilt, 0)
    assert np.linalg.norm(uv1n - uv1f) > 5.0  # off the axes: parallax
    # explicit chain T_world_base · Ry(pan) · Trans · Rx(tilt) · T_tilt_cam
    Ry = se3.make(so3.exp(np.array([0.0, pan, 0.0])), np.zeros(3))
    Rx = se3.make(so3.exp(np.array([tilt, 0.0, 0.0])), np.zeros(3))
    T = T_WORLD_BASE @ Ry @ se3.make(np.eye(3), np.array([0.0, -0.1, 0.02])) @ Rx @ off
    p_cam = se3.transform_points(se3.inverse(T), near)
    assert np.allclose(m1.camera(0).project(p_cam), uv1n, atol=1e-9)


def test_image_jacobian_predicts_small_head_motions():
    m = model()
    p = np.array([9.0, -1.0, 3.0])
    pan, tilt = m.look_at(p)
    J = m.image_jacobian(p, pan, tilt, 0x1000)
    d = np.radians([0.2, -0.1])
    uv0, _ = m.project(p, pan, tilt, 0x1000)
    uv1, _ = m.project(p, pan + d[0], tilt + d[1], 0x1000)
    assert np.allclose(uv1 - uv0, J @ d, rtol=2e-3, atol=1e-3)
    assert m.visible(p, pan, tilt, 0x1000) and not m.visible(p, pan + np.pi, tilt, 0x1000)


def test_the_real_head_keeps_a_moving_target_centred(make_head):
    """Driver + emulator + model: aim with look_at, read the reported angles back, project the target."""
    _emu, ptz = make_head("evi-d70")
    m = model()
    ptz.zoom_to(units=0x2000)
    zoom = ptz.zoom_units()
    one_unit_px = m.focal_px(zoom) * np.tan(np.radians(ptz.profile.pan.deg_per_unit))
    for t in np.linspace(0.0, 1.0, 4):
        p = np.array([6.0, -3.0 + 8.0 * t, 1.2])
        pan, tilt = m.look_at(p)
        ptz.goto(np.degrees(pan), np.degrees(tilt))
        pos = ptz.position()
        uv, front = m.project(p, np.radians(pos.pan_deg), np.radians(pos.tilt_deg), zoom)
        c = m.camera(zoom)
        assert front and np.abs(uv - [c.cx, c.cy]).max() <= one_unit_px  # within one VISCA unit of aim
