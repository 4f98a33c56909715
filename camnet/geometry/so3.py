"""SO(3): rotation vectors, matrices, quaternions (w, x, y, z) and Jacobians.

Functions accept a single (3,) / (3, 3) / (4,) argument or a batch with leading dimensions.
Rotation vectors φ = axis × angle (rad). Quaternions are unit, scalar first.
"""

from __future__ import annotations

import numpy as np

_SMALL = 1e-8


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


def _kernels():
    """The compiled single-argument forms (camnet/geometry/lie_kernels.py), imported at the first call: numba's
    import costs about a second, which a process that never composes a rotation should not pay."""
    global _KERNELS
    if _KERNELS is None:
        from camnet.geometry import lie_kernels

        _KERNELS = lie_kernels
    return _KERNELS


_KERNELS = None


def exp(phi: np.ndarray) -> np.ndarray:
    """Rodrigues: rotation vector -> rotation matrix (the series below 1e-8 rad)."""
    phi = np.asarray(phi, dtype=float)
    if phi.shape == (3,):
        return _kernels().so3_exp(phi)
    theta = np.linalg.norm(phi, axis=-1)[..., None, None]
    K = hat(phi)
    KK = K @ K
    small = theta < _SMALL
    t = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(t) / t)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(t)) / t**2)
    return np.eye(3) + a * K + b * KK


def log(R: np.ndarray) -> np.ndarray:
    """Rotation matrix -> rotation vector with angle in [0, π]; stable near 0 and near π (atan2 for the angle, the
    axis from the symmetric part within 0.1 rad of π)."""
    R = np.asarray(R, dtype=float)
    log_one = _kernels().so3_log
    if R.shape == (3, 3):
        return log_one(R)
    single = R.ndim == 2
    Rb = R.reshape(-1, 3, 3)
    out = np.empty((Rb.shape[0], 3))
    for n, Rn in enumerate(Rb):
        out[n] = log_one(Rn)
    return out[0] if single else out.reshape(*R.shape[:-2], 3)


def left_jacobian(phi: np.ndarray) -> np.ndarray:
    """J_l(φ) with exp(φ + δ) ≈ exp(J_l(φ) δ) exp(φ). One vector."""
    return _kernels().so3_left_jacobian(np.asarray(phi, dtype=float))


def left_jacobian_inv(phi: np.ndarray) -> np.ndarray:
    """J_l(φ)⁻¹. One vector."""
    return _kernels().so3_left_jacobian_inv(np.asarray(phi, dtype=float))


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
