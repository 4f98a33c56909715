"""SE(3) as 4×4 matrices, tangent ξ = [ρ, φ] (translation first), left perturbations.

See docs/conventions.md: T = exp(ξ^) T̄ with ξ ~ N(0, Σ).
"""

from __future__ import annotations

import numpy as np

from camnet.geometry import so3

_BOTTOM = np.array([0.0, 0.0, 0.0, 1.0])


def make(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.empty((4, 4))
    T[:3, :3] = R
    T[:3, 3] = t
    T[3] = _BOTTOM
    return T


def identity() -> np.ndarray:
    return np.eye(4)


def inverse(T: np.ndarray) -> np.ndarray:
    R, t = T[:3, :3], T[:3, 3]
    return make(R.T, -R.T @ t)


def compose(*Ts: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    for T in Ts:
        out = out @ T
    return out


def transform_points(T_a_b: np.ndarray, p_b: np.ndarray) -> np.ndarray:
    """p_a = T_a_b p_b for points (..., 3)."""
    return np.asarray(p_b) @ T_a_b[:3, :3].T + T_a_b[:3, 3]


def hat(xi: np.ndarray) -> np.ndarray:
    M = np.zeros((4, 4))
    M[:3, :3] = so3.hat(xi[3:])
    M[:3, 3] = xi[:3]
    return M


def exp(xi: np.ndarray) -> np.ndarray:
    xi = np.asarray(xi, dtype=float)
    rho, phi = xi[:3], xi[3:]
    return make(so3.exp(phi), so3.left_jacobian(phi) @ rho)


def log(T: np.ndarray) -> np.ndarray:
    phi = so3.log(T[:3, :3])
    rho = so3.left_jacobian_inv(phi) @ T[:3, 3]
    return np.concatenate([rho, phi])


def adjoint(T: np.ndarray) -> np.ndarray:
    """Ad(T) for ξ = [ρ, φ]: exp((Ad(T) ξ)^) = T exp(ξ^) T⁻¹."""
    R, t = T[:3, :3], T[:3, 3]
    A = np.zeros((6, 6))
    A[:3, :3] = R
    A[:3, 3:] = so3.hat(t) @ R
    A[3:, 3:] = R
    return A


def _Q(xi: np.ndarray) -> np.ndarray:
    """The off-diagonal block of the SE(3) left Jacobian (Barfoot & Furgale)."""
    rho, phi = xi[:3], xi[3:]
    th = float(np.linalg.norm(phi))
    rx, px = so3.hat(rho), so3.hat(phi)
    if th < 2e-2:
        # Taylor series: the closed forms cancel catastrophically for small θ (b's error ~1e-16/θ⁴)
        th2 = th * th
        a = 1.0 / 6.0 - th2 / 120.0 + th2 * th2 / 5040.0
        b = 1.0 / 24.0 - th2 / 720.0 + th2 * th2 / 40320.0
        d = 1.0 / 120.0 - th2 / 2520.0 + th2 * th2 / 120960.0
    else:
        th2, th3, th4, th5 = th**2, th**3, th**4, th**5
        s, c = np.sin(th), np.cos(th)
        a = (th - s) / th3
        b = (th2 + 2 * c - 2) / (2 * th4)
        d = (2 * th - 3 * s + th * c) / (2 * th5)
    # each product once, associated left to right as in the chained expressions
    pr, rp, pp = px @ rx, rx @ px, px @ px
    prp, ppr = pr @ px, pp @ rx
    return (
        0.5 * rx
        + a * (pr + rp + prp)
        + b * (ppr + rp @ px - (3 * px) @ rx @ px)
        + d * (prp @ px + ppr @ px)
    )


def left_jacobian(xi: np.ndarray) -> np.ndarray:
    """𝒥_l(ξ): exp((ξ + δ)^) ≈ exp((𝒥_l δ)^) exp(ξ^)."""
    xi = np.asarray(xi, dtype=float)
    J = so3.left_jacobian(xi[3:])
    out = np.zeros((6, 6))
    out[:3, :3] = J
    out[3:, 3:] = J
    out[:3, 3:] = _Q(xi)
    return out


def left_jacobian_inv(xi: np.ndarray) -> np.ndarray:
    xi = np.asarray(xi, dtype=float)
    Ji = so3.left_jacobian_inv(xi[3:])
    out = np.zeros((6, 6))
    out[:3, :3] = Ji
    out[3:, 3:] = Ji
    out[:3, 3:] = -Ji @ _Q(xi) @ Ji
    return out


def compound_cov(T1: np.ndarray, S1: np.ndarray, S2: np.ndarray) -> np.ndarray:
    """Σ of T1 T2 (independent, left perturbations), first order."""
    A = adjoint(T1)
    return S1 + A @ S2 @ A.T


def inverse_cov(T: np.ndarray, S: np.ndarray) -> np.ndarray:
    """Σ of T⁻¹ given Σ of T (left perturbations)."""
    A = adjoint(inverse(T))
    return A @ S @ A.T


def cov_left_to_center_rot(T_world_cam: np.ndarray, S_left: np.ndarray) -> np.ndarray:
    """Left-perturbation Σ of T_world_cam -> Σ of [camera centre (world), rotation (world)].

    With T = exp(ξ^) T̄: t = t̄ + ρ + φ × t̄ (first order), R = exp(φ) R̄,
    so [δt, δθ] = [[I, -t̄^], [0, I]] ξ.
    """
    G = np.eye(6)
    G[:3, 3:] = -so3.hat(T_world_cam[:3, 3])
    return G @ S_left @ G.T


def cov_center_rot_to_left(T_world_cam: np.ndarray, S_cr: np.ndarray) -> np.ndarray:
    G = np.eye(6)
    G[:3, 3:] = so3.hat(T_world_cam[:3, 3])
    return G @ S_cr @ G.T


def distance(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """(translation distance m, rotation angle rad) between two poses."""
    dt = float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]))
    dr = float(so3.angle_between(T_a[:3, :3], T_b[:3, :3]))
    return dt, dr
