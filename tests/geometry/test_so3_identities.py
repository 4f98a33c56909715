"""SO(3) identities as properties: exp/log, hat/vee, quaternions, Jacobians.

Angles are drawn with extra weight near 0 and near π, where closed forms lose digits.
Tolerances are stated per test; they are ~1e3 × machine epsilon unless a finite difference is involved.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from camnet.geometry import so3

FAST = settings(max_examples=150, deadline=None)

_unit = (
    st.tuples(*(st.floats(-1.0, 1.0, allow_nan=False) for _ in range(3)))
    .map(np.array)
    .filter(lambda a: np.linalg.norm(a) > 0.1)
    .map(lambda a: a / np.linalg.norm(a))
)
# the hard places: 0, tiny, mid, just below π, π itself
_angle = st.one_of(
    st.floats(0.0, math.pi),
    st.floats(0.0, 1e-5),
    st.floats(1e-9, 1e-3),
    st.floats(math.pi - 1e-3, math.pi),
    st.floats(1e-12, 1e-6).map(lambda e: math.pi - e),
    st.sampled_from([0.0, 1e-300, 1e-12, math.pi - 1e-12, math.pi]),
)
rotvec = st.builds(lambda a, th: a * th, _unit, _angle)
rotvec_safe = st.builds(lambda a, th: a * th, _unit, st.floats(0.0, math.pi - 0.05))
vec3 = st.tuples(*(st.floats(-10.0, 10.0) for _ in range(3))).map(np.array)
_quat = (
    st.tuples(*(st.floats(-1.0, 1.0) for _ in range(4)))
    .map(np.array)
    .filter(lambda q: np.linalg.norm(q) > 0.1)
    .map(lambda q: q / np.linalg.norm(q))
)


def _is_rotation(R: np.ndarray, tol: float = 1e-12) -> bool:
    return np.abs(R.T @ R - np.eye(3)).max() < tol and abs(np.linalg.det(R) - 1.0) < tol


@FAST
@given(rotvec)
def test_exp_is_a_rotation(phi):
    assert _is_rotation(so3.exp(phi), 1e-13)


@FAST
@given(rotvec)
def test_log_inverts_exp_including_near_zero_and_pi(phi):
    theta = np.linalg.norm(phi)
    out = so3.log(so3.exp(phi))
    assert np.linalg.norm(out) <= math.pi + 1e-15
    err = np.linalg.norm(out - phi)
    if theta > math.pi - 1e-14:
        # at π the rotation vector is defined only up to sign
        err = min(err, np.linalg.norm(out + phi))
    # absolute error: the old arccos-based angle was off by ~3e-8 rad right at π
    assert err < 2e-14, (phi, out, err)


@FAST
@given(_quat)
def test_exp_inverts_log_on_random_rotations(q):
    R = so3.quat_to_matrix(q)
    phi = so3.log(R)
    assert np.linalg.norm(phi) <= math.pi + 1e-15
    assert np.abs(so3.exp(phi) - R).max() < 1e-14


def test_log_at_exactly_pi_about_each_axis():
    for axis in np.eye(3):
        R = so3.exp(math.pi * axis)
        out = so3.log(R)
        assert min(np.linalg.norm(out - math.pi * axis), np.linalg.norm(out + math.pi * axis)) < 1e-15
    R = np.diag([1.0, -1.0, -1.0])  # written by hand, not via exp
    assert np.allclose(np.abs(so3.log(R)), [math.pi, 0, 0], atol=1e-15)


def test_exp_log_batched_match_single():
    rng = np.random.default_rng(3)
    phis = rng.normal(size=(4, 5, 3))
    Rs = so3.exp(phis)
    assert Rs.shape == (4, 5, 3, 3)
    for i in range(4):
        for j in range(5):
            np.testing.assert_allclose(Rs[i, j], so3.exp(phis[i, j]), atol=1e-15)
    np.testing.assert_allclose(so3.exp(so3.log(Rs)), Rs, atol=1e-14)


@FAST
@given(vec3, vec3)
def test_hat_is_the_cross_product_and_vee_inverts_it(a, b):
    np.testing.assert_allclose(so3.hat(a) @ b, np.cross(a, b), atol=1e-12)
    np.testing.assert_array_equal(so3.hat(a), -so3.hat(a).T)
    np.testing.assert_allclose(so3.vee(so3.hat(a)), a, atol=0)


@FAST
@given(_quat)
def test_quaternion_matrix_round_trip_and_sign(q):
    R = so3.quat_to_matrix(q)
    assert _is_rotation(R, 1e-14)
    np.testing.assert_allclose(so3.quat_to_matrix(-q), R, atol=1e-15)
    back = so3.matrix_to_quat(R)
    assert back[0] >= 0.0
    assert abs(np.linalg.norm(back) - 1.0) < 1e-15
    # q and -q are the same rotation; the canonical one has w >= 0
    assert min(np.abs(back - q).max(), np.abs(back + q).max()) < 1e-13
    np.testing.assert_allclose(so3.matrix_to_quat(so3.quat_to_matrix(-q)), back, atol=1e-13)


@FAST
@given(rotvec)
def test_rotation_vector_quaternion_matrix_agree(phi):
    q = so3.rotvec_to_quat(phi)
    assert q[0] >= 0.0 and abs(np.linalg.norm(q) - 1.0) < 1e-15
    np.testing.assert_allclose(so3.quat_to_matrix(q), so3.exp(phi), atol=1e-14)
    np.testing.assert_allclose(so3.quat_to_matrix(so3.matrix_to_quat(so3.exp(phi))), so3.exp(phi), atol=1e-14)
    out = so3.quat_to_rotvec(q)
    err = np.linalg.norm(out - phi)
    if np.linalg.norm(phi) > math.pi - 1e-14:
        err = min(err, np.linalg.norm(out + phi))
    assert err < 2e-14


@FAST
@given(_quat, _quat)
def test_quaternion_product_is_matrix_product(q1, q2):
    np.testing.assert_allclose(so3.quat_to_matrix(so3.quat_multiply(q1, q2)),
                               so3.quat_to_matrix(q1) @ so3.quat_to_matrix(q2), atol=1e-14)


def _fd_left(phi: np.ndarray, h: float = 1e-6) -> np.ndarray:
    R0t = so3.exp(phi).T
    J = np.empty((3, 3))
    for k in range(3):
        d = np.zeros(3)
        d[k] = h
        J[:, k] = (so3.log(so3.exp(phi + d) @ R0t) - so3.log(so3.exp(phi - d) @ R0t)) / (2 * h)
    return J


def _fd_right(phi: np.ndarray, h: float = 1e-6) -> np.ndarray:
    R0t = so3.exp(phi).T
    J = np.empty((3, 3))
    for k in range(3):
        d = np.zeros(3)
        d[k] = h
        J[:, k] = (so3.log(R0t @ so3.exp(phi + d)) - so3.log(R0t @ so3.exp(phi - d))) / (2 * h)
    return J


rotvec_jac = st.builds(lambda a, th: a * th, _unit,
                       st.one_of(st.floats(0.0, math.pi - 0.05), st.floats(0.0, 1e-4),
                                 st.sampled_from([0.0, 1e-7, 1e-6, 1.0001e-6, 1e-5])))


@FAST
@given(rotvec_jac)
def test_left_jacobian_matches_finite_differences(phi):
    # exp(φ + δ) ≈ exp(J_l δ) exp(φ); central differences with h = 1e-6 are good to ~1e-9
    np.testing.assert_allclose(_fd_left(phi), so3.left_jacobian(phi), atol=2e-9)


@FAST
@given(rotvec_jac)
def test_right_jacobian_matches_finite_differences(phi):
    # exp(φ + δ) ≈ exp(φ) exp(J_r δ)
    np.testing.assert_allclose(_fd_right(phi), so3.right_jacobian(phi), atol=2e-9)


def test_jacobian_first_order_error_is_second_order():
    # the linearisation error shrinks with |δ|² (a wrong J would leave a first-order residual)
    rng = np.random.default_rng(0)
    phi = np.array([0.4, -1.1, 2.0])
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    errs = []
    for s in (1e-2, 1e-3):
        lhs = so3.exp(phi + s * d)
        rhs = so3.exp(so3.left_jacobian(phi) @ (s * d)) @ so3.exp(phi)
        errs.append(np.linalg.norm(so3.log(lhs @ rhs.T)))
    assert errs[1] < errs[0] / 50


@FAST
@given(st.builds(lambda a, th: a * th, _unit, _angle))
def test_jacobian_inverses(phi):
    # J_l is invertible for |φ| < 2π; across [0, π] its inverse is well conditioned
    np.testing.assert_allclose(so3.left_jacobian_inv(phi) @ so3.left_jacobian(phi), np.eye(3), atol=1e-12)
    np.testing.assert_allclose(so3.right_jacobian_inv(phi) @ so3.right_jacobian(phi), np.eye(3), atol=1e-12)
    np.testing.assert_allclose(so3.right_jacobian(phi), so3.left_jacobian(phi).T, atol=1e-14)


@FAST
@given(rotvec_safe, rotvec_safe)
def test_angle_between_is_the_relative_rotation_angle(a, b):
    Ra, Rb = so3.exp(a), so3.exp(b)
    expected = np.linalg.norm(so3.log(Ra.T @ Rb))
    assert abs(so3.angle_between(Ra, Rb) - expected) < 1e-7  # arccos: ~1e-8 near 0 is its limit


def test_project_to_so3_gives_nearest_rotation():
    rng = np.random.default_rng(1)
    R = so3.exp(np.array([0.3, 0.2, -0.5]))
    noisy = R + 1e-3 * rng.normal(size=(3, 3))
    P = so3.project_to_so3(noisy)
    assert _is_rotation(P, 1e-13)
    assert np.abs(P - R).max() < 3e-3
    # a reflection is turned into the nearest proper rotation, not returned as is
    assert _is_rotation(so3.project_to_so3(np.diag([1.0, 1.0, -1.0])), 1e-13)
