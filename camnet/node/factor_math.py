"""The numerics of the factor solve (camnet/node/factors.py, docs/p2p.md "The factor solve"): factors, the
Chebyshev step, and information in the poses' tangent spaces. Pure numerics.

The network's bundle adjustment is a sum of factors, one per node: the node's *owned* multi-view frames (those
in which it holds more of the sightings than any observing neighbour, so every sighting counts once) with the
wand structure eliminated, a Gaussian over the poses of the node and the neighbours in those frames. To first
order their sum is the central solve's reduced camera system restricted to what one-hop radio can gather.

Variables are the cameras' poses T_cam_world with left perturbations ξ = [ρ, φ] (the bundle adjuster's
convention), factors in information form (Λ, η) in the tangent space at a linearisation point: the Gaussian
exp(−½ ξᵀΛξ + ηᵀξ), whose gradient at a displacement ξ from that point is η − Λξ.
"""

from __future__ import annotations

import numpy as np

from camnet.errors import CalibrationError
from camnet.geometry import se3
from camnet.geometry.camera import PinholeCamera

FIXED_INFO = 1e12  # information of a pose held fixed (the reference camera)


class FactorError(CalibrationError):
    """A node's frames do not give a factor at the current poses."""


def linearize_factor(
    cams: dict[int, PinholeCamera],
    frames: list[dict[int, np.ndarray]],
    T_cw: dict[int, np.ndarray],
    wand_length_m: float,
    sigma_px: float | None,
) -> tuple[list[int], np.ndarray, np.ndarray, float]:
    """The factor of `frames` ({camera: uv (2, 2)} each, ≥ 2 views) at the poses T_cw (T_cam_world): the wand of
    each frame re-fitted to those poses (wand length exact, Huber weights), then eliminated. Returns the scope
    (camera ids, sorted), Λ (6n × 6n), η (6n) and σ in px."""
    from camnet.calib.bundle import BAState, WandBundleAdjuster
    from camnet.node.local_ba import frame_observations, wand_start

    scope = sorted({k for f in frames for k in f})
    obs = frame_observations(frames, {k: j for j, k in enumerate(scope)})
    n_f = len(frames)
    cam_list = [cams[k] for k in scope]
    T = np.stack([T_cw[k] for k in scope])
    wand = wand_start(obs, cam_list, T, n_f)
    if wand is None:
        raise FactorError("wands do not triangulate at the neighbours' poses")
    try:
        fit = WandBundleAdjuster(cam_list, obs, n_f, wand_length_m, set(range(len(scope))))
        st = fit.solve(BAState(T, *wand), sigma_px=sigma_px, max_iterations=4,
                       compute_covariance=False)
        S, rhs = WandBundleAdjuster(cam_list, obs, n_f, wand_length_m, set()).reduced_camera_system(
            st.state, st.weights)
    except np.linalg.LinAlgError as exc:
        raise FactorError("singular wand fit") from exc
    s2 = st.sigma_px**2
    if not (np.isfinite(S).all() and np.isfinite(rhs).all()):
        raise FactorError("non-finite factor")
    return scope, 0.5 * (S + S.T) / s2, rhs / s2, float(st.sigma_px)


def chebyshev_step(k: int, z: np.ndarray, d_prev: np.ndarray, rho_prev: float, lam_min: float,
                   lam_max: float) -> tuple[np.ndarray, float]:
    """Iteration k (from 0) of the Chebyshev semi-iteration for H x = b, x_0 = 0, preconditioned by M with the
    spectrum of M⁻¹H assumed in [lam_min, lam_max]: z = M⁻¹ (b − H x_k). Returns the increment d_k
    (x_{k+1} = x_k + d_k) and ρ_k, which the next iteration takes with d_k. The scalars depend on k and the
    interval alone, so each block of x can iterate on its own, given its block of the residual (Saad, Iterative
    Methods for Sparse Linear Systems, 2nd ed., Alg. 12.1)."""
    theta, half = 0.5 * (lam_max + lam_min), 0.5 * (lam_max - lam_min)
    if k == 0:
        return z / theta, half / theta
    rho = 1.0 / (2.0 * theta / half - rho_prev)
    return rho * rho_prev * d_prev + (2.0 * rho / half) * z, rho


def info_cw_from_cov_wc(T_world_cam: np.ndarray, cov_wc: np.ndarray) -> np.ndarray:
    """Information of T_cam_world from the covariance of T_world_cam (both left perturbations):
    T_cw = T̄_cw exp(−ξ) = exp(−Ad(T̄_cw) ξ) T̄_cw. A zero covariance (a pose held fixed) gives FIXED_INFO."""
    cov_wc = _sym(np.asarray(cov_wc, dtype=float))
    if np.trace(cov_wc) < 1e-18:
        return FIXED_INFO * np.eye(6)
    A = se3.adjoint(se3.inverse(T_world_cam))
    w, V = np.linalg.eigh(_sym(A @ cov_wc @ A.T))
    return _sym((V / np.maximum(w, 1e-24)) @ V.T)


def cov_wc_from_info_cw(T_world_cam: np.ndarray, info_cw: np.ndarray) -> np.ndarray:
    """The inverse of info_cw_from_cov_wc."""
    Ainv = se3.adjoint(T_world_cam)
    w, V = np.linalg.eigh(_sym(info_cw))
    cov_cw = (V / np.maximum(w, 1e-30)) @ V.T
    return _sym(Ainv @ cov_cw @ Ainv.T)


def _sym(S: np.ndarray) -> np.ndarray:
    return 0.5 * (S + S.T)
