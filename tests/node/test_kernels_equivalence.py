"""The node's vectorised kernels against straightforward reference computations (the loops over frames, rows,
candidates and cells they replace), on cube50 (seed 0) data and small hand-made cases.

Tolerances: exact where the arithmetic is the same; relative 1e-12 where only the order of operations differs;
1e-9 on poses and covariances after an iterative solve.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from camnet import wire
from camnet.calib.bundle import tangent_basis
from camnet.errors import WireError
from camnet.geometry import se3, so3
from camnet.node import fusion
from camnet.node import local_ba as lb
from camnet.node.correspondences import Cells, PairSet
from camnet.world.scenarios import build_scenario


@pytest.fixture(scope="module")
def world():
    """cube50's camera 14 (the one with most frames shared with its radio neighbours), its neighbours within
    10 m, and the first 300 frames it shares with any of them."""
    sc = build_scenario("cube50", 0)
    ids = list(sc.camera_ids)
    frames = sc.observations()[0].wand_frames()
    cams = {j: sc.intrinsics[c] for j, c in enumerate(ids)}
    T_world = {j: sc.T_world_cam[c] for j, c in enumerate(ids)}
    own = 14
    nbrs = [k for k in cams if k != own and np.linalg.norm(T_world[k][:3, 3] - T_world[own][:3, 3]) <= 10.0]
    own_f = frames[ids[own]]
    own_uv, nbr_uv = [], []
    for t in sorted(own_f):
        d = {k: frames[ids[k]][t] for k in nbrs if t in frames[ids[k]]}
        if d:
            own_uv.append(own_f[t])
            nbr_uv.append(d)
    return {"cams": cams, "T_world": T_world, "own": own, "nbrs": nbrs, "own_uv": own_uv[:300],
            "nbr_uv": nbr_uv[:300], "L": sc.wand_length_m}


# --- local_ba ---------------------------------------------------------------------------------------------
def ref_evaluate(prob: lb._Problem, T_world, m, u, jac):
    """_Problem.evaluate one camera and one LED at a time."""
    R = len(prob.f)
    r = np.empty((R, 4))
    front = np.ones(R, dtype=bool)
    A = np.zeros((R, 4, 6))
    B = np.zeros((R, 4, 5))
    Bu = tangent_basis(u)
    for ci, rows in prob.groups:
        T_cw = se3.inverse(T_world[ci])
        Rcw, tcw = T_cw[:3, :3], T_cw[:3, 3]
        fr = prob.f[rows]
        for led, sgn in ((0, 1.0), (1, -1.0)):
            X = m[fr] + sgn * prob.h * u[fr]
            pc = X @ Rcw.T + tcw
            front[rows] &= pc[:, 2] > 1e-6
            pc[:, 2] = np.maximum(pc[:, 2], 1e-6)
            p, J = prob.cams[ci].project_with_jacobian(pc)
            r[rows, 2 * led:2 * led + 2] = p - prob.uv[rows, led]
            n = len(rows)
            dX_ds = np.concatenate([np.broadcast_to(np.eye(3), (n, 3, 3)), sgn * prob.h * Bu[fr]], axis=2)
            B[rows, 2 * led:2 * led + 2] = J @ Rcw @ dX_ds
            dX_dxi = np.concatenate([-np.broadcast_to(np.eye(3), (n, 3, 3)), so3.hat(X)], axis=2)
            A[rows, 2 * led:2 * led + 2] = J @ Rcw @ dX_dxi
    return r, A, B, Bu, front


def test_problem_evaluate_matches_per_camera_loop(world):
    peers = sorted({k for d in world["nbr_uv"] for k in d})
    index = {k: j + 1 for j, k in enumerate(peers)}
    cams = [world["cams"][world["own"]]] + [world["cams"][k] for k in peers]
    rng = np.random.default_rng(0)
    T_world = [se3.exp(rng.normal(0, 0.01, 6)) @ world["T_world"][world["own"]]] + [world["T_world"][k]
                                                                                   for k in peers]
    F = len(world["own_uv"])
    rf, rc, ruv = list(range(F)), [0] * F, list(world["own_uv"])
    for fi, d in enumerate(world["nbr_uv"]):
        for k, v in d.items():
            rf.append(fi)
            rc.append(index[k])
            ruv.append(v)
    prob = lb._Problem(cams, np.asarray(rf), np.asarray(rc), np.stack(ruv), F, world["L"])
    m, u, _ = lb._triangulate(prob, T_world, cams)
    Tw = T_world[0]
    m[0] = Tw[:3, 3] - 2.0 * Tw[:3, 2]  # a wand behind the own camera: front flags and the clamped depth
    got = prob.evaluate(T_world, m, u, jac=True)
    ref = ref_evaluate(prob, T_world, m, u, jac=True)
    for a, b in zip(got, ref, strict=True):
        np.testing.assert_array_equal(a, b)  # the same products, a camera's GEMM or a row's block at a time
    assert not got[4].all()


def ref_neighbour_points(cam_own, own_uv, nbr_uv, nbr_cams, nbr_T_world):
    """resect_own_pose's triangulation, one frame and one LED at a time."""
    Xs, xs = [], []
    for u, d in zip(own_uv, nbr_uv, strict=True):
        if len(d) < 2:
            continue
        for led in (0, 1):
            M = np.zeros((3, 3))
            b = np.zeros(3)
            dirs = []
            for k, v in d.items():
                Tw = nbr_T_world[k]
                xy = nbr_cams[k].undistort_pixels(v[led:led + 1])[0]
                ray = Tw[:3, :3] @ np.array([xy[0], xy[1], 1.0])
                ray /= np.linalg.norm(ray)
                P = np.eye(3) - np.outer(ray, ray)
                M += P
                b += P @ Tw[:3, 3]
                dirs.append(ray)
            if max(np.degrees(np.arccos(np.clip(a @ c, -1, 1))) for a in dirs for c in dirs) < 2.0:
                continue
            Xs.append(np.linalg.solve(M, b))
            xs.append(cam_own.undistort_pixels(u[led:led + 1])[0])
    return np.asarray(Xs), np.asarray(xs)


def test_neighbour_points_match_per_frame_loop(world):
    T_nbr = {k: world["T_world"][k] for k in world["nbrs"]}
    args = (world["cams"][world["own"]], world["own_uv"], world["nbr_uv"], world["cams"], T_nbr)
    X, x = lb._neighbour_points(*args)
    X_ref, x_ref = ref_neighbour_points(*args)
    assert X.shape == X_ref.shape and len(X) > 50
    np.testing.assert_array_equal(X, X_ref)  # the same products, one stacked call per step
    np.testing.assert_array_equal(x, x_ref)


def test_neighbour_points_skip_parallel_rays():
    cam = lb.PinholeCamera(640, 480, 500.0, 500.0, 320.0, 240.0)
    T0 = np.eye(4)
    T1 = se3.make(np.eye(3), np.array([1e-3, 0.0, 0.0]))  # a 1 mm baseline at 5 m: rays 0.01° apart
    T2 = se3.make(so3.exp(np.array([0.0, -0.2, 0.0])), np.array([1.0, 0.0, 0.0]))
    p = np.array([[0.1, 0.0, 5.0], [-0.1, 0.0, 5.0]])

    def uv(T):
        return cam.project(se3.transform_points(se3.inverse(T), p))

    own = [uv(T0), uv(T0)]
    nbr = [{1: uv(T0), 2: uv(T1)}, {1: uv(T0), 3: uv(T2)}]
    cams = {1: cam, 2: cam, 3: cam}
    Ts = {1: T0, 2: T1, 3: T2}
    X, _ = lb._neighbour_points(cam, own, nbr, cams, Ts)
    X_ref, _ = ref_neighbour_points(cam, own, nbr, cams, Ts)
    assert len(X) == len(X_ref) == 2  # the first frame's rays are too close to parallel
    np.testing.assert_allclose(X, p, atol=1e-9)
    np.testing.assert_array_equal(X, X_ref)


def test_undistort_each_matches_single_points(world):
    cam = world["cams"][world["own"]]
    uv = np.concatenate([np.asarray(world["own_uv"]).reshape(-1, 2), [[0.0, 0.0], [cam.width, cam.height]]])
    got = lb._undistort_each(cam, uv)
    ref = np.concatenate([cam.undistort_pixels(p[None]) for p in uv])
    np.testing.assert_array_equal(got, ref)


# --- fusion -----------------------------------------------------------------------------------------------
def ref_fuse_se3(candidates, infos, T_start=None, iterations=10, tol=1e-10):
    T = np.array(candidates[0] if T_start is None else T_start, dtype=float)
    for _ in range(iterations):
        g = np.zeros(6)
        H = np.zeros((6, 6))
        for C, W in zip(candidates, infos, strict=True):
            e = se3.log(C @ se3.inverse(T))
            Jinv = se3.left_jacobian_inv(-e)
            H += Jinv.T @ W @ Jinv
            g += Jinv.T @ W @ e
        delta = np.linalg.solve(H + 1e-12 * np.eye(6), g)
        T = se3.exp(delta) @ T
        if float(np.linalg.norm(delta)) < tol:
            break
    return T


def ref_gate(candidates, covs, T_start=None, threshold=fusion.CHI2_6DOF_999):
    keep = list(range(len(candidates)))
    while len(keep) >= 3:
        T = ref_fuse_se3([candidates[m] for m in keep], [fusion.safe_inv(covs[m]) for m in keep], T_start, 4)
        d2 = [fusion.mahalanobis2(candidates[j], T, covs[j]) for j in keep]
        worst = int(np.argmax(d2))
        if d2[worst] <= threshold:
            break
        keep.pop(worst)
    return keep


def _candidates(seed, n=6, outliers=2):
    rng = np.random.default_rng(seed)
    T0 = se3.exp(rng.normal(0, 1, 6))
    cands, covs = [], []
    for j in range(n):
        M = rng.normal(size=(6, 6)) * 0.01
        S = M @ M.T + np.diag([1e-4] * 3 + [1e-5] * 3)
        xi = rng.multivariate_normal(np.zeros(6), S) + (rng.normal(0, 0.3, 6) if j < outliers else 0.0)
        cands.append(se3.exp(xi) @ T0)
        covs.append(S)
    return cands, covs, T0


@pytest.mark.parametrize("seed", range(4))
def test_fuse_and_gate_match_reference(seed):
    cands, covs, T0 = _candidates(seed)
    infos = [fusion.safe_inv(S) for S in covs]
    T, _ = fusion.fuse_se3(cands, infos, T0)
    np.testing.assert_allclose(T, ref_fuse_se3(cands, infos, T0), rtol=0, atol=1e-12)
    assert fusion.gate_candidates(cands, covs, T0) == ref_gate(cands, covs, T0)


# --- wire -------------------------------------------------------------------------------------------------
def test_unpack_cov_matches_triangle_fill():
    rng = np.random.default_rng(0)
    for _ in range(20):
        v = tuple(rng.normal(size=21))
        S = np.zeros((6, 6))
        S[np.triu_indices(6)] = v
        ref = S + np.triu(S, 1).T
        np.testing.assert_array_equal(wire.unpack_cov(v), ref)


@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan])
def test_finite_check_matches_per_value_check(bad):
    big = float(np.finfo(np.float32).max)
    wire._finite((1.0, -big, big, big, 0.0), "x")  # a finite sum
    wire._finite((1e308, 1e308, -1e308), "x")  # the sum overflows: every value is looked at
    for pos in (0, 3, 5):
        v = [0.5] * 6
        v[pos] = bad
        with pytest.raises(WireError, match="non-finite"):
            wire._finite(tuple(v), "x")


# --- correspondences --------------------------------------------------------------------------------------
def ref_crowded_victim(cells, c, rng):
    counts: dict[int, int] = {}
    for x in cells:
        counts[x] = counts.get(x, 0) + 1
    c_max = max(counts.values())
    victim_cell = c if counts.get(c, 0) + 1 > c_max else max(counts, key=lambda x: (counts[x], x))
    members = [j for j, x in enumerate(cells) if x == victim_cell]
    return members[int(rng.integers(len(members)))]


def test_the_victim_is_drawn_as_the_reference_draws_it_while_slots_are_replaced():
    rng = np.random.default_rng(5)
    for trial in range(60):
        n_cells = 1 + trial % 40
        cells = [int(x) for x in rng.integers(0, n_cells, 1 + trial % 150)]
        index = Cells(cells)
        for _ in range(20):  # replace the victim of each new frame, as a full set does
            c = int(rng.integers(0, n_cells + 5))
            a, b = np.random.default_rng(trial), np.random.default_rng(trial)
            j = index.victim(c, a)
            assert j == ref_crowded_victim(cells, c, b)
            assert a.integers(1 << 30) == b.integers(1 << 30)  # the same draws consumed
            cells[j] = c
            index.replace(j, c)
            assert index.of_slot == cells
            assert index.members == {x: [i for i, y in enumerate(cells) if y == x] for x in set(cells)}


def test_the_victim_spares_the_slots_asked_for_and_draws_among_the_others():
    index = Cells([0, 1, 1, 1, 2])
    kept = {1, 3}
    picks = {index.victim(5, np.random.default_rng(s), lambda slots: [j in kept for j in slots]) for s in range(20)}
    assert picks == {2}  # cell 1 is the most crowded; of its slots 1-3, slot 2 alone is outside `kept`
    picks = {index.victim(5, np.random.default_rng(s), lambda slots: [True] * len(slots)) for s in range(40)}
    assert picks == {1, 2, 3}  # every slot asks to be kept: any of the cell's


def ref_cell(ps: PairSet, uv_i, uv_k):
    def g(uv, size):
        m = uv.mean(axis=0)
        gx = int(np.clip(m[0] / size[0] * 4, 0, 3))
        gy = int(np.clip(m[1] / size[1] * 4, 0, 3))
        return gx * 4 + gy

    depth_bin = int(float(np.linalg.norm(uv_i[0] - uv_i[1])) > 0.08 * max(ps.size_i))
    return (g(uv_i, ps.size_i) * 16 + g(uv_k, ps.size_k)) * 2 + depth_bin


def test_pair_cells_match_array_form():
    ps = PairSet(150, (640, 480), (800, 600))
    rng = np.random.default_rng(1)
    for _ in range(2000):
        uv_i = rng.uniform(-100, 900, (2, 2))
        uv_k = rng.uniform(-100, 900, (2, 2))
        assert ps._cell(uv_i, uv_k) == ref_cell(ps, uv_i, uv_k)
    edge = np.array([[0.0, 0.0], [640.0, 480.0]])  # cell boundaries and the image corners
    assert ps._cell(edge, edge) == ref_cell(ps, edge, edge)


def ref_frame_observations(frames, index):
    rc, rf, rl, ruv = [], [], [], []
    for n_f, views in enumerate(frames):
        for k, uv in views.items():
            for led in (0, 1):
                rc.append(index[k])
                rf.append(n_f)
                rl.append(led)
                ruv.append(uv[led])
    return np.asarray(rc), np.asarray(rf), np.asarray(rl), np.asarray(ruv, dtype=float)


def test_frame_observations_match_row_loop(world):
    frames = [{-1: u, **d} for u, d in zip(world["own_uv"], world["nbr_uv"], strict=True)]
    index = {-1: 0, **{k: j + 1 for j, k in enumerate(world["nbrs"])}}
    got = lb.frame_observations(frames, index)
    for a, b in zip((got.cam, got.frame, got.led, got.uv), ref_frame_observations(frames, index), strict=True):
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)
    empty = lb.frame_observations([], index)
    for a, b in zip((empty.cam, empty.frame, empty.led, empty.uv), ref_frame_observations([], index), strict=True):
        assert a.shape == b.shape and a.dtype == b.dtype


def test_measurement_window_probes_in_the_same_order():
    from camnet.node.correspondences import MeasurementWindow

    w = MeasurementWindow()
    rng = np.random.default_rng(2)
    for t in rng.choice(200, 60, replace=False):
        w.add(int(t), rng.normal(size=(2, 2)))

    def ref_get(t_ms, tol_ms):
        for d in (0, *(s * k for k in range(1, tol_ms + 1) for s in (-1, 1))):
            v = w.by_t.get(t_ms + d)
            if v is not None:
                return t_ms + d, v
        return None

    for t in range(-5, 205):
        for tol in (0, 1, 3):
            a, b = w.get(t, tol), ref_get(t, tol)
            assert (a is None) == (b is None)
            if a is not None:
                assert a[0] == b[0] and a[1] is b[1]
