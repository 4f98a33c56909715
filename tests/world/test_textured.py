"""The textured test world (camnet/world/textured.py) against its own ground truth: determinism, the renderer's
geometry to a fraction of a pixel, occlusion, the true vision graph's shape, SIFT matches that agree with the true
correspondences, and `camnet sim scene` files that camnet's readers load."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from camnet.calib.formats import read_ground_truth, read_intrinsics
from camnet.errors import InputError
from camnet.geometry.camera import PinholeCamera
from camnet.world import textured as tw
from camnet.world.scenarios import look_rotation

N_VIEWS = 20  # the smallest "default" scene size (docs/scenes.md: 20-60 views)


@pytest.fixture(scope="module")
def scenes():
    """One scene per kind, built on first use (geometry and graph only; textures are drawn when rendered)."""
    cache: dict[str, tw.TexturedScene] = {}

    def get(kind: str) -> tw.TexturedScene:
        if kind not in cache:
            cache[kind] = tw.make_scene(kind, N_VIEWS, 0)
        return cache[kind]

    return get


def _pose(centre, aim) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = look_rotation(np.asarray(aim, float) - np.asarray(centre, float), np.array([0.0, 0.0, -1.0]))
    T[:3, 3] = centre
    return T


def test_same_seed_same_scene_and_images_other_seed_other_scene():
    """(The CLI test below renders a scene made twice: the same image.)"""
    a, b = tw.make_scene("courtyard", 3, 7), tw.make_scene("courtyard", 3, 7)
    for va, vb in zip(a.views, b.views, strict=True):
        assert va.camera == vb.camera and np.array_equal(va.T_world_cam, vb.T_world_cam)
    assert all(np.array_equal(p.corners_world, q.corners_world) for p, q in zip(a.planes, b.planes, strict=True))
    small = sorted(range(len(a.planes)), key=lambda k: a.planes[k].area_m2)[:3]
    assert all(np.array_equal(a.planes[k].texture, b.planes[k].texture) for k in small)
    assert np.array_equal(tw.render_view(a, 1, seed=3), tw.render_view(a, 1, seed=3))
    assert not np.array_equal(tw.render_view(a, 1, seed=3), tw.render_view(a, 1, seed=4))  # the noise's seed
    c = tw.make_scene("courtyard", 3, 8)
    assert not np.allclose(c.views[0].T_world_cam, a.views[0].T_world_cam)
    assert not np.array_equal(c.planes[small[0]].texture, a.planes[small[0]].texture)


def test_intrinsics_vary_within_the_stated_ranges(scenes):
    cams = [v.camera for kind in tw.KINDS for v in scenes(kind).views]
    f = np.array([c.fx for c in cams]) / (tw.F_OVER_WIDTH * 640)
    assert f.min() >= 1 - tw.F_SPREAD and f.max() <= 1 + tw.F_SPREAD and f.max() - f.min() > 0.25
    assert all(c.fx == c.fy for c in cams)
    assert max(abs(c.cx - 319.5) for c in cams) <= tw.PRINCIPAL_JITTER_PX
    assert max(abs(c.cy - 239.5) for c in cams) <= tw.PRINCIPAL_JITTER_PX
    k1 = np.array([c.dist[0] for c in cams])
    k2 = np.array([c.dist[1] for c in cams])
    assert tw.K1_RANGE[0] <= k1.min() and k1.max() <= tw.K1_RANGE[1] and np.ptp(k1) > 0.05
    assert tw.K2_RANGE[0] <= k2.min() and k2.max() <= tw.K2_RANGE[1]


def _marker_scene() -> tuple[tw.TexturedScene, np.ndarray]:
    """An 8 × 6 m wall of 1 cm texels with 30 Gaussian blobs (σ 4 texels) at known texels, seen by four distorted
    cameras: 4 m away, 6 m and to the side, 20 m away (the render samples mip level 2 there) and 61° oblique."""
    W, H = 800, 600
    rng = np.random.default_rng(3)
    gs, gt = np.meshgrid(np.linspace(60, W - 60, 6), np.linspace(60, H - 60, 5))
    st = np.stack([gs.ravel(), gt.ravel()], 1) + rng.uniform(-15, 15, (30, 2))
    yy, xx = np.mgrid[0:H, 0:W]
    img = np.full((H, W), 30.0)
    for s, t in st:
        img += 190 * np.exp(-((xx - s) ** 2 + (yy - t) ** 2) / (2 * 4.0 ** 2))
    plane = tw.TexturedPlane(tw._vertical((0, 0, 0), (0, -1, 0), 8.0, 6.0), np.clip(img, 0, 255).astype(np.uint8))
    c = plane.corners_world
    X = c[0] + (st[:, :1] + 0.5) / W * (c[1] - c[0]) + (st[:, 1:] + 0.5) / H * (c[3] - c[0])
    views = []
    for k, (pos, f, d) in enumerate([((0.5, -4, 3), 520, (-0.1, 0.03)), ((3, -6, 2.5), 600, (0.02, -0.01)),
                                     ((-2, -20, 3), 480, (-0.12, 0.04)), ((-9, -5, 3), 500, (-0.05, 0.0))]):
        cam = PinholeCamera(640, 480, f, f, 321.0, 238.5, (d[0], d[1], 0.0, 0.0, 0.0))
        views.append(tw.SceneView(str(k), cam, _pose(pos, (0, 0, 3.0))))
    return tw.TexturedScene("markers", 0, views, [plane]), X


def test_rendered_markers_sit_where_the_camera_model_projects_them():
    """Each blob's intensity centroid in the render (no noise) is within 0.5 px of PinholeCamera.project of its
    centre: homography, mip levels, distortion remap and blur together put texels where camnet's model says."""
    scene, X = _marker_scene()
    r = 9
    checked = 0
    for i in range(len(scene.views)):
        im = tw.render_view(scene, i, noise_sigma=0.0).astype(float)
        uv = tw.project(scene, i, X)
        for p in uv[tw.visible(scene, i, X, margin_px=r + 2)]:
            x0, y0 = np.round(p).astype(int)
            e = r + 3  # the window and the blur's reach
            corners = np.array([[x0 - e, y0 - e], [x0 + e, y0 - e], [x0 - e, y0 + e], [x0 + e, y0 + e]], float)
            if np.any(tw.backproject(scene, i, corners)[1] < 0):
                continue  # the window reaches past the wall's edge
            win = np.clip(im[y0 - r:y0 + r + 1, x0 - r:x0 + r + 1] - 30.0, 0, None)
            gy, gx = np.mgrid[y0 - r:y0 + r + 1, x0 - r:x0 + r + 1]
            centroid = np.array([(win * gx).sum(), (win * gy).sum()]) / win.sum()
            assert np.linalg.norm(centroid - p) < 0.5, (i, p, centroid)
            checked += 1
    assert checked >= 80


def test_backproject_and_project_are_inverse_and_visible(scenes):
    scene = scenes("room")
    rng = np.random.default_rng(0)
    for i in (0, 7):
        uv = rng.uniform([0, 0], [639, 479], (200, 2))
        X, plane = tw.backproject(scene, i, uv)
        hit = plane >= 0
        assert hit.mean() > 0.95  # a closed room: every ray meets a surface
        assert np.abs(tw.project(scene, i, X[hit]) - uv[hit]).max() < 1e-6
        assert tw.visible(scene, i, X[hit]).all()


def test_a_point_behind_a_nearer_plane_is_hidden_and_rendered_as_that_plane():
    back = tw.TexturedPlane(tw._vertical((0, 2, 0), (0, -1, 0), 10.0, 6.0), np.full((60, 100), 200, np.uint8))
    front = tw.TexturedPlane(tw._vertical((0, 0, 1), (0, -1, 0), 2.0, 2.0), np.full((20, 20), 50, np.uint8))
    cam = PinholeCamera(640, 480, 500, 500, 319.5, 239.5, (-0.05, 0.01, 0.0, 0.0, 0.0))
    views = [tw.SceneView("0", cam, _pose((0, -5, 2), (0, 2, 2))),  # in front of both
             tw.SceneView("1", cam, _pose((0, 6, 2), (0, 0, 2)))]  # behind the back plane: sees no front face
    scene = tw.TexturedScene("test", 0, views, [back, front])
    hidden = np.array([[0.0, 2.0, 2.0], [0.5, 2.0, 2.5]])  # on the back plane, behind the front one from view 0
    shown = np.array([[3.0, 2.0, 2.0], [-3.0, 2.0, 4.0]])
    assert not tw.visible(scene, 0, hidden).any()
    assert tw.visible(scene, 0, shown).all()
    assert tw.visible(scene, 0, np.array([[0.0, 0.0, 2.0]])).all()  # the front plane itself
    assert not tw.visible(scene, 1, np.vstack([hidden, shown])).any()  # seen from behind
    img = tw.render_view(scene, 0, noise_sigma=0.0)
    for X, grey in ((hidden, 50), (shown, 200)):
        for u, v in np.round(tw.project(scene, 0, X)).astype(int):
            assert abs(int(img[v, u]) - grey) <= 1
    _, plane = tw.backproject(scene, 0, tw.project(scene, 0, hidden))
    assert list(plane) == [1, 1]
    assert np.abs(tw.render_view(scene, 1, noise_sigma=0.0).astype(float) - scene.sky_grey).max() <= 31  # sky only


@pytest.mark.parametrize("kind", tw.KINDS)
def test_true_vision_graph_is_connected_and_far_from_complete(scenes, kind):
    scene = scenes(kind)
    n = len(scene.views)
    edges = tw.true_vision_graph(scene)
    assert all(0 <= a < b < n for a, b in edges)
    assert len(tw._components(n, edges)) == 1
    pairs = n * (n - 1) // 2
    assert 0.1 * pairs <= len(edges) <= 0.5 * pairs
    ov = tw.view_overlap(scene)
    S = np.minimum(ov, ov.T)[np.triu_indices(n, 1)]
    assert np.mean(S == 0) >= 0.15  # many pairs share nothing alike
    assert np.mean((S > 0) & (S < tw.MIN_OVERLAP)) >= 0.1  # some weakly
    assert np.sum(S >= 0.3) >= 2  # some strongly
    assert edges == {(int(a), int(b)) for a, b in zip(*np.nonzero(np.triu(np.minimum(ov, ov.T) >= 0.1, 1)),
                                                      strict=True)}


def _sift_pair(scene, a: int, b: int, sift, cache) -> tuple[int, float, int]:
    """(ratio-test matches, share within 3 px of the true correspondence, MAGSAC fundamental-matrix inliers)."""
    for i in (a, b):
        if i not in cache:
            kp, des = sift.detectAndCompute(tw.render_view(scene, i), None)
            cache[i] = (np.array([k.pt for k in kp]), des)
    (pa, da), (pb, db) = cache[a], cache[b]
    knn = cv2.BFMatcher(cv2.NORM_L2).knnMatch(da, db, k=2)
    good = [m[0] for m in knn if len(m) == 2 and m[0].distance < 0.75 * m[1].distance]
    # one match per feature of b (the best): many features matching one point make any F fit them all
    best = {}
    for m in good:
        if m.trainIdx not in best or m.distance < best[m.trainIdx].distance:
            best[m.trainIdx] = m
    good = list(best.values())
    ua = pa[[m.queryIdx for m in good]]
    ub = pb[[m.trainIdx for m in good]]
    X, plane = tw.backproject(scene, a, ua)
    hit = plane >= 0
    ok = np.zeros(len(good), bool)
    ok[hit] = tw.visible(scene, b, X[hit]) & (np.linalg.norm(tw.project(scene, b, X[hit]) - ub[hit], axis=1) < 3.0)
    inliers = 0
    if len(good) >= 8:
        _, mask = cv2.findFundamentalMat(ua, ub, cv2.USAC_MAGSAC, 1.0, 0.999, 10000)
        inliers = 0 if mask is None else int(mask.sum())
    return len(good), float(ok.mean()) if len(good) else 0.0, inliers


def test_sift_matches_agree_with_the_true_correspondences(scenes):
    scene = scenes("courtyard")
    n = len(scene.views)
    ov = tw.view_overlap(scene)
    S = np.minimum(ov, ov.T)
    iu = np.triu_indices(n, 1)
    best = int(np.argmax(S[iu]))
    a, b = iu[0][best], iu[1][best]
    G = tw.view_overlap(scene, alike=False)  # nothing in common at all
    zero = [(i, j) for i, j in zip(*iu, strict=True) if G[i, j] == 0 and G[j, i] == 0 and {i, j} & {a, b}]
    sift, cache = cv2.SIFT_create(), {}
    matches, correct, inliers = _sift_pair(scene, a, b, sift, cache)
    assert matches >= 100 and correct >= 0.8, (a, b, matches, correct)
    c, d = zero[0]
    matches0, correct0, inliers0 = _sift_pair(scene, c, d, sift, cache)
    assert correct0 == 0.0 and inliers0 < 20 and inliers >= 5 * max(inliers0, 1), (c, d, matches0, inliers0)


def test_camnet_sim_scene_writes_files_camnet_reads(cli, tmp_path):
    code, out, err = cli(["sim", "scene", "room", "--views", "3", "--seed", "2", "--width", "320", "--height", "240",
                          "--out", str(tmp_path)])
    assert code == 0, err
    assert "3 views" in out and "true vision graph: 3 nodes" in out
    scene = tw.make_scene("room", 3, 2, width=320, height=240)
    intr = read_intrinsics(tmp_path / "intrinsics.json")
    truth = read_ground_truth(tmp_path / "ground_truth.json")
    assert set(intr) == set(truth.cameras) == {"0", "1", "2"} and truth.reference_camera == "0"
    for i, v in enumerate(scene.views):
        assert intr[v.name] == v.camera
        assert np.allclose(truth.cameras[v.name].T_world_camera, v.T_world_cam, atol=1e-12)
        img = cv2.imread(str(tmp_path / tw.image_name(i, 3)), cv2.IMREAD_UNCHANGED)
        assert img.dtype == np.uint8 and img.shape == (240, 320)
        if i == 0:  # the same scene made again renders the same image
            assert np.array_equal(img, tw.render_view(scene, i))
    graph = json.loads((tmp_path / "ground_truth.json").read_text())["vision_graph"]
    assert {tuple(e) for e in graph["edges"]} == {(str(a), str(b)) for a, b in tw.true_vision_graph(scene)}
    assert graph["min_overlap"] == tw.MIN_OVERLAP


@pytest.mark.parametrize(("argv", "message"), [
    (["castle"], "unknown scene kind 'castle'; expected one of building, room, courtyard"),
    (["room", "--views", "1"], "at least 2 views"),
    (["room", "--views", "2", "--width", "16"], "at least 32×32 pixels"),
    (["courtyard", "--views", "2", "--noise-sigma", "-1"], "noise_sigma must be a finite number ≥ 0"),
])
def test_camnet_sim_scene_bad_input_is_a_one_line_error(cli, tmp_path, argv, message):
    code, _, err = cli(["sim", "scene", *argv, "--out", str(tmp_path)])
    assert code == 2 and message in err and "Traceback" not in err


def test_bad_planes_are_refused():
    with pytest.raises(InputError, match="parallelogram"):
        tw.TexturedPlane(np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0.5], [0, 1, 0]]), np.zeros((4, 4), np.uint8))
    with pytest.raises(InputError, match="uint8"):
        tw.TexturedPlane(np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]), np.zeros((4, 4), np.float32))
    scene, _ = _marker_scene()
    with pytest.raises(InputError, match="view 5 does not exist"):
        tw.render_view(scene, 5)
