"""SO(3) and SE(3) of one rotation or pose, compiled by numba (`so3` and `se3` call these for a single argument).

A camera network's nodes fuse, compare and step poses one at a time, tens of thousands of times a minute per
simulated node; NumPy spends ~10 µs on each 3×3 or 4×4 operation in call overhead and temporaries, a compiled
function about 1 µs. The formulas, branches and thresholds are those documented in `so3` and `se3` (small-angle
series, the symmetric part near π). Matrix products are written out: BLAS calls cost more than the arithmetic at
these sizes.

Compiled on first use and cached next to this file (`cache=True`); `compile_kernels()` does it once at setup.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from numba import njit

SMALL_EXP = 1e-8  # so3.exp: below this angle, the series
SMALL_JAC = 1e-6  # so3 Jacobians and the log's small-angle case
SMALL_Q = 2e-2  # se3's Q block: below this angle, the series (the closed forms cancel catastrophically)


@njit(cache=True)
def _mm3(A, B):
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]
    return out


@njit(cache=True)
def _mv3(A, v):
    out = np.empty(3)
    for i in range(3):
        out[i] = A[i, 0] * v[0] + A[i, 1] * v[1] + A[i, 2] * v[2]
    return out


@njit(cache=True)
def hat3(x, y, z):
    K = np.zeros((3, 3))
    K[0, 1], K[0, 2] = -z, y
    K[1, 0], K[1, 2] = z, -x
    K[2, 0], K[2, 1] = -y, x
    return K


@njit(cache=True)
def _angle_hat(phi):
    """|φ| and hat(φ) of a rotation vector."""
    x, y, z = phi[0], phi[1], phi[2]
    return math.sqrt(x * x + y * y + z * z), hat3(x, y, z)


@njit(cache=True)
def _i_plus(a, K, b, KK):
    """I + a K + b KK."""
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = a * K[i, j] + b * KK[i, j]
        out[i, i] += 1.0
    return out


@njit(cache=True)
def so3_exp(phi):
    theta, K = _angle_hat(phi)
    if theta < SMALL_EXP:
        a, b = 1.0 - theta * theta / 6.0, 0.5 - theta * theta / 24.0
    else:
        a, b = math.sin(theta) / theta, (1.0 - math.cos(theta)) / (theta * theta)
    return _i_plus(a, K, b, _mm3(K, K))


@njit(cache=True)
def so3_log(R):
    """Angle in [0, π]; atan2 rather than arccos (arccos loses half the digits near 0 and π), and the axis from the
    symmetric part within 0.1 rad of π, where the antisymmetric part's relative error grows as 1/sin θ."""
    cos_theta = min(max((R[0, 0] + R[1, 1] + R[2, 2] - 1.0) * 0.5, -1.0), 1.0)
    w0, w1, w2 = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
    sin_theta = 0.5 * math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    theta = math.atan2(sin_theta, cos_theta)
    out = np.empty(3)
    if theta < SMALL_JAC:
        s = 0.5 * (1.0 + theta * theta / 6.0)
        out[0], out[1], out[2] = s * w0, s * w1, s * w2
        return out
    if math.pi - theta > 0.1:
        s = theta / (2.0 * sin_theta)
        out[0], out[1], out[2] = s * w0, s * w1, s * w2
        return out
    # R + Rᵀ = 2 cos θ I + 2 (1 - cos θ) a aᵀ: the axis from the largest diagonal entry's column
    B = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            B[i, j] = (R[i, j] + R[j, i]) * 0.5
        B[i, i] -= cos_theta
    i = 0
    if B[1, 1] > B[i, i]:
        i = 1
    if B[2, 2] > B[i, i]:
        i = 2
    d = math.sqrt(max(B[i, i], 1e-300))
    a0, a1, a2 = B[0, i] / d, B[1, i] / d, B[2, i] / d
    n = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    a0, a1, a2 = a0 / n, a1 / n, a2 / n
    if a0 * w0 + a1 * w1 + a2 * w2 < 0.0:  # the sign from sin θ a; at exactly π either is the same rotation
        a0, a1, a2 = -a0, -a1, -a2
    out[0], out[1], out[2] = theta * a0, theta * a1, theta * a2
    return out


@njit(cache=True)
def so3_left_jacobian(phi):
    theta, K = _angle_hat(phi)
    if theta < SMALL_JAC:
        return _i_plus(0.5, K, 1.0 / 6.0, _mm3(K, K))
    s = math.sin(0.5 * theta)  # 1 - cos θ = 2 sin²(θ/2), without the cancellation at small θ
    return _i_plus(2.0 * s * s / (theta * theta), K, (theta - math.sin(theta)) / (theta * theta * theta), _mm3(K, K))


@njit(cache=True)
def so3_left_jacobian_inv(phi):
    theta, K = _angle_hat(phi)
    if theta < SMALL_JAC:
        return _i_plus(-0.5, K, 1.0 / 12.0, _mm3(K, K))
    half = 0.5 * theta
    coef = (1.0 - half * math.cos(half) / math.sin(half)) / (theta * theta)
    return _i_plus(-0.5, K, coef, _mm3(K, K))


@njit(cache=True)
def se3_make(R, t):
    T = np.zeros((4, 4))
    for i in range(3):
        for j in range(3):
            T[i, j] = R[i, j]
        T[i, 3] = t[i]
    T[3, 3] = 1.0
    return T


@njit(cache=True)
def se3_inverse(T):
    out = np.zeros((4, 4))
    for i in range(3):
        for j in range(3):
            out[i, j] = T[j, i]
        out[i, 3] = -(T[0, i] * T[0, 3] + T[1, i] * T[1, 3] + T[2, i] * T[2, 3])
    out[3, 3] = 1.0
    return out


@njit(cache=True)
def se3_mul(A, B):
    out = np.zeros((4, 4))
    for i in range(3):
        for j in range(4):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]
        out[i, 3] += A[i, 3]
    out[3, 3] = 1.0
    return out


@njit(cache=True)
def se3_exp(xi):
    phi = xi[3:6]
    return se3_make(so3_exp(phi), _mv3(so3_left_jacobian(phi), xi[0:3]))


@njit(cache=True)
def se3_log(T):
    phi = so3_log(T[0:3, 0:3])
    rho = _mv3(so3_left_jacobian_inv(phi), T[0:3, 3])
    out = np.empty(6)
    out[0:3] = rho
    out[3:6] = phi
    return out


@njit(cache=True)
def _upper6(D, C, c):
    """[[D, c C], [0, D]] from 3×3 blocks: the shape of SE(3)'s adjoint and left Jacobians."""
    out = np.zeros((6, 6))
    for i in range(3):
        for j in range(3):
            out[i, j] = D[i, j]
            out[i + 3, j + 3] = D[i, j]
            out[i, j + 3] = c * C[i, j]
    return out


@njit(cache=True)
def se3_adjoint(T):
    R = T[0:3, 0:3]
    return _upper6(R, _mm3(hat3(T[0, 3], T[1, 3], T[2, 3]), R), 1.0)


@njit(cache=True)
def se3_Q(xi):
    """The off-diagonal block of the SE(3) left Jacobian (Barfoot & Furgale)."""
    px = hat3(xi[3], xi[4], xi[5])
    rx = hat3(xi[0], xi[1], xi[2])
    th = math.sqrt(xi[3] * xi[3] + xi[4] * xi[4] + xi[5] * xi[5])
    if th < SMALL_Q:
        th2 = th * th
        a = 1.0 / 6.0 - th2 / 120.0 + th2 * th2 / 5040.0
        b = 1.0 / 24.0 - th2 / 720.0 + th2 * th2 / 40320.0
        d = 1.0 / 120.0 - th2 / 2520.0 + th2 * th2 / 120960.0
    else:
        th2 = th * th
        s, c = math.sin(th), math.cos(th)
        a = (th - s) / (th2 * th)
        b = (th2 + 2.0 * c - 2.0) / (2.0 * th2 * th2)
        d = (2.0 * th - 3.0 * s + th * c) / (2.0 * th2 * th2 * th)
    pr, rp, pp = _mm3(px, rx), _mm3(rx, px), _mm3(px, px)
    prp, ppr = _mm3(pr, px), _mm3(pp, rx)
    rpp = _mm3(rp, px)
    prp_p, ppr_p = _mm3(prp, px), _mm3(ppr, px)
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = (0.5 * rx[i, j] + a * (pr[i, j] + rp[i, j] + prp[i, j])
                         + b * (ppr[i, j] + rpp[i, j] - 3.0 * prp[i, j]) + d * (prp_p[i, j] + ppr_p[i, j]))
    return out


@njit(cache=True)
def se3_left_jacobian(xi):
    return _upper6(so3_left_jacobian(xi[3:6]), se3_Q(xi), 1.0)


@njit(cache=True)
def se3_left_jacobian_inv(xi):
    Ji = so3_left_jacobian_inv(xi[3:6])
    return _upper6(Ji, _mm3(_mm3(Ji, se3_Q(xi)), Ji), -1.0)


@njit(cache=True)
def fuse_se3(candidates, infos, T_start, iterations, tol, eps_info):
    """argmin_T Σ_k ‖log(C_k T⁻¹)‖²_{W_k} by Gauss-Newton with left perturbations (camnet.node.fusion.fuse_se3)."""
    T = T_start.copy()
    n = candidates.shape[0]
    for _ in range(iterations):
        g = np.zeros(6)
        H = np.zeros((6, 6))
        T_inv = se3_inverse(T)
        for m in range(n):
            e = se3_log(se3_mul(candidates[m], T_inv))
            # log(exp(e) exp(−δ)) ≈ e − J_r(e)⁻¹ δ for the update T ← exp(δ) T; J_r(e) = J_l(−e)
            Jinv = se3_left_jacobian_inv(-e)
            W = infos[m]
            JtW = Jinv.T @ W
            H += JtW @ Jinv
            g += JtW @ e
        for i in range(6):
            H[i, i] += eps_info
        delta = np.linalg.solve(H, g)
        T = se3_mul(se3_exp(delta), T)
        if math.sqrt(delta[0] ** 2 + delta[1] ** 2 + delta[2] ** 2 + delta[3] ** 2 + delta[4] ** 2
                     + delta[5] ** 2) < tol:
            break
    return T


@njit(cache=True)
def safe_inv(S):
    """Inverse of a symmetric (covariance) matrix that may be numerically rank-deficient: the symmetric part's
    eigenvalues floored at 1e-12 of the largest (camnet.node.fusion.safe_inv)."""
    n = S.shape[0]
    A = 0.5 * (S + S.T)
    w, V = np.linalg.eigh(A)
    floor = max(w.max(), 1e-30) * 1e-12
    out = np.zeros((n, n))
    for k in range(n):
        inv_w = 1.0 / max(w[k], floor)
        for i in range(n):
            vi = V[i, k] * inv_w
            for j in range(n):
                out[i, j] += vi * V[j, k]
    return 0.5 * (out + out.T)


@njit(cache=True)
def mahalanobis2(T_a, T_b, cov):
    """Squared Mahalanobis distance of log(T_a T_b⁻¹) under cov (left perturbation)."""
    e = se3_log(se3_mul(T_a, se3_inverse(T_b)))
    W = safe_inv(cov)
    return e @ W @ e


def _read_only(a: np.ndarray) -> np.ndarray:
    v = a.view()
    v.flags.writeable = False
    return v


def _variants(*args: np.ndarray):
    """Every combination of the arguments as given and read-only: a decoded message's arrays are read-only
    (wire's shared decode), which numba compiles as another type."""
    for mask in itertools.product((False, True), repeat=len(args)):
        yield tuple(_read_only(a) if ro else a for a, ro in zip(args, mask, strict=True))


def compile_kernels() -> None:
    """Compile every kernel (or load it from numba's cache) for the argument layouts the callers pass: contiguous
    arrays and the strided blocks of a 4×4 pose, writable and read-only."""
    rng = np.random.default_rng(0)
    xi = rng.normal(size=6) * 0.3
    T = se3_exp(xi)
    for phi in (xi[3:], T[:3, 3], np.zeros(3)):
        for (v,) in _variants(phi):
            so3_exp(v)
            so3_left_jacobian(v)
            so3_left_jacobian_inv(v)
    for R in (T[:3, :3], np.ascontiguousarray(T[:3, :3])):
        for (v,) in _variants(R):
            so3_log(v)
    for x in (xi, T[0]):
        for (v,) in _variants(x):
            se3_exp(v)
            se3_Q(v)
            se3_left_jacobian(v)
            se3_left_jacobian_inv(v)
    for (v,) in _variants(T):
        se3_log(v)
        se3_inverse(v)
        se3_adjoint(v)
    for a, b in _variants(T, T):
        se3_mul(a, b)
    for a, b in _variants(np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3])):
        se3_make(a, b)
    se3_make(T[:3, :3], T[:3, 3])
    for c, w, t in _variants(np.stack([T, T]), np.stack([np.eye(6), np.eye(6)]), T):
        fuse_se3(c, w, t, 3, 1e-10, 1e-12)
    for (v,) in _variants(np.eye(6)):
        safe_inv(v)
    for a, b, c in _variants(T, T, np.eye(6)):
        mahalanobis2(a, b, c)
