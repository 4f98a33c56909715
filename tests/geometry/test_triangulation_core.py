"""Triangulation: exact recovery without noise, statistical consistency with noise.

Views are T_cam_world; observations are normalised (undistorted) coordinates x = X/Z, y = Y/Z.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from camnet.geometry import se3, so3
from camnet.geometry.triangulation import depths, refine_point, triangulate_dlt, triangulate_two_view


def _look_at(centre: np.ndarray, target: np.ndarray, rng) -> np.ndarray:
    """T_cam_world of a camera at `centre` whose optical axis points at `target` (random roll)."""
    z = target - centre
    z /= np.linalg.norm(z)
    x = np.cross(z, rng.normal(size=3))
    x /= np.linalg.norm(x)
    R_world_cam = np.stack([x, np.cross(z, x), z], axis=1)
    return se3.inverse(se3.make(R_world_cam, centre))


def _rig(n_views: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n_views):
        ang = 2 * np.pi * k / n_views + rng.uniform(-0.3, 0.3)
        centre = np.array([6 * np.cos(ang), 6 * np.sin(ang), rng.uniform(1.0, 3.0)])
        out.append(_look_at(centre, rng.uniform(-0.5, 0.5, 3), rng))
    return out


def _observe(T_cams_world, X):
    pc = np.stack([se3.transform_points(T, X) for T in T_cams_world])  # (views, n, 3)
    assert (pc[..., 2] > 0).all()
    return pc[..., :2] / pc[..., 2:]


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 6), st.integers(0, 10**6))
def test_dlt_recovers_exact_points(n_views, seed):
    Ts = _rig(n_views, seed)
    X = np.random.default_rng(seed).uniform(-2, 2, (20, 3))
    xy = _observe(Ts, X)
    for j in range(len(X)):
        np.testing.assert_allclose(triangulate_dlt(Ts, xy[:, j]), X[j], atol=1e-9)
    # 3x4 [R|t] views are accepted as well as 4x4
    np.testing.assert_allclose(triangulate_dlt([T[:3] for T in Ts], xy[:, 0]), X[0], atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10**6))
def test_two_view_recovers_exact_points(seed):
    T1, T2 = _rig(2, seed)
    X = np.random.default_rng(seed).uniform(-2, 2, (50, 3))
    xy = _observe([T1, T2], X)
    np.testing.assert_allclose(triangulate_two_view(T1, T2, xy[0], xy[1]), X, atol=1e-9)


def test_two_view_is_invariant_to_the_world_frame():
    # the row normalisation must not make the result depend on where the world origin is
    T1, T2 = _rig(2, 5)
    X = np.random.default_rng(5).uniform(-2, 2, (10, 3))
    xy = _observe([T1, T2], X)
    T_world_new = se3.exp(np.array([100.0, -50.0, 20.0, 0.3, 0.2, -0.1]))  # new <- old
    X_new = triangulate_two_view(T1 @ se3.inverse(T_world_new), T2 @ se3.inverse(T_world_new), xy[0], xy[1])
    np.testing.assert_allclose(X_new, se3.transform_points(T_world_new, X), atol=1e-8)


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 6), st.integers(0, 10**6))
def test_refine_converges_to_the_exact_point_from_a_perturbed_start(n_views, seed):
    rng = np.random.default_rng(seed)
    Ts = np.stack(_rig(n_views, seed))
    X = rng.uniform(-2, 2, 3)
    xy = _observe(Ts, X[None])[:, 0]
    X0 = X + rng.normal(0, 0.05, 3)
    np.testing.assert_allclose(refine_point(Ts, xy, X0, iterations=10), X, atol=1e-10)


def test_depths_sign():
    T = _rig(2, 1)[0]
    front = se3.transform_points(se3.inverse(T), np.array([[0.1, 0.2, 3.0]]))
    behind = se3.transform_points(se3.inverse(T), np.array([[0.1, 0.2, -3.0]]))
    np.testing.assert_allclose(depths(T, front), [3.0], atol=1e-12)
    np.testing.assert_allclose(depths(T, behind), [-3.0], atol=1e-12)


def test_estimates_are_consistent_under_noise():
    """With σ on the normalised coordinates the refined point's error follows N(0, σ² (JᵀJ)⁻¹):
    its normalised squared error averages 3 (χ² with 3 d.o.f.), DLT and two-view agree with it to
    first order, and the refined point never has a larger reprojection error than its start."""
    rng = np.random.default_rng(42)
    sigma = 1e-3  # ≈ 0.5 px at f = 500 px
    n_points, n_views = 400, 4
    Ts = np.stack(_rig(n_views, 7))
    X_true = rng.uniform(-1.5, 1.5, (n_points, 3))
    xy_true = _observe(Ts, X_true)
    chi2, chi2_dlt, err_dlt, err_ref, err_2v = [], [], [], [], []
    for j in range(n_points):
        xy = xy_true[:, j] + rng.normal(0, sigma, (n_views, 2))
        X_dlt = triangulate_dlt(Ts, xy)
        X_ref = refine_point(Ts, xy, X_dlt, iterations=10)
        X_2v = triangulate_two_view(Ts[0], Ts[1], xy[:1], xy[1:2])[0]

        def reproj(Xp, xy=xy):
            return float(np.sum((_observe(Ts, Xp[None])[:, 0] - xy) ** 2))

        assert reproj(X_ref) <= reproj(X_dlt) + 1e-18
        # Fisher information of the point at the truth
        J = []
        for T in Ts:
            p = se3.transform_points(T, X_true[j][None])[0]
            R = T[:3, :3]
            J.append((R[0] - p[0] / p[2] * R[2]) / p[2])
            J.append((R[1] - p[1] / p[2] * R[2]) / p[2])
        info = np.asarray(J).T @ np.asarray(J) / sigma**2
        e = X_ref - X_true[j]
        chi2.append(e @ info @ e)
        e_dlt = X_dlt - X_true[j]
        chi2_dlt.append(e_dlt @ info @ e_dlt)
        err_dlt.append(np.linalg.norm(e_dlt))
        err_ref.append(np.linalg.norm(e))
        err_2v.append(np.linalg.norm(X_2v - X_true[j]))
    print(f"mean chi2 refined {np.mean(chi2):.3f}, dlt {np.mean(chi2_dlt):.3f}; median error m: refined "
          f"{np.median(err_ref):.2e}, dlt {np.median(err_dlt):.2e}, two-view {np.median(err_2v):.2e}")
    # mean of χ²(3) over 400 points: 3 ± 0.12 (1 σ); allow 4 σ
    assert abs(np.mean(chi2) - 3.0) < 0.5, np.mean(chi2)
    # DLT is not optimal but is close for a well-conditioned rig
    assert 3.0 - 0.5 < np.mean(chi2_dlt) < 3.0 * 1.5
    assert np.median(err_ref) <= np.median(err_dlt) * 1.02
    # two views only: larger errors, but same order (no gross failure)
    assert np.median(err_ref) < np.median(err_2v) < 5 * np.median(err_ref)
    assert np.median(err_2v) < 0.02


def test_noise_free_points_are_unchanged_by_rotating_the_rig():
    # the same scene seen through a rig rotated about the world origin gives rotated points
    Ts = _rig(3, 9)
    X = np.array([[0.2, -0.3, 0.5]])
    xy = _observe(Ts, X)
    R = so3.exp(np.array([0.3, -0.7, 1.1]))
    T_rot = se3.make(R, np.zeros(3))  # new world <- old world
    Ts_new = [T @ se3.inverse(T_rot) for T in Ts]
    np.testing.assert_allclose(triangulate_dlt(Ts_new, xy[:, 0]), R @ X[0], atol=1e-10)
