"""The central feature solve: every camera's pose and focal length from the images alone (no wand), the baseline
the distributed vision-graph calibration (paper 001 §IV) is compared with.

Pipeline:

1. `extract_features` (camnet/vision/digest.py): each image's full SIFT list.
2. `match_pair`: for each pair of a given vision graph (or every pair), the two nearest neighbours of each feature
   in the other image (OpenCV's brute-force L2 matcher), Lowe's ratio test (`ratio` 0.8), one-to-one (mutual
   nearest), then the fundamental matrix by OpenCV's USAC MAGSAC++ (`ransac_px` 1.5) and its inliers; a pair with
   fewer than `min_matches` (20) inliers is dropped (chance fundamental matrices fit 7-12 wrong matches).
3. `build_tracks`: union-find over (camera, feature) nodes joined by the pairs' matches (SciPy's connected
   components); a track holding two features of one camera is inconsistent and dropped whole.
4. `solve_network`: an incremental start and a global robust bundle adjustment with focal length, on the
   cluster solve's model and code (camnet/calib/features.py: its problem, projection and analytic Jacobians,
   robust losses, triangulation, the sparse adjustment `_adjust`, the registration `_grow` with its focal priors,
   resection at the focal guess and undone registrations, and the final rounds `_refine`). What differs from a
   cluster: no nucleus seen by every camera is needed; the start pair is the pair sharing most tracks whose
   two-view reconstruction has a median triangulation angle ≥ `min_start_angle_deg` (3°); cameras are resected
   in order of the triangulated points they see (`RegistrationOptions`, features.py's docstring); and a camera too
   few triangulated points see is posed from its pair with a registered camera (essential matrix at the focal
   guesses) when ≥ `min_scale_points` (3) triangulated points fix the baseline's length consistently; otherwise it
   is left out and reported. When a model leaves cameras out, up to `max_starts` (3) models are grown from start
   pairs outside it and the largest is kept.
5. `_network_information`: the information of every registered camera's parameters at the solution, the points
   marginalised (the reduced camera system of the adjustment's normal equations over σ̂², with the focal priors);
   `network_covariance` its inverse in the output's gauge, `aligned_covariance` in the scoring's (after a 7-dof
   fit to a reference). docs/feature_calibration.md "Covariances".
6. `feature_calibration`: the camnet `Calibration` (reference = lowest camera id, its frame the world) with the
   scale fixed by a stated rule (`scale_by`: a known distance between two camera centres; without it the
   distance between the reference and the next registered camera is 1), each camera's covariance in that gauge,
   and the estimated intrinsics.

Gauge: the start pair's first camera is held during the adjustment (six freedoms), Marquardt's damping takes the
scale's; the output frame is then re-expressed in the reference camera's frame. Focal lengths are unknown unless
given (`CameraPrior.known`), starting from the field-of-view guess; the principal point is the image centre (or the
given one) and distortion is taken as given (none by default).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse
from scipy.sparse.csgraph import connected_components

from camnet.calib.features import (
    CameraPrior,
    ClusterOptions,
    _normalised,
    _pair_rows,
    _Problem,
    _refine,
    _residuals,
    _start_and_grow,
    _State,
    _triangulate,
    reduced_camera_system,
)
from camnet.calib.formats import Calibration, CameraPose, sorted_ids
from camnet.errors import CalibrationError, InputError
from camnet.geometry import so3
from camnet.geometry.camera import PinholeCamera
from camnet.vision.cluster_types import PointTracks


@dataclass(frozen=True)
class FeatureSolveOptions:
    ratio: float = 0.8  # Lowe's ratio for full-list matches
    ransac_px: float = 1.5  # MAGSAC's threshold on the pairs' fundamental matrices
    min_matches: int = 20  # epipolar inliers a pair needs to count
    min_track_views: int = 2
    min_pair_tracks: int = 40  # tracks a camera shares with a registered one to be posed from their pair
    min_scale_points: int = 3  # triangulated points that fix that pair's baseline length
    max_scale_spread: float = 0.1  # their depth ratios' median absolute deviation (log) to trust it
    # loss, knee, outlier cut, iterations, focal prior, and the start and registration (`cluster.registration`)
    cluster: ClusterOptions = field(default_factory=ClusterOptions)


@dataclass(frozen=True)
class PairMatches:
    """Matches of image a's features (`idx_a`) with image b's (`idx_b`), epipolar inliers of `F_b_a`."""

    a: int
    b: int
    idx_a: np.ndarray
    idx_b: np.ndarray
    F_b_a: np.ndarray | None


@dataclass
class NetworkSolution:
    """The central solve's result. Cameras are indices 0..n-1 of the priors; `registered` those posed."""

    T_world_cam: dict[int, np.ndarray]  # (4, 4), the solve's own frame and scale
    cameras: dict[int, PinholeCamera]  # refined intrinsics
    points_world: np.ndarray  # (p, 3)
    point_ids: np.ndarray  # (p,) track ids
    unregistered: dict[int, str]
    rms_px: float
    mean_px: float  # mean Euclidean reprojection error over the sightings used (the paper's figure)
    n_sightings: int
    sigma_px: float  # robust σ̂ of the final residuals (px per axis, median based): the loss's knee and the cut
    timings_s: dict[str, float] = field(default_factory=dict)
    info_sigma_px: float = math.nan  # σ̂ `info` is scaled by (`_network_information`)
    # information of the registered cameras' parameters, the structure marginalised (`_network_information`):
    # per camera [C (3, solve frame), ψ (3, R_world_cam = exp(ψ^) R̄, world axes), f, then cx, cy, k1 where
    # estimated]; `info_index[k]` its rows, `info_names[k]` their names. Singular along the 7 similarity directions.
    info: np.ndarray | None = None
    info_index: dict[int, np.ndarray] = field(default_factory=dict)
    info_names: dict[int, tuple[str, ...]] = field(default_factory=dict)

    def theta(self) -> dict[int, np.ndarray]:
        """camera → θ = (ω of R_cam_world, centre, f) as in camnet/vision/cluster_types.py."""
        out = {}
        for k, T in self.T_world_cam.items():
            R_cw = T[:3, :3].T
            out[k] = np.r_[so3.log(R_cw), T[:3, 3], self.cameras[k].fx]
        return out


# --------------------------------------------------------------------------------------------------------------
# matching and tracks


def match_pair(feats_a, feats_b, a: int, b: int, options: FeatureSolveOptions | None = None) -> PairMatches:
    """Ratio-tested mutual nearest neighbours of two full SIFT lists, kept when consistent with a MAGSAC
    fundamental matrix (module docstring). Returns no matches (not an error) for a pair that does not match."""
    import cv2

    opt = options or FeatureSolveOptions()
    empty = PairMatches(a, b, np.zeros(0, np.intp), np.zeros(0, np.intp), None)
    if len(feats_a) < 8 or len(feats_b) < 8:
        return empty
    bf = cv2.BFMatcher(cv2.NORM_L2)
    da = np.ascontiguousarray(feats_a.descriptors, np.float32)
    db = np.ascontiguousarray(feats_b.descriptors, np.float32)
    ab = bf.knnMatch(da, db, k=2)
    ba = bf.knnMatch(db, da, k=1)
    back = np.array([m[0].trainIdx if m else -1 for m in ba])
    ia, ib = [], []
    for m in ab:
        if len(m) == 2 and m[0].distance < opt.ratio * m[1].distance and back[m[0].trainIdx] == m[0].queryIdx:
            ia.append(m[0].queryIdx)
            ib.append(m[0].trainIdx)
    if len(ia) < max(opt.min_matches, 8):
        return empty
    ia, ib = np.array(ia), np.array(ib)
    try:
        F, mask = cv2.findFundamentalMat(feats_a.xy_px[ia], feats_b.xy_px[ib], cv2.USAC_MAGSAC, opt.ransac_px,
                                         0.999, 5000)
    except cv2.error:  # a degenerate configuration: no model, not a crash
        return empty
    if F is None or mask is None or F.shape != (3, 3):
        return empty
    inl = mask.ravel().astype(bool)
    if inl.sum() < opt.min_matches:
        return empty
    return PairMatches(a, b, ia[inl], ib[inl], F)


def build_tracks(n_features: list[int], pairs: list[PairMatches], xy_px: list[np.ndarray], *,
                 min_views: int = 2) -> PointTracks:
    """Tracks by union-find over (camera, feature) joined by the pairs' matches; a track with two features of one
    camera is dropped. `xy_px[k]` are camera k's feature positions."""
    off = np.concatenate([[0], np.cumsum(n_features)])
    if not pairs:
        return PointTracks(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)))
    rows = np.concatenate([off[p.a] + p.idx_a for p in pairs])
    cols = np.concatenate([off[p.b] + p.idx_b for p in pairs])
    n = int(off[-1])
    g = scipy.sparse.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    _, label = connected_components(g, directed=False)
    used = np.unique(np.concatenate([rows, cols]))
    cam = np.searchsorted(off, used, side="right") - 1
    lab = label[used]
    # drop tracks with two features in one camera, and tracks too short
    key = lab.astype(np.int64) * (len(n_features) + 1) + cam
    _, kcount = np.unique(key, return_counts=True)
    bad_lab = np.unique(np.unique(key)[kcount > 1] // (len(n_features) + 1))
    keep = ~np.isin(lab, bad_lab)
    cam, lab, used = cam[keep], lab[keep], used[keep]
    cnt = np.bincount(lab, minlength=n)
    keep = cnt[lab] >= min_views
    cam, lab, used = cam[keep], lab[keep], used[keep]
    _, point = np.unique(lab, return_inverse=True)
    uv = np.array([xy_px[c][f - off[c]] for c, f in zip(cam, used, strict=True)]).reshape(-1, 2)
    return PointTracks(cam.astype(np.int64), point.astype(np.int64), uv)


# --------------------------------------------------------------------------------------------------------------
# the network solve


def _extend_by_pair(prob: _Problem, opt: FeatureSolveOptions, s: _State, registered: np.ndarray,
                    failed: np.ndarray, have: np.ndarray) -> int | None:
    """Pose an unregistered camera from its epipolar geometry with a registered one, when too few triangulated
    points see it for a resection (a chain of views where tracks rarely span three cameras): the rotation and the
    baseline's direction from the essential matrix at the focal guesses, the baseline's length from the points
    the two share that are triangulated already (median ratio of their depths in the registered camera to the
    two-view depths at unit baseline; at least `min_scale_points`, agreeing within `max_scale_spread`). Returns
    the camera posed, or None."""
    import cv2

    best = []
    for c in np.flatnonzero(~registered & ~failed):
        pc = set(prob.pt[prob.cam == c].tolist())
        for k in np.flatnonzero(registered):
            n = len(pc & set(prob.pt[prob.cam == k].tolist()))
            if n >= opt.min_pair_tracks:
                best.append((n, int(c), int(k)))
    for _n, c, k in sorted(best, reverse=True):
        rk, rc = _pair_rows(prob, k, c)
        xk = _normalised(prob, s, rk)
        xc = prob.xy[rc]  # c's starting intrinsics: its focal guess
        f = math.sqrt(s.f[k] * prob.start[c].fx)
        try:
            E, mask = cv2.findEssentialMat(xk, xc, np.eye(3), method=cv2.USAC_MAGSAC, prob=0.9999,
                                           threshold=opt.ransac_px / f)
        except cv2.error:
            continue
        if E is None or mask is None or E.shape != (3, 3) or int(mask.sum()) < opt.min_pair_tracks:
            continue
        _, R, t, m2 = cv2.recoverPose(E, xk, xc, np.eye(3), mask=mask.copy())
        good = m2.ravel() > 0
        tri = good & have[prob.pt[rk]]
        if tri.sum() < opt.min_scale_points:
            continue
        # two-view depths in k at unit baseline: x_c ∝ R X_k + t
        P1 = np.hstack([np.eye(3), np.zeros((3, 1))])
        P2 = np.hstack([R, t.reshape(3, 1)])
        Xh = cv2.triangulatePoints(P1, P2, xk[tri].T, xc[tri].T)
        d_unit = Xh[2] / Xh[3]
        R_k = so3.exp(s.omega[k])
        d_model = ((s.X[prob.pt[rk[tri]]] - s.C[k]) @ R_k.T)[:, 2]
        ok = (d_unit > 0) & (d_model > 0)
        if ok.sum() < opt.min_scale_points:
            continue
        lr = np.log(d_model[ok] / d_unit[ok])
        med = float(np.median(lr))
        if float(np.median(np.abs(lr - med))) > opt.max_scale_spread:
            continue
        scale = math.exp(med)
        R_c = R @ R_k
        t_c = R @ (-R_k @ s.C[k]) + scale * t.ravel()
        s.omega[c] = so3.log(R_c)
        s.C[c] = -R_c.T @ t_c
        s.f[c] = prob.start[c].fx
        return c
    return None


def solve_network(tracks: PointTracks, priors: dict[int, CameraPrior], *,
                  options: FeatureSolveOptions | None = None) -> NetworkSolution:
    """Incremental registration of every camera that can be posed and a global robust bundle adjustment with
    focal length (module docstring). Raises CalibrationError when no start pair is found."""
    opt = options or FeatureSolveOptions()
    copt = opt.cluster
    t0 = time.perf_counter()
    seen = set(np.unique(tracks.cam).tolist())
    unregistered = {int(k): "no tracks" for k in priors if k not in seen}
    pri = {int(k): p for k, p in priors.items() if k in seen}
    if len(pri) < 2:
        raise CalibrationError(f"feature solve: {len(pri)} camera(s) share tracks with another; at least 2 needed")
    relaxed = ClusterOptions(**{**copt.__dict__, "min_cameras": 2, "min_nucleus": 0})
    if len(pri) < 3:
        raise CalibrationError("feature solve: needs at least 3 cameras with tracks")
    prob = _Problem.build(tracks, pri, min(pri), relaxed)
    best = _start_and_grow(prob, relaxed, opt.ransac_px,
                           extend=lambda pr, st, reg, bad, have: _extend_by_pair(pr, opt, st, reg, bad, have))
    if best is None:
        raise CalibrationError("feature solve: no pair of cameras with enough shared tracks and baseline to start")
    t_start = time.perf_counter()
    ka, s, registered, use, why = best
    unregistered.update(why)
    loose = 0.03 * max(math.hypot(c.width, c.height) for c in prob.start)
    t_init = time.perf_counter()
    # final: all sightings of the registered cameras, robust rounds, outlier cut, last round
    use = _triangulate(prob, s, np.flatnonzero(registered[prob.cam]), loose, copt.min_views)
    s, use, sig = _refine(prob, copt, s, use, registered, 7 * int(registered.sum()), 1e-10, fixed=ka)
    info, index, names, info_sigma = _network_information(prob, copt, s, use, registered, sig)
    t_ba = time.perf_counter()
    e = _residuals(prob, s, use)
    r = np.linalg.norm(e, axis=1)
    T, cams = {}, {}
    for k in np.flatnonzero(registered):
        cid = int(prob.cam_ids[k])
        R_cw = so3.exp(s.omega[k])
        Tk = np.eye(4)
        Tk[:3, :3] = R_cw.T
        Tk[:3, 3] = s.C[k]
        T[cid] = Tk
        b = prob.start[k]
        cams[cid] = PinholeCamera(b.width, b.height, float(s.f[k]), float(s.f[k] * prob.aspect[k]), float(s.cx[k]),
                                  float(s.cy[k]), (float(s.k1[k]), *b.dist[1:]))
    pts_used = np.unique(prob.pt[use])
    return NetworkSolution(T, cams, s.X[pts_used].copy(), prob.point_ids[pts_used], unregistered,
                           float(np.sqrt(np.mean(r * r))), float(np.mean(r)), len(use), float(sig),
                           {"start": t_start - t0, "register": t_init - t_start, "adjust": t_ba - t_init,
                            "total": t_ba - t0}, info_sigma, info, index, names)


_PARAM_NAMES = ("cx_m", "cy_m", "cz_m", "rx_rad", "ry_rad", "rz_rad", "f_px", "ppx_px", "ppy_px", "k1")


def _network_information(prob: _Problem, opt: ClusterOptions, s: _State, use: np.ndarray, registered: np.ndarray,
                         sigma_px: float):
    """The Gauss–Newton information of the registered cameras' parameters at the solution, the points
    marginalised: S = U − W V⁻¹ Wᵀ of the adjustment's normal equations (its IRLS weights, knee at 2 `sigma_px`;
    a point's 3×3 block by pseudo-inverse, as the cluster solve's `_information`) divided by σ̂², plus the focal
    priors' 1/σ_f² (they are part of the solve's cost, so of its estimator's spread). σ̂ = √(Σ w e² / dof), dof =
    2n − 3 points − (camera parameters − 7), or `ClusterOptions.sigma_px` when given: the weighted residuals'
    mean square, not the median the loss's knee uses, because most tracks span 2-3 views, whose points absorb all
    but one or three of their 4-6 residual components; the median of that mixture sits below √(2n / dof) × the
    noise (on a rendered building, 8 views: noise drawn at 0.11 px, median-based σ̂ 0.08-0.09 px).
    Re-expressed from the adjustment's additive (ω, C, f, cx, cy, k1) in [C, ψ, f, cx, cy, k1] with ψ the
    world-axes rotation perturbation of R_world_cam. Returns (info, camera → rows, camera → names, σ̂), keyed by
    camera id."""
    S, cols, sig = reduced_camera_system(prob, opt, s, use, registered, sigma_px)
    nc = int(cols.max()) + 1
    L = S / sig**2
    if opt.focal_prior_rel_sigma is not None:
        for k in np.flatnonzero(registered & prob.f_free):
            j = cols[k, 6]
            L[j, j] += 1.0 / (opt.focal_prior_rel_sigma * prob.start[k].fx) ** 2
    # tangent = J · additive: δC = dC; R_cw' = exp((J_l(ω) dω)^) R_cw, so R_wc' = exp(−(R_wc J_l dω)^) R_wc
    Jinv = np.eye(nc)
    order = [3, 4, 5, 0, 1, 2, 6, 7, 8, 9]  # tangent slot i takes additive column order[i]
    index, names = {}, {}
    perm = np.empty(nc, dtype=np.int64)
    nxt = 0
    for k in np.flatnonzero(registered):
        c = cols[k]
        slots = [i for i in range(10) if c[order[i]] >= 0]
        rows = np.arange(nxt, nxt + len(slots))
        perm[rows] = c[[order[i] for i in slots]]
        nxt += len(slots)
        cid = int(prob.cam_ids[k])
        index[cid] = rows
        names[cid] = tuple(_PARAM_NAMES[i] for i in slots)
        w = c[0:3]
        if (w >= 0).all():
            R_wc = so3.exp(s.omega[k]).T
            Jinv[np.ix_(w, w)] = np.linalg.inv(-R_wc @ so3.left_jacobian(s.omega[k]))
    L = Jinv.T @ L @ Jinv  # information in tangent coordinates, additive column order
    L = L[np.ix_(perm, perm)]
    return 0.5 * (L + L.T), index, names, sig


@dataclass(frozen=True)
class NetworkCovariance:
    """The covariance of the registered cameras' parameters in a stated gauge. `cov` over the concatenation of
    each camera's parameters (`names[c]`, rows `index[c]`): centre (m or the solve's unit, output axes), rotation
    ψ (rad, R_world_cam = exp(ψ^) R̄, output axes), f (px), and the principal point and k1 where estimated."""

    cov: np.ndarray
    index: dict[int, np.ndarray]
    names: dict[int, tuple[str, ...]]
    gauge: str
    sigma_px: float

    def block(self, c: int) -> np.ndarray:
        i = self.index[c]
        return self.cov[np.ix_(i, i)]

    def sigma(self, c: int) -> dict[str, float]:
        """camera c's 1-σ per parameter, and its centre (√ tr) and rotation angle (√ tr, degrees)."""
        d = np.sqrt(np.maximum(np.diag(self.block(c)), 0.0))
        out = dict(zip(self.names[c], (float(x) for x in d), strict=True))
        out["centre"] = float(np.sqrt(np.sum(d[0:3] ** 2)))
        out["rotation_deg"] = float(np.degrees(np.sqrt(np.sum(d[3:6] ** 2))))
        return out


def network_covariance(sol: NetworkSolution, reference: int, scale_pair: tuple[int, int], *,
                       scale: float = 1.0) -> NetworkCovariance:
    """The covariance of `sol`'s cameras in the gauge of `feature_calibration`'s output: camera `reference`'s
    pose fixed (its frame the world), the distance |C_a − C_b| of `scale_pair` fixed; lengths multiplied by `scale`
    (the output's metres per solve unit). The constrained inverse [[Λ, Aᵀ], [A, 0]]⁻¹ (A the 7 gauge constraints;
    Jacobi-scaled), then the similarity into the reference's frame."""
    if sol.info is None:
        raise CalibrationError("feature solve: the solution carries no information matrix")
    L = sol.info
    n = len(L)
    a, b = scale_pair
    A = np.zeros((7, n))
    A[0:6, sol.info_index[reference][0:6]] = np.eye(6)
    u = sol.T_world_cam[a][:3, 3] - sol.T_world_cam[b][:3, 3]
    nu = float(np.linalg.norm(u))
    if not nu > 0:
        raise CalibrationError(f"cameras {a} and {b} have the same centre; they cannot fix the scale")
    A[6, sol.info_index[a][0:3]] = u / nu
    A[6, sol.info_index[b][0:3]] = -u / nu
    diag = np.diag(L)
    if not np.all(diag > 0):
        bad = [f"{c}:{n}" for c, rows in sol.info_index.items() for r, n in zip(rows, sol.info_names[c], strict=True)
               if not diag[r] > 0]
        raise CalibrationError(f"feature solve: no information on {', '.join(bad)} (camera:parameter); "
                               "its covariance is not determined")
    d = 1.0 / np.sqrt(diag)
    ev = np.linalg.eigvalsh(L * np.outer(d, d))  # Jacobi-scaled: the 7 gauge directions, then the determined ones
    if not ev[7] > 1e-12 * ev[-1]:
        raise CalibrationError(f"feature solve: the information is singular beyond the 7 gauge directions (8th "
                               f"eigenvalue {ev[7]:.1e} of {ev[-1]:.1e}, Jacobi-scaled); the covariance is not "
                               "determined")
    K = np.block([[L * np.outer(d, d), (A * d).T], [A * d, np.zeros((7, 7))]])
    cov = np.linalg.inv(K)[:n, :n] * np.outer(d, d)
    R_ref_world = sol.T_world_cam[reference][:3, :3].T
    Jm = np.eye(n)
    for rows in sol.info_index.values():
        Jm[np.ix_(rows[0:3], rows[0:3])] = scale * R_ref_world
        Jm[np.ix_(rows[3:6], rows[3:6])] = R_ref_world
    cov = Jm @ cov @ Jm.T
    gauge = f"camera {reference}'s pose fixed (world = its frame), |C_{a} - C_{b}| fixed"
    return NetworkCovariance(0.5 * (cov + cov.T), dict(sol.info_index), dict(sol.info_names), gauge,
                             sol.info_sigma_px)


def aligned_covariance(cov: NetworkCovariance, T_world_cam: dict[int, np.ndarray], cameras: list[int] | None = None
                       ) -> NetworkCovariance:
    """The covariance of the errors left after a 7-dof similarity fit of the estimate onto a reference over
    `cameras` (default all), to first order: δ ↦ (I − G (Gᵀ M G)⁻¹ Gᵀ M) δ, G the similarity directions at the
    centres of `T_world_cam` (the frame of `cov`), M the least-squares metric of `camnet.vision.bp.align_similarity`
    (centres in units of the scene scale, rotations in rad; the focal length is not moved by a similarity). This is
    the gauge of `camnet sim graph`'s scores (camnet/sim/graph.py)."""
    cams = sorted(cov.index) if cameras is None else sorted(cameras)
    C = np.stack([T_world_cam[c][:3, 3] for c in cams])
    Ls = float(np.sqrt(np.mean(np.sum((C - C.mean(axis=0)) ** 2, axis=1))))
    rows = np.concatenate([cov.index[c] for c in cams])
    sub = cov.cov[np.ix_(rows, rows)]
    n = len(rows)
    G = np.zeros((n, 7))
    w = np.zeros(n)
    off = 0
    for k, c in enumerate(cams):
        G[off:off + 3, 0:3] = np.eye(3)
        G[off:off + 3, 3:6] = -so3.hat(C[k])
        G[off:off + 3, 6] = C[k]
        G[off + 3:off + 6, 3:6] = np.eye(3)
        w[off:off + 3] = 1.0 / Ls**2
        w[off + 3:off + 6] = 1.0
        off += len(cov.index[c])
    P = np.eye(n) - G @ np.linalg.solve(G.T @ (G * w[:, None]), (G * w[:, None]).T)
    out = P @ sub @ P.T
    index, o = {}, 0
    for c in cams:
        index[c] = np.arange(o, o + len(cov.index[c]))
        o += len(cov.index[c])
    return NetworkCovariance(0.5 * (out + out.T), index, {c: cov.names[c] for c in cams},
                             f"7-dof similarity fit over cameras {cams}", cov.sigma_px)


# --------------------------------------------------------------------------------------------------------------
# images → calibration


@dataclass
class FeatureSolveResult:
    solution: NetworkSolution
    ids: list[str]  # camera id of each index
    pairs: list[PairMatches]
    tracks: PointTracks
    timings_s: dict[str, float]


def solve_images(images: list[np.ndarray], priors: list[CameraPrior], *, pairs: list[tuple[int, int]] | None = None,
                 ids: list[str] | None = None, options: FeatureSolveOptions | None = None,
                 features: list | None = None) -> FeatureSolveResult:
    """Features, matching along `pairs` (default: every pair), tracks and `solve_network` (module docstring)."""
    from camnet.vision.digest import extract_features

    opt = options or FeatureSolveOptions()
    n = len(images) if features is None else len(features)
    if len(priors) != n:
        raise InputError(f"feature solve: {n} images but {len(priors)} camera priors")
    ids = ids or [str(k) for k in range(n)]
    t0 = time.perf_counter()
    feats = features if features is not None else [extract_features(im) for im in images]
    t1 = time.perf_counter()
    todo = pairs if pairs is not None else [(a, b) for a in range(n) for b in range(a + 1, n)]
    matched = [pm for a, b in todo if len((pm := match_pair(feats[a], feats[b], a, b, opt)).idx_a)]
    t2 = time.perf_counter()
    tracks = build_tracks([len(f) for f in feats], matched, [f.xy_px for f in feats], min_views=opt.min_track_views)
    sol = solve_network(tracks, dict(enumerate(priors)), options=opt)
    t3 = time.perf_counter()
    return FeatureSolveResult(sol, ids, matched, tracks,
                              {"features": t1 - t0, "matching": t2 - t1, "solve": t3 - t2, "total": t3 - t0,
                               **{f"solve_{k}": v for k, v in sol.timings_s.items()}})


def feature_calibration(result: FeatureSolveResult, *, scale_by: tuple[str, str, float] | None = None,
                        scale_source: str = "--scale-by") -> tuple[Calibration, dict[str, PinholeCamera], str]:
    """The camnet calibration of a feature solve: world = the lowest registered camera id's frame; scale from
    `scale_by` (camera a, camera b, their centres' distance in metres), else the distance from the reference to
    the next registered camera is 1 (unit stated in the summary). Returns (calibration, intrinsics, scale rule)."""
    sol = result.solution
    names = {k: result.ids[k] for k in sol.T_world_cam}
    ref_k = min(names, key=lambda k: sorted_ids(names.values()).index(names[k]))
    T_ref_world = np.linalg.inv(sol.T_world_cam[ref_k])
    T = {names[k]: T_ref_world @ Tk for k, Tk in sol.T_world_cam.items()}
    if scale_by is not None:
        a, b, d_m = scale_by
        for c in (a, b):
            if c not in T:
                raise InputError(f"--scale-by names camera {c!r}, which is not registered "
                                 f"(registered: {', '.join(sorted_ids(T))})", where="--scale-by")
        if not d_m > 0:
            raise InputError(f"--scale-by distance must be > 0 m, found {d_m}", where="--scale-by")
        d = float(np.linalg.norm(T[a][:3, 3] - T[b][:3, 3]))
        if not d > 0:
            raise CalibrationError(f"cameras {a} and {b} have the same centre; they cannot fix the scale")
        scale = d_m / d
        rule = f"|C_{a} - C_{b}| = {d_m:g} m ({scale_source})"
        pair = (a, b)
    else:
        ids = sorted_ids(T)
        scale = 1.0 / max(float(np.linalg.norm(T[ids[1]][:3, 3])), 1e-300)
        rule = f"unit length = |C_{ids[0]} - C_{ids[1]}| (no metric scale given)"
        pair = (ids[0], ids[1])
    k_of = {v: k for k, v in names.items()}
    cov, cov_note = None, "no information matrix"
    if sol.info is not None:
        try:
            cov = network_covariance(sol, ref_k, (k_of[pair[0]], k_of[pair[1]]), scale=scale)
        except CalibrationError as e:
            cov_note = str(e)
    cams = {}
    for k in names:
        extra: dict = {"f_px": sol.cameras[k].fx}
        pose_cov = None
        if cov is not None:
            pose_cov = cov.block(k)[0:6, 0:6]
            extra["sigma"] = {n: v for n, v in cov.sigma(k).items() if n not in ("centre", "rotation_deg")}
        cams[names[k]] = CameraPose(T[names[k]][:3, :3].copy(), scale * T[names[k]][:3, 3], pose_cov, extra)
    ref = names[ref_k]
    unc = {result.ids[k]: why for k, why in sol.unregistered.items()} or None
    summary = {"method": "central feature solve", "scale": rule, "mean_reprojection_px": sol.mean_px,
               "rms_reprojection_px": sol.rms_px, "sightings": sol.n_sightings, "points": len(sol.point_ids)}
    if cov is not None:
        summary["covariance_gauge"] = (f"camera {ref}'s pose fixed (world = its frame), |C_{pair[0]} - C_{pair[1]}| "
                                       "fixed; structure marginalised")
        summary["covariance_sigma_px"] = sol.info_sigma_px
    else:
        summary["covariance"] = f"not given: {cov_note}"
    cal = Calibration(ref, math.nan, cams, unc, summary)
    intr = {names[k]: c for k, c in sol.cameras.items()}
    return cal, intr, rule


def camera_id_of(path) -> str:
    """A camera id from an image file name: its stem's trailing integer (view_07.png → "7", as `camnet sim
    scene` names them), else the stem."""
    import re
    from pathlib import Path

    stem = Path(path).stem
    m = re.search(r"(\d+)$", stem)
    return str(int(m.group(1))) if m else stem


def parse_scale_by(text: str) -> tuple[str, str, float]:
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) != 3:
        raise InputError(f"expected CAMERA_A,CAMERA_B,METRES, found {text!r}", where="--scale-by")
    try:
        d = float(parts[2])
    except ValueError:
        raise InputError(f"the distance must be a number of metres, found {parts[2]!r}", where="--scale-by") from None
    return parts[0], parts[1], d


def run_feature_solve(images: list, output, *, intrinsics=None, fov_deg: float = 60.0, estimate_focal: bool = False,
                      scale_by: str | None = None, scale_from=None) -> str:
    """`camnet calibrate solve --features IMAGES...`: read the images, solve, write the calibration and the
    estimated intrinsics (`<output stem>.intrinsics.json`); returns the report."""
    from pathlib import Path

    import cv2

    from camnet.calib.formats import read_calibration, read_intrinsics, write_calibration, write_intrinsics

    if len(images) < 3:
        raise InputError(f"--features needs at least 3 images, found {len(images)}", where="--features")
    if not 0.0 < fov_deg < 180.0:
        raise InputError(f"--fov-deg must be in (0, 180), found {fov_deg}", where="--fov-deg")
    if scale_by is not None and scale_from is not None:
        raise InputError("give --scale-by or --scale-from, not both", where="--scale-by")
    ids = [camera_id_of(p) for p in images]
    if len(set(ids)) != len(ids):
        raise InputError(f"two images give the same camera id: {ids}", where="--features")
    ims = []
    for p in images:
        if not Path(p).is_file():
            raise InputError("image file not found", where=str(p))
        im = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        if im is None:
            raise InputError("not an image OpenCV can read", where=str(p))
        ims.append(im)
    known = read_intrinsics(intrinsics) if intrinsics is not None else {}
    priors = []
    for cid, im in zip(ids, ims, strict=True):
        h, w = im.shape
        cam = known.get(cid)
        if intrinsics is not None and cam is None:
            raise InputError(f"camera {cid} (from its image name) has no intrinsics", where=str(intrinsics))
        if cam is not None and (cam.width, cam.height) != (w, h):
            raise InputError(f"camera {cid}: intrinsics are for {cam.width}x{cam.height}, its image is {w}x{h}",
                             where=str(intrinsics))
        if cam is None:
            priors.append(CameraPrior.from_fov(w, h, fov_deg))
        elif estimate_focal:
            priors.append(CameraPrior.from_fov(w, h, fov_deg, principal_point_px=(cam.cx, cam.cy),
                                               dist=tuple(cam.dist)))
        else:
            priors.append(CameraPrior.known(cam))
    res = solve_images(ims, priors, ids=ids)
    rule = parse_scale_by(scale_by) if scale_by is not None else None
    if scale_from is not None:
        truth = read_calibration(scale_from)
        reg = sorted_ids(res.ids[k] for k in res.solution.T_world_cam)
        a, b = reg[0], reg[1]
        for c in (a, b):
            if c not in truth.cameras:
                raise InputError(f"camera {c} is not in the file", where=str(scale_from))
        rule = (a, b, float(np.linalg.norm(truth.cameras[a].t_world_camera - truth.cameras[b].t_world_camera)))
    cal, intr, scale_rule = feature_calibration(res, scale_by=rule, scale_source="--scale-from the truth"
                                                if scale_from is not None else "--scale-by")
    out = Path(output)
    write_calibration(out, cal)
    intr_path = out.with_name(out.stem + ".intrinsics.json")
    write_intrinsics(intr_path, intr)
    sol = res.solution
    lines = [f"feature solve: {len(res.ids)} images, {len(res.pairs)} pairs matched, {len(sol.point_ids)} points, "
             f"{sol.n_sightings} sightings; {len(sol.T_world_cam)} cameras registered",
             f"reprojection: mean {sol.mean_px:.3f} px, RMS {sol.rms_px:.3f} px; scale: {scale_rule}"]
    if "covariance_gauge" in cal.summary:
        lines.append(f"1-σ (σ̂ {sol.info_sigma_px:.3f} px; gauge: {cal.summary['covariance_gauge']}):")
    else:
        lines.append(f"covariance {cal.summary['covariance']}")
    for cid in sorted_ids(intr):
        sg = (cal.cameras[cid].extra or {}).get("sigma")
        if sg is None:
            lines.append(f"  camera {cid}: f {intr[cid].fx:.1f} px")
            continue
        c_sig = math.sqrt(sum(sg[n] ** 2 for n in ("cx_m", "cy_m", "cz_m")))
        r_sig = math.degrees(math.sqrt(sum(sg[n] ** 2 for n in ("rx_rad", "ry_rad", "rz_rad"))))
        f_sig = f" ± {sg['f_px']:.1f}" if "f_px" in sg else " (held)"
        lines.append(f"  camera {cid}: f {intr[cid].fx:.1f}{f_sig} px, centre ± {c_sig:.4f}, rotation ± "
                     f"{r_sig:.3f}°")
    for cid, why in (cal.uncalibrated or {}).items():
        lines.append(f"  camera {cid}: not registered ({why})")
    t = res.timings_s
    lines.append(f"time: features {t['features']:.1f} s, matching {t['matching']:.1f} s, solve {t['solve']:.1f} s")
    lines.append(f"wrote {out} and {intr_path}")
    return "\n".join(lines)


__all__ = ["FeatureSolveOptions", "FeatureSolveResult", "NetworkCovariance", "NetworkSolution", "PairMatches",
           "aligned_covariance", "build_tracks", "camera_id_of", "feature_calibration", "match_pair",
           "network_covariance", "run_feature_solve", "solve_images", "solve_network"]
