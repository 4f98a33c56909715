"""Two-view wand pose and the bundle adjuster's algebra, on synthetic pairs with known truth."""

from __future__ import annotations

import numpy as np
import pytest

from camnet.calib.twoview import PairFailure, estimate_pair
from camnet.geometry import se3, so3
from camnet.geometry.camera import PinholeCamera
from camnet.world.scenarios import look_rotation

CAM = PinholeCamera(640, 480, 500.0, 500.0, 319.5, 239.5, (-0.05, 0.01, 0.0, 0.0, 0.0))
L = 1.0


def _pair(facing: bool, n: int, rng, sigma=0.5, swaps=0):
    """Camera i at the origin looking +z; camera k 6 m to the side looking at the same volume, or (facing)
    10 m ahead looking back at camera i (relative rotation ≈ 180°)."""
    if facing:
        R = look_rotation(np.array([0.0, 0.0, -1.0]), np.array([0.0, 1.0, 0.0]))
        T_i_k = se3.make(R, np.array([0.3, -0.2, 10.0]))
    else:
        R = look_rotation(np.array([-0.5, 0.0, 1.0]), np.array([0.0, 1.0, 0.0]))
        T_i_k = se3.make(R, np.array([6.0, 0.3, 0.5]))
    centre = np.array([0.0, 0.0, 5.0]) + rng.uniform(-1.5, 1.5, (n, 3))
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    P = np.stack([centre + 0.5 * L * u, centre - 0.5 * L * u], axis=1)  # (n, 2, 3) in camera i
    T_k_i = se3.inverse(T_i_k)
    uv_i = CAM.project(P) + rng.normal(0, sigma, (n, 2, 2))
    uv_k = CAM.project(se3.transform_points(T_k_i, P)) + rng.normal(0, sigma, (n, 2, 2))
    for j in range(swaps):
        uv_k[j] = uv_k[j, ::-1].copy()
    return T_i_k, uv_i, uv_k


def _err(T_true, T_est):
    return se3.log(T_true @ se3.inverse(T_est))  # left error, the covariance's convention


@pytest.mark.parametrize("facing", [False, True])
def test_ml_pose_is_accurate_and_its_covariance_describes_the_error(facing):
    rng = np.random.default_rng(7)
    nees = []
    for _ in range(12):
        T_true, uv_i, uv_k = _pair(facing, 120, rng)
        est = estimate_pair(CAM, CAM, uv_i, uv_k, L, rng=rng)
        e = _err(T_true, est.T_cam_i_cam_k)
        nees.append(float(e @ np.linalg.solve(est.cov, e)))
        assert np.linalg.norm(e[:3]) < 0.05 and np.degrees(np.linalg.norm(e[3:])) < 0.3
        assert est.sigma_px == pytest.approx(0.5, rel=0.25)
    # 12 draws of χ²(6): the mean has a standard deviation of 1.0 around 6
    assert 3.0 < np.mean(nees) < 10.0


def test_rotation_near_180_degrees_is_handled():
    rng = np.random.default_rng(3)
    T_true, uv_i, uv_k = _pair(True, 80, rng)
    assert np.degrees(so3.angle_between(np.eye(3), T_true[:3, :3])) > 170
    est = estimate_pair(CAM, CAM, uv_i, uv_k, L)
    assert np.degrees(so3.angle_between(T_true[:3, :3], est.T_cam_i_cam_k[:3, :3])) < 0.3


def test_swapped_frames_are_rejected_and_do_not_bias_the_pose():
    rng = np.random.default_rng(11)
    T_true, uv_i, uv_k = _pair(False, 150, rng, swaps=8)
    est = estimate_pair(CAM, CAM, uv_i, uv_k, L, rng=rng)
    assert not est.inliers[:8].any()  # every swapped frame rejected
    assert est.inliers[8:].mean() > 0.97  # and almost no good one
    e = _err(T_true, est.T_cam_i_cam_k)
    assert float(e @ np.linalg.solve(est.cov, e)) < 25.0  # within ~4σ in 6 dof


def test_warm_start_gives_the_same_answer():
    rng = np.random.default_rng(5)
    T_true, uv_i, uv_k = _pair(False, 100, rng)
    cold = estimate_pair(CAM, CAM, uv_i, uv_k, L)
    warm = estimate_pair(CAM, CAM, uv_i, uv_k, L, T_init_cam_i_cam_k=T_true)
    assert np.linalg.norm(_err(cold.T_cam_i_cam_k, warm.T_cam_i_cam_k)) < 1e-6


def test_faithful_variant_follows_the_paper_and_is_less_accurate_on_average():
    rng = np.random.default_rng(9)
    ml_err, f_err = [], []
    for _ in range(8):
        T_true, uv_i, uv_k = _pair(False, 60, rng)
        ml = estimate_pair(CAM, CAM, uv_i, uv_k, L, rng=rng)
        f = estimate_pair(CAM, CAM, uv_i, uv_k, L, method="faithful")
        assert f.method == "faithful" and f.n_frames == 60  # no outlier rejection in the paper's recipe
        ml_err.append(np.linalg.norm(_err(T_true, ml.T_cam_i_cam_k)[:3]))
        f_err.append(np.linalg.norm(_err(T_true, f.T_cam_i_cam_k)[:3]))
    assert np.mean(f_err) > np.mean(ml_err)


def test_too_few_frames_is_a_pair_failure():
    rng = np.random.default_rng(1)
    _, uv_i, uv_k = _pair(False, 3, rng)
    with pytest.raises(PairFailure, match="need at least 4"):
        estimate_pair(CAM, CAM, uv_i, uv_k, L)
