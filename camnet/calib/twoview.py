"""Relative pose of two cameras from LED-wand frames, with metric scale from the wand length.

`estimate_pair(method="ml")`: 5-point essential matrix in RANSAC (MAGSAC) on undistorted normalised points,
the cheirality check (recoverPose), scale = L / median reconstructed wand length, then a two-view bundle
adjustment with the wand length exact and a robust loss, outlier frames rejected and re-solved; the 6×6
covariance is σ² × the inverse Schur complement of the normal matrix (wand positions eliminated).

`estimate_pair(method="faithful")`: the paper (000, Sec. 4.1.2) as written: 8-point on all correspondences,
decomposition with cheirality, scale from the mean wand length (Eq. 7), covariance from Eq. 8 (pseudo-inverse
of the normal matrix of the unconstrained two-view problem, top-left block), no refinement.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from camnet.calib.bundle import BAState, WandBundleAdjuster, WandObservations, tangent_basis
from camnet.errors import CalibrationError
from camnet.geometry import se3, so3
from camnet.geometry.camera import PinholeCamera
from camnet.geometry.triangulation import triangulate_two_view

OUTLIER_CHI2_2DOF = 13.82  # 99.9 % of a 2-dof chi-square: a point beyond √13.82 σ ≈ 3.7 σ is an outlier


class PairFailure(CalibrationError):  # noqa: N818 (the name the node code uses)
    def __init__(self, reason: str) -> None:
        self.reason = reason
        super().__init__(reason)


@dataclass
class PairEstimate:
    T_cam_i_cam_k: np.ndarray  # 4×4: p_i = T_cam_i_cam_k p_k
    cov: np.ndarray  # 6×6 left perturbation of T_cam_i_cam_k, [ρ, φ]
    n_frames: int
    inliers: np.ndarray  # (n,) bool over the input frames
    rms_px: float
    sigma_px: float
    wand_i: np.ndarray  # (n, 2, 3) LED positions in camera i (NaN where not an inlier)
    method: str = "ml"


def usable_frames(uv_i: np.ndarray, uv_k: np.ndarray) -> np.ndarray:
    """Frames where both LEDs are seen by both cameras."""
    return np.isfinite(uv_i).all(axis=(1, 2)) & np.isfinite(uv_k).all(axis=(1, 2))


def estimate_pair(cam_i: PinholeCamera, cam_k: PinholeCamera, uv_i: np.ndarray, uv_k: np.ndarray,
                  wand_length_m: float, *, method: str = "ml", sigma_px: float | None = None,
                  T_init_cam_i_cam_k: np.ndarray | None = None, min_frames: int = 4,
                  rng: np.random.Generator | None = None) -> PairEstimate:
    if method not in ("ml", "faithful"):
        raise ValueError(f"method must be 'ml' or 'faithful', not {method!r}")
    if wand_length_m <= 0:
        raise PairFailure(f"wand length must be > 0, got {wand_length_m}")
    uv_i = np.asarray(uv_i, dtype=float)
    uv_k = np.asarray(uv_k, dtype=float)
    n_in = len(uv_i)
    ok = usable_frames(uv_i, uv_k)
    idx = np.flatnonzero(ok)
    if len(idx) < min_frames:
        raise PairFailure(f"{len(idx)} frames with both LEDs in both cameras; need at least {min_frames}")
    xy_i = cam_i.undistort_pixels(uv_i[idx])  # (n, 2, 2)
    xy_k = cam_k.undistort_pixels(uv_k[idx])
    f_mean = 0.25 * (cam_i.fx + cam_i.fy + cam_k.fx + cam_k.fy)

    if method == "faithful":
        return _faithful(cam_i, cam_k, uv_i, uv_k, idx, xy_i, xy_k, wand_length_m, n_in, sigma_px)

    T = None
    if T_init_cam_i_cam_k is not None:
        T = np.asarray(T_init_cam_i_cam_k, dtype=float)
        try:
            est = _refine(cam_i, cam_k, uv_i, uv_k, idx, xy_i, xy_k, T, wand_length_m, n_in, sigma_px)
            if est.n_frames >= max(min_frames, int(0.5 * len(idx))):
                return est
        except PairFailure:
            pass
    T = _initial_pose(xy_i, xy_k, wand_length_m, f_mean, rng)
    return _refine(cam_i, cam_k, uv_i, uv_k, idx, xy_i, xy_k, T, wand_length_m, n_in, sigma_px)


# --------------------------------------------------------------------------------------------
def _decompose(E: np.ndarray, pk: np.ndarray, pi: np.ndarray, mask: np.ndarray | None):
    mask_in = None if mask is None else mask.astype(np.uint8).copy()
    n_good, R, t, mask_out = cv2.recoverPose(E, pk, pi, np.eye(3), mask=mask_in)
    return int(n_good), R, t.ravel(), mask_out.ravel().astype(bool)


def _scale_pose(R: np.ndarray, t_unit: np.ndarray, xy_i: np.ndarray, xy_k: np.ndarray, frames: np.ndarray,
                wand_length_m: float, use_mean: bool) -> np.ndarray:
    T_i_k = se3.make(R, t_unit)
    T_k_i = se3.inverse(T_i_k)
    X1 = triangulate_two_view(np.eye(4), T_k_i, xy_i[frames, 0], xy_k[frames, 0])
    X2 = triangulate_two_view(np.eye(4), T_k_i, xy_i[frames, 1], xy_k[frames, 1])
    lengths = np.linalg.norm(X1 - X2, axis=1)
    lengths = lengths[np.isfinite(lengths)]
    if len(lengths) == 0:
        raise PairFailure("no wand frame triangulates")
    typical = float(np.mean(lengths) if use_mean else np.median(lengths))
    if not typical > 1e-12:
        raise PairFailure("reconstructed wand length is zero (no baseline)")
    s = wand_length_m / typical  # Eq. 7 (the paper's 1/s)
    return se3.make(R, s * t_unit)


def _initial_pose(xy_i, xy_k, wand_length_m, f_mean, rng) -> np.ndarray:
    pi = xy_i.reshape(-1, 2)
    pk = xy_k.reshape(-1, 2)
    if rng is not None:
        cv2.setRNGSeed(int(rng.integers(0, 2**31 - 1)))
    thr = 1.5 / f_mean
    E, mask = cv2.findEssentialMat(pk, pi, np.eye(3), method=cv2.USAC_MAGSAC, prob=0.9999, threshold=thr)
    if E is None or E.shape[0] < 3:
        raise PairFailure("no essential matrix found (degenerate wand motion?)")
    best = None
    for j in range(E.shape[0] // 3):
        Ej = E[3 * j:3 * j + 3]
        n_good, R, t, m = _decompose(Ej, pk, pi, mask)
        if best is None or n_good > best[0]:
            best = (n_good, R, t, m)
    n_good, R, t, m = best
    n_inl = int(mask.sum())
    if n_inl < 8 or n_good < 0.9 * n_inl:
        raise PairFailure(f"cheirality check failed: {n_good} of {n_inl} inlier points in front of both "
                          "cameras")
    frames = np.flatnonzero(m.reshape(-1, 2).all(axis=1))
    if len(frames) < 4:
        raise PairFailure(f"only {len(frames)} frames have both LEDs as inliers")
    return _scale_pose(R, t, xy_i, xy_k, frames, wand_length_m, use_mean=False)


def _two_view_problem(cam_i, cam_k, uv_i, uv_k, frames_abs):
    """Observations for the 2-camera adjuster: camera 0 = i (fixed, world), camera 1 = k."""
    n = len(frames_abs)
    cam = np.tile(np.array([0, 0, 1, 1]), n)
    frame = np.repeat(np.arange(n), 4)
    led = np.tile(np.array([0, 1, 0, 1]), n)
    uv = np.stack([uv_i[frames_abs, 0], uv_i[frames_abs, 1], uv_k[frames_abs, 0], uv_k[frames_abs, 1]],
                  axis=1).reshape(-1, 2)
    return WandObservations(cam, frame, led, uv)


def _init_structure(T_i_k, xy_i, xy_k, wand_length_m):
    T_k_i = se3.inverse(T_i_k)
    X1 = triangulate_two_view(np.eye(4), T_k_i, xy_i[:, 0], xy_k[:, 0])
    X2 = triangulate_two_view(np.eye(4), T_k_i, xy_i[:, 1], xy_k[:, 1])
    m = 0.5 * (X1 + X2)
    d = X1 - X2
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    u = np.where(norm > 1e-12, d / np.maximum(norm, 1e-12), np.array([1.0, 0.0, 0.0]))
    return m, u


def _refine(cam_i, cam_k, uv_i, uv_k, idx, xy_i, xy_k, T_i_k, wand_length_m, n_in, sigma_px) -> PairEstimate:
    """Robust two-view adjustment on all usable frames, reject frames with a point beyond the 99.9 % gate,
    then adjust the inliers alone and take the covariance there."""
    obs = _two_view_problem(cam_i, cam_k, uv_i, uv_k, idx)
    adj = WandBundleAdjuster([cam_i, cam_k], obs, len(idx), wand_length_m, fixed={0})
    m, u = _init_structure(T_i_k, xy_i, xy_k, wand_length_m)
    state = BAState(np.stack([np.eye(4), se3.inverse(T_i_k)]), m, u)
    robust = adj.solve(state, sigma_px=sigma_px, compute_covariance=False)
    sig = robust.sigma_px if sigma_px is None else sigma_px
    r2 = adj.standardized_r2(robust.state, sig).reshape(len(idx), 4)
    keep = (r2 < OUTLIER_CHI2_2DOF).all(axis=1)
    sel = np.flatnonzero(keep)
    if len(sel) < 4:
        raise PairFailure(f"only {len(sel)} of {len(idx)} frames are inliers of the two-view fit")
    obs_in = _two_view_problem(cam_i, cam_k, uv_i, uv_k, idx[sel])
    adj_in = WandBundleAdjuster([cam_i, cam_k], obs_in, len(sel), wand_length_m, fixed={0})
    st = BAState(robust.state.T_cam_world, robust.state.m[sel], robust.state.u[sel])
    result = adj_in.solve(st, sigma_px=sigma_px, huber_k=1e6, compute_covariance=True)
    cov_k_i = result.cam_cov[1]
    T_k_i = result.state.T_cam_world[1]
    if not np.all(np.isfinite(cov_k_i)) or np.linalg.norm(T_k_i[:3, 3]) < 1e-9:
        raise PairFailure("degenerate two-view geometry (covariance not finite)")
    cov = se3.inverse_cov(T_k_i, cov_k_i)
    h = 0.5 * wand_length_m
    wand_i = np.full((n_in, 2, 3), np.nan)
    wand_i[idx[sel], 0] = result.state.m + h * result.state.u
    wand_i[idx[sel], 1] = result.state.m - h * result.state.u
    inliers = np.zeros(n_in, dtype=bool)
    inliers[idx[sel]] = True
    rms = float(np.sqrt(np.mean(result.residuals**2)))
    return PairEstimate(se3.inverse(T_k_i), cov, len(sel), inliers, rms, float(result.sigma_px), wand_i)


# --------------------------------------------------------------------------------------------
def _faithful(cam_i, cam_k, uv_i, uv_k, idx, xy_i, xy_k, wand_length_m, n_in, sigma_px) -> PairEstimate:
    pi = xy_i.reshape(-1, 2)
    pk = xy_k.reshape(-1, 2)
    F, _ = cv2.findFundamentalMat(pk, pi, cv2.FM_8POINT)
    if F is None or F.shape != (3, 3):
        raise PairFailure("8-point algorithm failed (degenerate configuration)")
    U, _, Vt = np.linalg.svd(F)  # with K = I the fundamental matrix is E; enforce singular values (1, 1, 0)
    E = U @ np.diag([1.0, 1.0, 0.0]) @ Vt
    n_good, R, t, _ = _decompose(E, pk, pi, None)
    if n_good < 0.5 * len(pi):
        raise PairFailure(f"cheirality check failed: {n_good} of {len(pi)} points in front of both cameras")
    T_i_k = _scale_pose(R, t, xy_i, xy_k, np.arange(len(idx)), wand_length_m, use_mean=True)
    T_k_i = se3.inverse(T_i_k)
    # Eq. 8: normal matrix of the two-view problem with free 3D points (no wand constraint), pseudo-inverse.
    X1 = triangulate_two_view(np.eye(4), T_k_i, xy_i[:, 0], xy_k[:, 0])
    X2 = triangulate_two_view(np.eye(4), T_k_i, xy_i[:, 1], xy_k[:, 1])
    P = np.concatenate([X1, X2])  # (2n, 3) in camera i
    uv_obs_i = np.concatenate([uv_i[idx, 0], uv_i[idx, 1]])
    uv_obs_k = np.concatenate([uv_k[idx, 0], uv_k[idx, 1]])
    uvp_i, Ji = cam_i.project_with_jacobian(P)
    Pk = se3.transform_points(T_k_i, P)
    uvp_k, Jk = cam_k.project_with_jacobian(Pk)
    res = np.concatenate([uvp_i - uv_obs_i, uvp_k - uv_obs_k])
    npts = len(P)
    dof = max(res.size - 6 - 3 * npts, 1)
    sig = sigma_px if sigma_px is not None else float(np.sqrt(np.sum(res**2) / dof))
    # Points are independent given the pose: eliminate them (Schur complement), then pseudo-invert the 6×6.
    Ak = Jk @ np.concatenate([np.broadcast_to(np.eye(3), (npts, 3, 3)), -so3.hat(Pk)], axis=2)  # (2n, 2, 6)
    Bk = Jk @ T_k_i[:3, :3]
    H_pp = np.einsum("nki,nkj->ij", Ak, Ak)
    H_pl = np.einsum("nki,nkj->nij", Ak, Bk)
    H_ll = np.einsum("nki,nkj->nij", Ji, Ji) + np.einsum("nki,nkj->nij", Bk, Bk)
    try:
        S = (H_pp - np.einsum("nij,njk,nlk->il", H_pl, np.linalg.inv(H_ll), H_pl)) / sig**2
        cov_k_i = np.linalg.pinv(S, hermitian=True)
    except np.linalg.LinAlgError as e:  # a point with a singular 3×3 block (on the baseline): Eq. 8 undefined
        raise PairFailure(f"Eq. 8 covariance undefined ({e})") from None
    cov = se3.inverse_cov(T_k_i, cov_k_i)
    wand_i = np.full((n_in, 2, 3), np.nan)
    wand_i[idx, 0] = X1
    wand_i[idx, 1] = X2
    inliers = np.zeros(n_in, dtype=bool)
    inliers[idx] = True
    rms = float(np.sqrt(np.mean(res**2)))
    return PairEstimate(T_i_k, cov, len(idx), inliers, rms, float(sig), wand_i, method="faithful")


__all__ = ["PairEstimate", "PairFailure", "estimate_pair", "tangent_basis", "usable_frames"]
