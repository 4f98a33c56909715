"""The synthetic worlds hold the parameters their TOML files promise (docs/scenarios.md).

Short durations (overrides) keep each build well under a second; the full-length properties that depend
on duration only (frame count) are checked from the config and the frame clock.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from camnet.world.scenarios import build_scenario, load_scenario_config

SHORT = {"wand.duration_s": 20.0}


@pytest.fixture(scope="module", params=[0, 7])
def cube(request):
    return build_scenario("cube50", request.param, overrides=SHORT)


@pytest.fixture(scope="module")
def room():
    return build_scenario("room12", 0, overrides=SHORT)


def _dense_times(sc, n=20001):
    return np.linspace(0.0, sc.config.duration_s, n)


# --------------------------------------------------------------------------------------------------
# Determinism
# --------------------------------------------------------------------------------------------------
def _same_obs(a, b) -> bool:
    return (len(a) == len(b) and list(a.camera_id) == list(b.camera_id)
            and np.array_equal(a.timestamp, b.timestamp)
            and np.array_equal(a.uv1, b.uv1, equal_nan=True) and np.array_equal(a.uv2, b.uv2, equal_nan=True))


def test_same_seed_same_world_and_observations():
    ov = {"wand.duration_s": 5.0, "realism.drop_rate": 0.05, "realism.reflection_rate": 0.02,
          "realism.swap_rate": 0.02}
    a, b = build_scenario("cube50", 3, overrides=ov), build_scenario("cube50", 3, overrides=ov)
    assert a.intrinsics == b.intrinsics
    assert all(np.array_equal(a.T_world_cam[c], b.T_world_cam[c]) for c in a.camera_ids)
    (oa, ia), (ob, ib) = a.observations(), b.observations()
    assert _same_obs(oa, ob) and ia == ib
    # observations() itself is repeatable on one Scenario (it draws from its own seeded stream)
    assert _same_obs(a.observations()[0], oa)


def test_different_seed_different_world_and_observations():
    a = build_scenario("cube50", 3, overrides={"wand.duration_s": 5.0})
    b = build_scenario("cube50", 4, overrides={"wand.duration_s": 5.0})
    assert not np.allclose(a.T_world_cam["0"], b.T_world_cam["0"])
    assert not np.allclose(a.wand_at(2.0)[0], b.wand_at(2.0)[0])
    assert not _same_obs(a.observations()[0], b.observations()[0])


# --------------------------------------------------------------------------------------------------
# cube50 (paper 000, Sec. 5)
# --------------------------------------------------------------------------------------------------
_INWARD = {"x-": (0, 0.0, [1, 0, 0]), "x+": (0, 20.0, [-1, 0, 0]), "y-": (1, 0.0, [0, 1, 0]),
           "y+": (1, 20.0, [0, -1, 0]), "top": (2, 20.0, [0, 0, -1])}


def test_cube50_cameras_on_the_five_planes_looking_inwards(cube):
    assert cube.camera_ids == [str(i) for i in range(50)]
    used = set()
    for cid in cube.camera_ids:
        T = cube.T_world_cam[cid]
        R, c = T[:3, :3], T[:3, 3]
        assert np.abs(R.T @ R - np.eye(3)).max() < 1e-12 and np.linalg.det(R) > 0
        planes = [name for name, (axis, value, _) in _INWARD.items() if c[axis] == value]
        assert len(planes) == 1, (cid, c)
        plane = planes[0]
        used.add(plane)
        axis, _, normal = _INWARD[plane]
        others = [k for k in range(3) if k != axis]
        assert np.all(c[others] >= 0.5 - 1e-12) and np.all(c[others] <= 19.5 + 1e-12)  # edge_margin_m
        angle_deg = math.degrees(math.acos(np.clip(R[:, 2] @ np.asarray(normal, float), -1, 1)))
        assert 2.0 - 1e-9 <= angle_deg <= 20.0 + 1e-9, (cid, plane, angle_deg)
        if plane != "top":
            assert R[:, 1] @ [0, 0, -1] > 0  # image "down" points down: side cameras are not upside down
    assert used == set(_INWARD)


def test_cube50_intrinsics(cube):
    for cam in cube.intrinsics.values():
        assert (cam.width, cam.height) == (640, 480)
        assert cam.fx == cam.fy and 495.0 <= cam.fx <= 505.0
        assert abs(cam.cx - 319.5) <= 4.0 and abs(cam.cy - 239.5) <= 4.0
        assert cam.dist == (0.0,) * 5


def test_cube50_pixel_noise_is_half_a_pixel(cube):
    noisy, _ = cube.observations()
    clean, _ = cube.observations(with_noise=False)
    # noise that pushes a centroid out of the image drops it (and a row left without LEDs): align rows by key
    key = {(c, t): i for i, (c, t) in enumerate(zip(clean.camera_id, clean.timestamp, strict=True))}
    idx = np.array([key[(c, t)] for c, t in zip(noisy.camera_id, noisy.timestamp, strict=True)])
    assert len(noisy) > 0.99 * len(clean)
    r = np.concatenate([(noisy.uv1 - clean.uv1[idx]).ravel(), (noisy.uv2 - clean.uv2[idx]).ravel()])
    r = r[~np.isnan(r)]
    assert len(r) > 5000
    # std error of the std estimate: 0.5 / sqrt(2 n) ≈ 0.003; allow 5 σ
    assert abs(r.std() - 0.5) < 5 * 0.5 / math.sqrt(2 * len(r))
    assert abs(r.mean()) < 5 * 0.5 / math.sqrt(len(r))


def test_cube50_noise_free_observations_are_the_true_projections(cube):
    clean, _ = cube.observations(with_noise=False)
    P1, P2 = cube.wand_at(clean.timestamp)
    for cid in ("0", "13", "49"):
        m = clean.camera_id == cid
        for uv_obs, P in ((clean.uv1[m], P1[m]), (clean.uv2[m], P2[m])):
            seen = ~np.isnan(uv_obs[:, 0])
            uv, vis = cube.project(cid, P[seen])
            assert vis.all()
            assert cube.intrinsics[cid].in_image(uv_obs[seen]).all()
            np.testing.assert_allclose(uv_obs[seen], uv, atol=1e-9)


def test_cube50_wand(cube):
    t = _dense_times(cube)
    P1, P2 = cube.wand_at(t)
    np.testing.assert_allclose(np.linalg.norm(P1 - P2, axis=1), 1.0, atol=1e-12)
    centre = 0.5 * (P1 + P2)
    # ≥ 1.5 m from every wall at every instant (a spline through clipped samples would overshoot them by 0.5 mm)
    assert centre.min() >= 1.5 and centre.max() <= 20.0 - 1.5
    speed = np.linalg.norm(np.diff(centre, axis=0), axis=1) / np.diff(t)
    assert abs(np.median(speed) - 1.5) < 0.01
    assert np.mean(np.abs(speed - 1.5) < 0.015) > 0.95  # slower only while brushing the volume's faces
    # the wand turns: its direction is not constant
    u = (P1 - P2)[::1000]
    assert np.min(u @ u[0]) < 0.5


def test_cube50_full_length_frame_clock_and_wand():
    cfg = load_scenario_config("cube50")
    assert (cfg.rate_hz, cfg.duration_s, cfg.frame_count) == (10.0, 600.0, 6000)
    assert cfg.camera_count == 50 and cfg.sigma_px == 0.5 and cfg.wand_length_m == 1.0
    sc = build_scenario("cube50", 0)  # the full 600 s (about 0.5 s to build)
    assert len(sc.frame_times_s) == 6000
    np.testing.assert_allclose(sc.frame_times_s, np.arange(6000) / 10.0, atol=0)
    obs, _ = sc.observations()
    ticks = obs.timestamp * 10.0
    assert np.abs(ticks - np.round(ticks)).max() < 1e-9  # timestamps on the shared 10 Hz clock
    assert len(np.unique(np.round(ticks))) > 5900  # the wand is seen in (almost) every frame
    P1, P2 = sc.wand_at(np.linspace(0.0, 600.0, 600001))
    np.testing.assert_allclose(np.linalg.norm(P1 - P2, axis=1), 1.0, atol=1e-12)
    centre = 0.5 * (P1 + P2)
    assert centre.min() >= 1.5 and centre.max() <= 18.5
    speed = np.linalg.norm(np.diff(centre, axis=0), axis=1) / 1e-3
    assert abs(np.median(speed) - 1.5) < 0.01 and np.mean(np.abs(speed - 1.5) < 0.015) > 0.95
    # the wand explores the whole allowed volume, not one corner of it
    assert np.all(centre.min(axis=0) < 3.0) and np.all(centre.max(axis=0) > 17.0)


# --------------------------------------------------------------------------------------------------
# room12
# --------------------------------------------------------------------------------------------------
def test_room12_cameras_near_the_ceiling_on_the_perimeter(room):
    assert len(room.camera_ids) == 12
    size = np.array([8.0, 6.0, 3.0])
    for cid in room.camera_ids:
        T = room.T_world_cam[cid]
        c, z_axis = T[:3, 3], T[:3, 2]
        assert 2.6 <= c[2] <= 2.9  # mount_height_m
        wall_dist = min(c[0], size[0] - c[0], c[1], size[1] - c[1])
        assert abs(wall_dist - 0.2) < 1e-9  # wall_inset_m
        assert z_axis[2] < 0  # looking down into the room
        # the optical axis passes through the aim box [2, 6] x [2, 4] x [0.6, 1.2] (roll does not move it)
        s = (np.linspace(0.6, 1.2, 601) - c[2]) / z_axis[2]
        pts = c + s[:, None] * z_axis
        e = 1e-9
        inside = (pts[:, 0] >= 2 - e) & (pts[:, 0] <= 6 + e) & (pts[:, 1] >= 2 - e) & (pts[:, 1] <= 4 + e)
        assert inside.any(), cid


def test_room12_lenses(room):
    sizes = set()
    for cam in room.intrinsics.values():
        sizes.add((cam.width, cam.height))
        f_range = {(1280, 720): (620.0, 680.0), (1920, 1080): (1100.0, 1200.0)}[(cam.width, cam.height)]
        assert cam.fx == cam.fy and f_range[0] <= cam.fx <= f_range[1]
        k1, k2, p1, p2, k3 = cam.dist
        assert -0.30 <= k1 <= -0.18 and 0.03 <= k2 <= 0.10 and abs(p1) <= 1e-3 and abs(p2) <= 1e-3 and k3 == 0
        assert cam.has_distortion
        # the lens model is invertible over the whole image, corners included
        corners = np.array([[-0.5, -0.5], [cam.width - 0.5, cam.height - 0.5], [cam.width - 0.5, -0.5]])
        xy = cam.undistort_pixels(corners)
        np.testing.assert_allclose(cam.project(np.c_[xy, np.ones(3)]), corners, atol=1e-8)
    assert sizes == {(1280, 720), (1920, 1080)}


def test_room12_wand(room):
    cfg = room.config
    assert (cfg.rate_hz, cfg.wand_length_m, cfg.sigma_px) == (30.0, 0.5, 0.7)
    assert len(room.frame_times_s) == 600
    P1, P2 = room.wand_at(_dense_times(room))
    np.testing.assert_allclose(np.linalg.norm(P1 - P2, axis=1), 0.5, atol=1e-12)
    c = 0.5 * (P1 + P2)
    assert c[:, 2].min() >= 0.4 and c[:, 2].max() <= 2.2  # height_range_m
    assert c[:, 0].min() >= 1.0 and c[:, 0].max() <= 7.0 and c[:, 1].min() >= 1.0 and c[:, 1].max() <= 5.0
    obs, _ = room.observations()
    assert len(set(obs.camera_id)) == 12  # every camera sees the wand in 20 s


def test_bottom_plane_and_plane_choice():
    sc = build_scenario("cube50", 1, overrides={"wand.duration_s": 1.0, "cameras.planes": ["bottom"],
                                                "cameras.count": 5})
    for T in sc.T_world_cam.values():
        assert T[2, 3] == 0.0
        assert 2.0 - 1e-9 <= math.degrees(math.acos(T[2, 2])) <= 20.0 + 1e-9  # looking up
