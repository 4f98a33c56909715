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
    return so3._kernels().se3_inverse(np.asarray(T, dtype=float))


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
    return so3._kernels().se3_exp(np.asarray(xi, dtype=float))


def log(T: np.ndarray) -> np.ndarray:
    return so3._kernels().se3_log(np.asarray(T, dtype=float))


def adjoint(T: np.ndarray) -> np.ndarray:
    """Ad(T) for ξ = [ρ, φ]: exp((Ad(T) ξ)^) = T exp(ξ^) T⁻¹."""
    return so3._kernels().se3_adjoint(np.asarray(T, dtype=float))


def left_jacobian(xi: np.ndarray) -> np.ndarray:
    """𝒥_l(ξ): exp((ξ + δ)^) ≈ exp((𝒥_l δ)^) exp(ξ^). Its off-diagonal block Q (Barfoot & Furgale) by its series
    below 2e-2 rad, where the closed forms cancel catastrophically (lie_kernels.se3_Q)."""
    return so3._kernels().se3_left_jacobian(np.asarray(xi, dtype=float))


def left_jacobian_inv(xi: np.ndarray) -> np.ndarray:
    return so3._kernels().se3_left_jacobian_inv(np.asarray(xi, dtype=float))


def kernels():
    """The compiled pose kernels (camnet/geometry/lie_kernels.py) for the pose fusion (camnet.node.fusion)."""
    return so3._kernels()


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
