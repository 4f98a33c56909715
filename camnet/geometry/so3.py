"""SO(3): rotation vectors, matrices, quaternions (w, x, y, z) and Jacobians.

Functions accept a single (3,) / (3, 3) / (4,) argument or a batch with leading dimensions.
Rotation vectors φ = axis × angle (rad). Quaternions are unit, scalar first.
"""

from __future__ import annotations

import math

import numpy as np

_SMALL = 1e-8
_I3 = np.eye(3)  # read only: every use adds to it into a new array


def hat(phi: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix: hat(a) @ b == cross(a, b). Batched over leading axes."""
    phi = np.asarray(phi, dtype=float)
    if phi.shape == (3,):  # the common single vector: one array construction instead of six scatters
        x, y, z = phi.tolist()
        return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    out = np.zeros((*phi.shape[:-1], 3, 3))
    x, y, z = phi[..., 0], phi[..., 1], phi[..., 2]
    out[..., 0, 1], out[..., 0, 2] = -z, y
    out[..., 1, 0], out[..., 1, 2] = z, -x
    out[..., 2, 0], out[..., 2, 1] = -y, x
    return out


def vee(M: np.ndarray) -> np.ndarray:
    """Inverse of hat (uses the antisymmetric part)."""
    M = np.asarray(M, dtype=float)
    return 0.5 * np.stack(
        [M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0], M[..., 1, 0] - M[..., 0, 1]], axis=-1
    )


def exp(phi: np.ndarray) -> np.ndarray:
    """Rodrigues: rotation vector -> rotation matrix."""
    phi = np.asarray(phi, dtype=float)
    if phi.shape == (3,):
        return _exp_one(phi)
    theta = np.linalg.norm(phi, axis=-1)[..., None, None]
    K = hat(phi)
    KK = K @ K
    small = theta < _SMALL
    t = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(t) / t)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(t)) / t**2)
    return np.eye(3) + a * K + b * KK


def _exp_one(phi: np.ndarray) -> np.ndarray:
    """exp of one rotation vector: the batched arithmetic on Python floats (the norm's sum in its order, squares
    as products, as numpy's power by 2 computes them)."""
    x, y, z = phi.tolist()
    theta = math.sqrt(x * x + y * y + z * z)
    K = hat(phi)
    if theta < _SMALL:
        a, b = 1.0 - theta * theta / 6.0, 0.5 - theta * theta / 24.0
    else:
        a, b = math.sin(theta) / theta, (1.0 - math.cos(theta)) / (theta * theta)
    return _I3 + a * K + b * (K @ K)


def log(R: np.ndarray) -> np.ndarray:
    """Rotation matrix -> rotation vector with angle in [0, π]; stable near 0 and near π."""
    R = np.asarray(R, dtype=float)
    if R.shape == (3, 3):
        return _log_one(R)
    single = R.ndim == 2
    Rb = R.reshape(-1, 3, 3)
    out = np.empty((Rb.shape[0], 3))
    for n, Rn in enumerate(Rb):
        out[n] = _log_one(Rn)
    return out[0] if single else out.reshape(*R.shape[:-2], 3)


def _log_one(R: np.ndarray) -> np.ndarray:
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()  # element access on Python floats
    cos_theta = min(max((r00 + r11 + r22 - 1.0) * 0.5, -1.0), 1.0)
    w = np.array([r21 - r12, r02 - r20, r10 - r01])
    sin_theta = 0.5 * math.sqrt(w.dot(w))
    # atan2, not arccos: arccos(cos θ) loses half the digits near 0 and near π (error ~1e-8 rad at π)
    theta = float(np.arctan2(sin_theta, cos_theta))
    if theta < 1e-6:
        return 0.5 * w * (1.0 + theta**2 / 6.0)
    # w = 2 sin θ a carries absolute error ~1e-16, i.e. relative ~1e-16 / sin θ: switch to the symmetric part
    # well before π (at 1e-3 from π the error was 3e-13 rad)
    if np.pi - theta > 0.1:
        return theta / (2.0 * sin_theta) * w
    # Near π: sin θ ~ 0, take the axis from the symmetric part R + Rᵀ = 2 cos θ I + 2 (1 - cos θ) a aᵀ.
    B = (R + R.T) * 0.5 - cos_theta * np.eye(3)
    i = int(np.argmax(np.diag(B)))
    axis = B[:, i] / np.sqrt(max(B[i, i], 1e-300))
    axis /= np.linalg.norm(axis)
    # sign from the antisymmetric part (sin θ a); at exactly π either sign is the same rotation
    if np.dot(axis, w) < 0:
        axis = -axis
    return theta * axis


def left_jacobian(phi: np.ndarray) -> np.ndarray:
    """J_l(φ) with exp(φ + δ) ≈ exp(J_l(φ) δ) exp(φ)."""
    phi = np.asarray(phi, dtype=float)
    theta = math.sqrt(phi.dot(phi))  # np.linalg.norm of a vector
    K = hat(phi)
    if theta < 1e-6:
        return _I3 + 0.5 * K + K @ K / 6.0
    # 1 - cos θ = 2 sin²(θ/2) without the cancellation that costs ~1e-16/θ² relative error for small θ
    return (
        _I3
        + 2.0 * math.sin(0.5 * theta) ** 2 / theta**2 * K
        + (theta - math.sin(theta)) / theta**3 * (K @ K)
    )


def left_jacobian_inv(phi: np.ndarray) -> np.ndarray:
    phi = np.asarray(phi, dtype=float)
    theta = math.sqrt(phi.dot(phi))  # np.linalg.norm of a vector
    K = hat(phi)
    if theta < 1e-6:
        return _I3 - 0.5 * K + K @ K / 12.0
    half = 0.5 * theta
    coef = (1.0 - half * math.cos(half) / math.sin(half)) / theta**2
    return _I3 - 0.5 * K + coef * (K @ K)


def right_jacobian(phi: np.ndarray) -> np.ndarray:
    """J_r(φ) = J_l(-φ): exp(φ + δ) ≈ exp(φ) exp(J_r(φ) δ)."""
    return left_jacobian(-np.asarray(phi, dtype=float))


def right_jacobian_inv(phi: np.ndarray) -> np.ndarray:
    return left_jacobian_inv(-np.asarray(phi, dtype=float))


def project_to_so3(M: np.ndarray) -> np.ndarray:
    """Nearest rotation (Frobenius) to a 3×3 matrix."""
    U, _, Vt = np.linalg.svd(np.asarray(M, dtype=float))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def quat_to_matrix(q_wxyz: np.ndarray) -> np.ndarray:
    q = np.asarray(q_wxyz, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty((*q.shape[:-1], 3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Rotation matrix -> unit quaternion (w, x, y, z) with w ≥ 0 (Shepperd's method, stable everywhere)."""
    R = np.asarray(R, dtype=float)
    single = R.ndim == 2
    Rb = R.reshape(-1, 3, 3)
    out = np.empty((Rb.shape[0], 4))
    for n, m in enumerate(Rb):
        tr = np.trace(m)
        diag = np.array([tr, m[0, 0], m[1, 1], m[2, 2]])
        k = int(np.argmax(diag))
        if k == 0:
            s = 2.0 * np.sqrt(1.0 + tr)
            q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
        elif k == 1:
            s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
            q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
        elif k == 2:
            s = 2.0 * np.sqrt(1.0 - m[0, 0] + m[1, 1] - m[2, 2])
            q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
        else:
            s = 2.0 * np.sqrt(1.0 - m[0, 0] - m[1, 1] + m[2, 2])
            q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
        q = np.asarray(q)
        q /= np.linalg.norm(q)
        out[n] = -q if q[0] < 0 else q
    return out[0] if single else out.reshape(*R.shape[:-2], 4)


def quat_to_rotvec(q_wxyz: np.ndarray) -> np.ndarray:
    return log(quat_to_matrix(q_wxyz))


def rotvec_to_quat(phi: np.ndarray) -> np.ndarray:
    phi = np.asarray(phi, dtype=float)
    theta = np.linalg.norm(phi, axis=-1, keepdims=True)
    half = 0.5 * theta
    small = theta < _SMALL
    s = np.where(small, 0.5 - theta**2 / 48.0, np.sin(half) / np.where(small, 1.0, theta))
    q = np.concatenate([np.cos(half), s * phi], axis=-1)
    return np.where(q[..., :1] < 0, -q, q)


def quat_multiply(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Hamilton product q1 ⊗ q2 (so R(q1 ⊗ q2) = R(q1) R(q2))."""
    w1, x1, y1, z1 = np.moveaxis(np.asarray(q1, dtype=float), -1, 0)
    w2, x2, y2, z2 = np.moveaxis(np.asarray(q2, dtype=float), -1, 0)
    return np.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        axis=-1,
    )


def angle_between(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    """Geodesic angle (rad) between rotations, batched."""
    R_rel = np.swapaxes(np.asarray(R_a), -1, -2) @ np.asarray(R_b)
    c = (np.trace(R_rel, axis1=-2, axis2=-1) - 1.0) * 0.5
    return np.arccos(np.clip(c, -1.0, 1.0))
