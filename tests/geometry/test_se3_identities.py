"""SE(3) identities (ξ = [ρ, φ], left perturbations) and first-order covariance propagation.

Covariance formulas are checked against seeded Monte Carlo: N samples give a relative sampling error of
about sqrt(2/N) per entry; the tolerance adds the second-order (σ²) bias of the linearisation.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from camnet.geometry import se3, so3

FAST = settings(max_examples=100, deadline=None)

_unit = (
    st.tuples(*(st.floats(-1.0, 1.0) for _ in range(3)))
    .map(np.array)
    .filter(lambda a: np.linalg.norm(a) > 0.1)
    .map(lambda a: a / np.linalg.norm(a))
)
_angle = st.one_of(st.floats(0.0, math.pi - 1e-6), st.floats(0.0, 1e-4),
                   st.sampled_from([0.0, 1e-8, 1e-6, 1e-5, 1.9e-2, 2.1e-2, math.pi - 1e-3]))
_rho = st.tuples(*(st.floats(-10.0, 10.0) for _ in range(3))).map(np.array)
twist = st.builds(lambda r, a, th: np.concatenate([r, a * th]), _rho, _unit, _angle)
pose = twist.map(se3.exp)


def _close_T(A, B, tol):
    assert np.abs(A[:3, :3] - B[:3, :3]).max() < tol
    assert np.abs(A[:3, 3] - B[:3, 3]).max() < tol * (1.0 + np.abs(B[:3, 3]).max())
    np.testing.assert_array_equal(A[3], [0, 0, 0, 1])


@FAST
@given(twist)
def test_log_inverts_exp(xi):
    out = se3.log(se3.exp(xi))
    np.testing.assert_allclose(out, xi, atol=1e-12 * (1.0 + np.abs(xi).max()))


@FAST
@given(twist)
def test_exp_matches_the_matrix_exponential_series(xi):
    # independent reference: exp of the 4x4 twist matrix by scaling and squaring of its Taylor series
    M = se3.hat(xi) / 64.0
    E, term = np.eye(4), np.eye(4)
    for k in range(1, 25):
        term = term @ M / k
        E = E + term
    for _ in range(6):
        E = E @ E
    _close_T(se3.exp(xi), E, 1e-11)


@FAST
@given(pose)
def test_inverse(T):
    _close_T(se3.compose(T, se3.inverse(T)), np.eye(4), 1e-12)
    _close_T(se3.inverse(se3.inverse(T)), T, 1e-13)
    _close_T(se3.inverse(T), np.linalg.inv(T), 1e-12)


@FAST
@given(pose, pose, pose)
def test_compose_is_associative_and_matches_transform_points(A, B, C):
    _close_T(se3.compose(A, se3.compose(B, C)), se3.compose(se3.compose(A, B), C), 1e-12)
    _close_T(se3.compose(A, B, C), A @ B @ C, 1e-12)
    p = np.array([[0.3, -2.0, 5.0], [1.0, 1.0, 1.0]])
    np.testing.assert_allclose(se3.transform_points(se3.compose(A, B), p),
                               se3.transform_points(A, se3.transform_points(B, p)), atol=1e-10)


@FAST
@given(pose, twist)
def test_adjoint_identity(T, xi):
    # T exp(ξ^) T⁻¹ = exp((Ad(T) ξ)^)
    _close_T(T @ se3.exp(xi) @ se3.inverse(T), se3.exp(se3.adjoint(T) @ xi), 1e-10)


@FAST
@given(pose, pose)
def test_adjoint_is_a_homomorphism(A, B):
    np.testing.assert_allclose(se3.adjoint(A @ B), se3.adjoint(A) @ se3.adjoint(B), atol=1e-10)
    np.testing.assert_allclose(se3.adjoint(se3.inverse(A)), np.linalg.inv(se3.adjoint(A)), atol=1e-9)


def _fd_left_jacobian(xi: np.ndarray, h: float = 1e-5) -> np.ndarray:
    Tinv = se3.inverse(se3.exp(xi))
    J = np.empty((6, 6))
    for k in range(6):
        d = np.zeros(6)
        d[k] = h
        J[:, k] = (se3.log(se3.exp(xi + d) @ Tinv) - se3.log(se3.exp(xi - d) @ Tinv)) / (2 * h)
    return J


twist_jac = st.builds(lambda r, a, th: np.concatenate([r, a * th]), _rho, _unit,
                      st.one_of(st.floats(0.0, math.pi - 0.1), st.floats(0.0, 1e-4),
                                st.sampled_from([0.0, 1e-7, 1e-6, 2e-5, 1e-3, 1.99e-2, 2.01e-2])))


@FAST
@given(twist_jac)
def test_left_jacobian_matches_finite_differences(xi):
    # exp((ξ + δ)^) ≈ exp((𝒥_l δ)^) exp(ξ^). Before the small-angle fixes the Q block was off by 1e-5 at
    # |φ| = 2e-5 (cancellation in 1 - cos θ): this tolerance is 1e4 times tighter.
    scale = 1.0 + np.abs(xi[:3]).max()
    np.testing.assert_allclose(_fd_left_jacobian(xi), se3.left_jacobian(xi), atol=2e-9 * scale)


@FAST
@given(twist_jac)
def test_left_jacobian_inverse(xi):
    scale = 1.0 + np.abs(xi[:3]).max()
    np.testing.assert_allclose(se3.left_jacobian_inv(xi) @ se3.left_jacobian(xi), np.eye(6),
                               atol=1e-11 * scale)


def test_left_jacobian_is_continuous_across_the_series_switch():
    # the Q block switches from a Taylor series to the closed form at |φ| = 2e-2
    rho = np.array([3.0, -1.0, 2.0])
    axis = np.array([0.6, 0.0, 0.8])
    below = se3.left_jacobian(np.concatenate([rho, axis * (2e-2 - 1e-12)]))
    above = se3.left_jacobian(np.concatenate([rho, axis * (2e-2 + 1e-12)]))
    assert np.abs(below - above).max() < 1e-11


# --------------------------------------------------------------------------------------------------
# Covariance propagation against Monte Carlo
# --------------------------------------------------------------------------------------------------
def _random_cov(rng, sig_t, sig_r):
    A = rng.normal(size=(6, 6))
    C = A @ A.T / 6 + 0.2 * np.eye(6)
    d = np.concatenate([np.full(3, sig_t), np.full(3, sig_r)])
    corr = C / np.sqrt(np.outer(np.diag(C), np.diag(C)))
    return corr * np.outer(d, d)


def _normalised_diff(S_mc, S):
    d = np.sqrt(np.diag(S))
    return np.abs(S_mc - S) / np.outer(d, d)


def _mc_cov(samples):
    return np.cov(np.asarray(samples).T)


_N_MC = 4000  # sampling error per normalised entry ≈ sqrt(2/N) ≈ 0.022


def test_compound_cov_against_monte_carlo():
    rng = np.random.default_rng(11)
    # a large lever arm (|t1| ≈ 5 m) and rotation, so a formula without Ad(T̄1) would be far off
    T1 = se3.exp(np.array([3.0, -4.0, 1.0, 0.5, -0.8, 1.2]))
    T2 = se3.exp(np.array([0.5, 0.2, -1.0, -0.3, 0.2, 0.4]))
    S1 = _random_cov(rng, 0.02, 0.01)
    S2 = _random_cov(rng, 0.03, 0.01)
    L1, L2 = np.linalg.cholesky(S1), np.linalg.cholesky(S2)
    T12_inv = se3.inverse(T1 @ T2)
    samples = []
    for _ in range(_N_MC):
        A = se3.exp(L1 @ rng.normal(size=6)) @ T1
        B = se3.exp(L2 @ rng.normal(size=6)) @ T2
        samples.append(se3.log(A @ B @ T12_inv))
    S = se3.compound_cov(T1, S1, S2)
    assert _normalised_diff(_mc_cov(samples), S).max() < 0.1
    # the check discriminates: ignoring the adjoint is far outside the tolerance
    assert _normalised_diff(_mc_cov(samples), S1 + S2).max() > 0.5


def test_inverse_cov_against_monte_carlo():
    rng = np.random.default_rng(12)
    T = se3.exp(np.array([2.0, 1.0, -3.0, 0.9, 0.1, -0.6]))
    S = _random_cov(rng, 0.02, 0.01)
    L = np.linalg.cholesky(S)
    samples = []
    for _ in range(_N_MC):
        Ti = se3.inverse(se3.exp(L @ rng.normal(size=6)) @ T)
        samples.append(se3.log(Ti @ T))  # Ti = exp(ξ') T̄⁻¹
    Si = se3.inverse_cov(T, S)
    assert _normalised_diff(_mc_cov(samples), Si).max() < 0.1
    assert _normalised_diff(_mc_cov(samples), S).max() > 0.5


def test_cov_left_to_center_rot_against_monte_carlo():
    rng = np.random.default_rng(13)
    T = se3.exp(np.array([4.0, -2.0, 6.0, -0.4, 1.1, 0.3]))
    S_left = _random_cov(rng, 0.02, 0.005)
    L = np.linalg.cholesky(S_left)
    samples = []
    for _ in range(_N_MC):
        Ts = se3.exp(L @ rng.normal(size=6)) @ T
        d_centre = Ts[:3, 3] - T[:3, 3]
        d_rot = so3.log(Ts[:3, :3] @ T[:3, :3].T)  # R = exp(δθ^) R̄
        samples.append(np.concatenate([d_centre, d_rot]))
    S_cr = se3.cov_left_to_center_rot(T, S_left)
    assert _normalised_diff(_mc_cov(samples), S_cr).max() < 0.1
    assert _normalised_diff(_mc_cov(samples), S_left).max() > 0.5
    # and the converse conversion undoes it exactly
    np.testing.assert_allclose(se3.cov_center_rot_to_left(T, S_cr), S_left, atol=1e-15)


def test_distance():
    A = se3.exp(np.array([1.0, 2.0, 3.0, 0.1, 0.2, 0.3]))
    B = se3.exp(np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.5])) @ A
    dt, dr = se3.distance(A, B)
    assert abs(dr - 0.5) < 1e-12
    assert abs(dt - np.linalg.norm(A[:3, 3] - B[:3, 3])) < 1e-15
