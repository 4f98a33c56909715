"""SE(3) fusion, covariance intersection, and why the paper's 3-component quaternion is not used by p2p."""

from __future__ import annotations

import numpy as np

from camnet.geometry import se3, so3
from camnet.node import fusion
from camnet.sim.baselines import paper_pose


def test_fuse_se3_is_the_information_weighted_mean_on_the_group():
    rng = np.random.default_rng(3)
    T_true = se3.make(so3.exp(np.array([0.2, -1.0, 2.5])), np.array([3.0, -2.0, 7.0]))
    covs = [np.diag(rng.uniform(0.5, 2.0, 6)) * 1e-4 for _ in range(4)]
    Cs = [se3.exp(rng.multivariate_normal(np.zeros(6), S)) @ T_true for S in covs]
    T, S = fusion.fuse_se3(Cs, [np.linalg.inv(c) for c in covs])
    W = [np.linalg.inv(c) for c in covs]
    xi = np.linalg.solve(sum(W), sum(w @ se3.log(C @ se3.inverse(T_true)) for w, C in zip(W, Cs, strict=True)))
    assert np.allclose(se3.log(T @ se3.inverse(T_true)), xi, atol=3e-4)  # first order: the linear WLS answer
    # and exactly stationary: the weighted sum of the (Jacobian-mapped) residuals vanishes at the answer
    g = sum(se3.left_jacobian_inv(-se3.log(C @ se3.inverse(T))).T @ w @ se3.log(C @ se3.inverse(T))
            for w, C in zip(W, Cs, strict=True))
    assert np.abs(g).max() < 1e-6 * np.abs(sum(W)).max()
    assert np.allclose(S, np.linalg.inv(sum(W)), rtol=1e-6)


def test_half_turn_rotations_fuse_on_se3_but_break_the_three_component_quaternion():
    # two cameras facing each other: relative rotation about 180°, two estimates 179° and 181°
    axis = np.array([0.0, 1.0, 0.0])
    Ta = se3.make(so3.exp(axis * np.radians(179.0)), np.array([0.0, 0.0, 10.0]))
    Tb = se3.make(so3.exp(axis * np.radians(-179.0)), np.array([0.0, 0.0, 10.0]))  # = 181°
    S = np.diag([1e-4] * 3 + [1e-4] * 3)
    T, _ = fusion.fuse_se3([Ta, Tb], [np.linalg.inv(S)] * 2)
    assert np.degrees(so3.angle_between(T[:3, :3], so3.exp(axis * np.pi))) < 1e-6
    # the paper's p = [q_x, q_y, q_z, t] with q_w ≥ 0 implied: q_xyz flips sign across 180°, the WRLS mean
    # lands near the identity rotation, 180° away from both estimates
    pa, pb = paper_pose.p_from_T(Ta), paper_pose.p_from_T(Tb)
    Sa = paper_pose.cov_tangent_to_p(Ta, S)
    Sb = paper_pose.cov_tangent_to_p(Tb, S)
    p, _ = paper_pose.wrls_update(pa, Sa, pb, Sb)
    err = np.degrees(so3.angle_between(paper_pose.T_from_p(p)[:3, :3], so3.exp(axis * np.pi)))
    assert err > 90.0


def test_covariance_intersection_is_consistent_for_fully_correlated_estimates():
    # the same estimate reached over two paths (correlation 1): CI must not shrink below it
    S = np.diag([4.0, 1.0, 1.0, 0.1, 0.1, 0.2])
    P = fusion.covariance_intersection([S, S])
    assert np.allclose(P, S)
    P2 = fusion.covariance_intersection([S, 2 * S])
    assert np.all(np.linalg.eigvalsh(P2 - 0.999 * S) > -1e-12)


def test_gate_drops_a_wrong_candidate_only_when_a_majority_agrees():
    T0 = se3.make(so3.exp(np.array([0.1, 0.2, 0.3])), np.array([1.0, 2.0, 3.0]))
    S = np.eye(6) * 1e-4
    good = [se3.exp(np.full(6, 0.001 * s)) @ T0 for s in (-1, 0, 1)]
    bad = se3.exp(np.array([1.0, 0, 0, 0, 0, 0])) @ T0
    assert fusion.gate_candidates([*good, bad], [S] * 4) == [0, 1, 2]
    assert fusion.gate_candidates([good[0], bad], [S] * 2) == [0, 1]  # two cannot outvote each other
