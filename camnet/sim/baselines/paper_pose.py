"""The paper's pose parameterisation and fusion, for the `faithful` baselines: p = [q_x, q_y, q_z, t_x, t_y, t_z]
with q_w = +sqrt(1 - |q|^2) implied, and the WRLS update of Eqs. 11-13 on that vector (paper 000, Sec. 4.1).
It flips sign across 180° and its component-wise average can land far from both estimates (tests/sim); the
product nodes fuse on SE(3) instead (camnet.node.fusion)."""

from __future__ import annotations

import numpy as np

from camnet.geometry import se3, so3


def _sym(S: np.ndarray) -> np.ndarray:
    return 0.5 * (S + S.T)


def p_from_T(T: np.ndarray) -> np.ndarray:
    q = so3.matrix_to_quat(T[:3, :3])
    if q[0] < 0:
        q = -q
    return np.concatenate([q[1:], T[:3, 3]])


def T_from_p(p: np.ndarray) -> np.ndarray:
    p = np.asarray(p, dtype=float)
    qv = p[:3]
    n2 = float(qv @ qv)
    if n2 > 1.0:  # |q_xyz| > 1 has no q_w: the 3-component form breaks here; clamp onto the unit sphere
        qv = qv / np.sqrt(n2)
        n2 = 1.0
    q = np.concatenate([[np.sqrt(max(0.0, 1.0 - n2))], qv])
    return se3.make(so3.quat_to_matrix(q), p[3:6])


def _num_jac(f, x: np.ndarray, h: float = 1e-6) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    f0 = f(x)
    J = np.empty((len(f0), len(x)))
    for j in range(len(x)):
        d = np.zeros_like(x)
        d[j] = h
        J[:, j] = (f(x + d) - f(x - d)) / (2 * h)
    return J


def cov_tangent_to_p(T: np.ndarray, cov_left: np.ndarray) -> np.ndarray:
    """Σ over the left tangent [ρ, φ] of T -> Σ over p (first order, numeric Jacobian)."""
    J = _num_jac(lambda xi: p_from_T(se3.exp(xi) @ T), np.zeros(6))
    return _sym(J @ cov_left @ J.T)


def p_inverse(p: np.ndarray, cov_p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(p, Σ) of H(p)⁻¹: the paper's 'compute p'^{i,k} from H(p'^{k,i})⁻¹'."""
    J = _num_jac(lambda x: p_from_T(se3.inverse(T_from_p(x))), p)
    return p_from_T(se3.inverse(T_from_p(p))), _sym(J @ cov_p @ J.T)


def p_compose(
    p_a: np.ndarray, cov_a: np.ndarray, p_b: np.ndarray, cov_b: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(p, Σ) of H(p_a) H(p_b), a and b independent."""
    Ja = _num_jac(lambda x: p_from_T(T_from_p(x) @ T_from_p(p_b)), p_a)
    Jb = _num_jac(lambda x: p_from_T(T_from_p(p_a) @ T_from_p(x)), p_b)
    p = p_from_T(T_from_p(p_a) @ T_from_p(p_b))
    return p, _sym(Ja @ cov_a @ Ja.T + Jb @ cov_b @ Jb.T)


def wrls_update(
    p_prev: np.ndarray, cov_prev: np.ndarray, p_new: np.ndarray, cov_new: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Eqs. 11–13 on raw 6-vectors: K = Σ(Σ + Σ')⁻¹, p = p + K(p' − p), Σ = Σ − KΣ. Pseudo-inverse, as Eq. 8
    covariances are rank-deficient (the scale direction)."""
    K = cov_prev @ np.linalg.pinv(_sym(cov_prev + cov_new), rcond=1e-10, hermitian=True)
    p = p_prev + K @ (p_new - p_prev)
    return p, _sym(cov_prev - K @ cov_prev)


def p_cov_to_tangent(p: np.ndarray, cov_p: np.ndarray) -> np.ndarray:
    """Σ over p -> Σ over the left tangent of T(p) (to report the faithful variant in the common format)."""
    T = T_from_p(p)
    J = _num_jac(lambda x: se3.log(T_from_p(x) @ se3.inverse(T)), p)
    return _sym(J @ cov_p @ J.T)
