"""Pose fusion on SE(3) (left perturbations, tangent [ρ, φ], docs/conventions.md). Pure numerics, its 6×6
kernels compiled (camnet/geometry/lie_kernels.py); no state."""

from __future__ import annotations

import numpy as np

from camnet.geometry import se3

_EPS_INFO = 1e-12


def _sym(S: np.ndarray) -> np.ndarray:
    return 0.5 * (S + S.T)


def safe_inv(S: np.ndarray) -> np.ndarray:
    """Inverse of a covariance that may be (numerically) rank-deficient: eigenvalue-floored (compiled:
    camnet/geometry/lie_kernels.py)."""
    return se3.kernels().safe_inv(np.asarray(S, dtype=float))


def candidate_from_neighbour(
    T_world_k: np.ndarray, cov_world_k: np.ndarray, T_cam_i_cam_k: np.ndarray, cov_i_k: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """T_world_i = T_world_k · T_cam_k_cam_i and, for the left perturbation of T_world_i,
    (the edge's covariance alone, the edge's plus the neighbour's)."""
    T_k_i = se3.inverse(T_cam_i_cam_k)
    cov_k_i = se3.inverse_cov(T_cam_i_cam_k, cov_i_k)
    A = se3.adjoint(T_world_k)
    cov_edge = _sym(A @ cov_k_i @ A.T)
    return T_world_k @ T_k_i, cov_edge, _sym(cov_edge + cov_world_k)


def fuse_se3(
    candidates: list[np.ndarray],
    infos: list[np.ndarray],
    T_start: np.ndarray | None = None,
    iterations: int = 10,
    tol: float = 1e-10,
) -> tuple[np.ndarray, np.ndarray]:
    """argmin_T Σ_k ‖log(C_k T⁻¹)‖²_{W_k}: Gauss-Newton on SE(3) with left perturbations (Barfoot & Furgale
    2014, fusion of K pose measurements). Returns (T, Σ = (Σ W_k)⁻¹ to first order)."""
    T0 = np.array(candidates[0] if T_start is None else T_start, dtype=float)
    W = np.array(infos, dtype=float)
    T = se3.kernels().fuse_se3(np.array(candidates, dtype=float), W, T0, iterations, tol, _EPS_INFO)
    return T, safe_inv(W.sum(axis=0))


CHI2_6DOF_999 = 22.46  # 99.9 % of a 6-dof chi-square


def gate_candidates(
    candidates: list[np.ndarray],
    covs: list[np.ndarray],
    T_start: np.ndarray | None = None,
    threshold: float = CHI2_6DOF_999,
) -> list[int]:
    """Indices of the candidates that agree with the fused pose: with three or more, the worst one beyond the
    chi-square gate (its own covariance) is dropped, repeatedly, while three remain. A wrong edge (a two-view
    fit in the wrong basin) then cannot pull a node's pose."""
    keep = list(range(len(candidates)))
    infos: dict[int, np.ndarray] = {}  # safe_inv of each candidate's covariance, made once
    while len(keep) >= 3:
        for m in keep:
            if m not in infos:
                infos[m] = safe_inv(covs[m])
        T, _ = fuse_se3([candidates[m] for m in keep], [infos[m] for m in keep], T_start, iterations=4)
        T_inv = se3.inverse(T)
        d2 = []
        for j in keep:  # mahalanobis2(candidates[j], T, covs[j])
            e = se3.log(candidates[j] @ T_inv)
            d2.append(float(e @ infos[j] @ e))
        worst = int(np.argmax(d2))
        if d2[worst] <= threshold:
            break
        keep.pop(worst)
    return keep


def covariance_intersection(covs: list[np.ndarray]) -> np.ndarray:
    """Covariance intersection of estimates with unknown cross-correlation: P⁻¹ = Σ ω_k P_k⁻¹, Σ ω_k = 1,
    ω_k ∝ 1 / tr(P_k) (the fast, non-iterative weights of Niehsen 2002). Consistent for any correlation."""
    tr = np.array([max(float(np.trace(P)), 1e-30) for P in covs])
    w = (1.0 / tr) / np.sum(1.0 / tr)
    info = sum(wk * safe_inv(P) for wk, P in zip(w, covs, strict=True))
    return safe_inv(info)


def mahalanobis2(T_a: np.ndarray, T_b: np.ndarray, cov: np.ndarray) -> float:
    """Squared Mahalanobis distance of log(T_a T_b⁻¹) under cov (left perturbation)."""
    return float(se3.kernels().mahalanobis2(np.asarray(T_a, dtype=float), np.asarray(T_b, dtype=float),
                                            np.asarray(cov, dtype=float)))
