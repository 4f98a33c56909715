"""Per-node cluster calibration from scene-point tracks: poses and focal lengths of a node and its vision-graph
neighbours, with their joint information matrix (the structure marginalised), as `ClusterEstimate`.

Follows 001_a1a2ebdf638b6390.txt (Devarajan, Cheng, Radke): a cluster is ≥ 3 cameras with a *nucleus* of ≥ 8
points seen by all of them; it is initialised, then refined by a robust bundle adjustment over every member's
θ_k = (ω_k, C_k, f_k) and the cluster's points; the covariance of the camera parameters comes from the adjustment
with the structure marginalised.

Initialisation. Two starts are implemented:

* ``"incremental"`` (the default): the owner and the neighbour sharing most points with it are posed from the
  fundamental matrix (OpenCV USAC/MAGSAC, no focal length needed for the inlier test) turned into an essential
  matrix with the focal guesses (or from an essential matrix directly when both intrinsics are known), the others
  are resected one by one (SQPnP in RANSAC, `camnet.geometry.resection`) with their focal length refined on the
  spot, and each registration is followed by a short robust adjustment.
* ``"factorisation"``: the paper's start — Sturm–Triggs projective factorisation of the nucleus (Hartley-normalised
  images, alternating projective depths and the rank-4 SVD), metric upgrade by the absolute dual quadric (zero
  skew, unit aspect ratio, known principal point; Pollefeys et al.'s weighted linear equations), then triangulation
  of the points outside the nucleus seen by ≥ 2 cameras.

The incremental start is the default because it is robust where the factorisation is not: RANSAC rejects wrong
matches before anything is fitted, whereas one wrong nucleus track corrupts the SVD of every camera; it never needs
the linear self-calibration, which is ill-conditioned when the cameras' optical axes nearly meet in one point (the
usual case for a cluster looking at one scene, and a critical motion for focal-length self-calibration); and it
uses every track, not only the nucleus. Measured (tests/bench/bench_cluster_features.py, 5 % outlier tracks): the
incremental start ends within 0.33 % of the scene size in camera centre, the factorisation start 6–33 % off. The
factorisation is kept (and tested) as the paper's method and as a second opinion on clean tracks.

Adjustment. Levenberg–Marquardt with the points' 3×3 blocks eliminated by the Schur complement (the shape of
camnet/calib/bundle.py's wand adjuster), an analytic Jacobian, IRLS weights of SciPy's robust losses and
Marquardt's scale-invariant damping. Not `scipy.optimize.least_squares`: on a sparse Jacobian its trust region is
solved inexactly by LSMR, and in the long, curved valley that unknown focal lengths make (optical axes that nearly
meet), it stalled — 3 cameras, 400 points, focal guesses 25 % off: stopped on `xtol` at cost 6.4e4 where the
exact solution is at 1.8e2 — while its exact (dense) solver reached the minimum but took about 40 s on that
cluster. Each LM step here solves the reduced camera system exactly (a 6-camera, 2000-point cluster, start
included, takes 2–4 s on one core). Residuals are distorted-pixel reprojection errors; the projection is the OpenCV
model of docs/conventions.md with fx = f, fy = f · (fy/fx of the prior) (square pixels for an unknown camera).
Optional unknowns per unknown-intrinsics camera: the principal point and k1 (off by default: with a few cameras
the principal point trades against the rotations — 10 px is 0.8° at f = 700 px — and k1 is usually known or
small). The owner's pose is held at the origin during the solve (six of the seven gauge freedoms; Marquardt's
damping takes care of the seventh, the scale), which is set afterwards. Defaults and why:

* loss "huber" with its knee at 2 σ̂ (σ̂ the image noise estimated from the residuals' median, corrected for the
  degrees of freedom the fit absorbs, re-estimated between rounds): quadratic for the inliers, so the covariance
  stays the Gaussian one, linear for outliers;
* after the robust rounds, sightings beyond 4 σ̂ (a 2-D Gaussian exceeds that with probability 3e-4) are dropped
  and the last round runs on the rest;
* a point enters the adjustment when ≥ 2 cameras see it (as the paper triangulates non-nucleus points).

Gauge and information. The returned frame: the owner at the origin with identity rotation (ω = 0, C = 0), the scale
such that the RMS distance of the other centres from the owner is 1 (``GAUGE``). `info` is the Gauss–Newton
information of all 7m camera parameters, J_cᵀWJ_c − J_cᵀWJ_p (J_pᵀWJ_p)⁻¹ J_pᵀWJ_c (3×3 point blocks, robust
weights W) divided by σ̂² (σ̂ from the weighted residuals and the degrees of freedom), with the principal point and k1
marginalised as well when they were estimated. It is left *singular along the 7 similarity directions*
(`gauge_basis`), which is what an information-form fusion needs: a cluster says nothing about the frame. Its
marginal onto a subset S of cameras is then a Schur complement with an invertible remainder whenever |S| ≥ 2;
`gauge_fixed_covariance` gives the covariance in the stated gauge (owner fixed, scale fixed), and `marginal_info`
the information of a subset. A known focal length is not estimated; its information is set to 1 / (1e-6 f)² so the
matrix stays finite and the value pinned (``ClusterOptions.known_f_rel_sigma``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
from scipy.optimize import least_squares

from camnet.errors import CalibrationError
from camnet.geometry import se3, so3
from camnet.geometry.camera import PinholeCamera
from camnet.geometry.resection import resect
from camnet.vision.cluster_types import THETA_DIM, ClusterEstimate, PointTracks

GAUGE = "owner-origin-identity, rms-centre-distance=1, info singular along 7 similarity directions"

_NCOL = 10  # per-camera Jacobian columns: ω (3), C (3), f, cx, cy, k1
_COL_F, _COL_PP, _COL_K1 = 6, slice(7, 9), 9


@dataclass(frozen=True)
class CameraPrior:
    """What is known about a camera before the cluster solve.

    With `camera` set, its intrinsics and distortion are used as given (nothing about them is estimated).
    Without it the focal length is unknown and starts at `f_guess_px` (default: the image width, a ~53° horizontal
    field of view), the principal point at `principal_point_px` (default: the image centre) and the distortion at
    `dist` (default none); pixels are square."""

    width: int
    height: int
    camera: PinholeCamera | None = None
    f_guess_px: float | None = None
    principal_point_px: tuple[float, float] | None = None
    dist: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    @classmethod
    def known(cls, camera: PinholeCamera) -> CameraPrior:
        return cls(camera.width, camera.height, camera=camera)

    @classmethod
    def from_fov(cls, width: int, height: int, hfov_deg: float, **kw) -> CameraPrior:
        """Unknown focal length, guessed from a horizontal field of view."""
        if not 0.0 < hfov_deg < 180.0:
            raise CalibrationError(f"camera prior: horizontal field of view must be in (0, 180) deg, got {hfov_deg}")
        return cls(width, height, f_guess_px=0.5 * width / math.tan(math.radians(hfov_deg) / 2.0), **kw)

    @property
    def f_known(self) -> bool:
        return self.camera is not None

    def start_camera(self) -> PinholeCamera:
        """The intrinsics the solve starts from (the given ones when known)."""
        if self.camera is not None:
            return self.camera
        f = float(self.f_guess_px) if self.f_guess_px is not None else float(self.width)
        if not f > 0.0:
            raise CalibrationError(f"camera prior: focal guess must be > 0 px, got {f}")
        cx, cy = self.principal_point_px or ((self.width - 1) / 2.0, (self.height - 1) / 2.0)
        return PinholeCamera(self.width, self.height, f, f, float(cx), float(cy), tuple(float(d) for d in self.dist))


@dataclass(frozen=True)
class ClusterOptions:
    init: str = "incremental"  # or "factorisation" (module docstring)
    loss: str = "huber"  # or "cauchy", "soft_l1", "linear"
    loss_knee_sigma: float = 2.0  # the loss's knee, in robust σ̂ of the residuals
    outlier_sigma: float = 4.0  # sightings beyond this many σ̂ are dropped before the last round
    refine_principal_point: bool = False
    refine_k1: bool = False
    min_cameras: int = 3
    min_nucleus: int = 8
    min_views: int = 2
    ransac_px: float = 2.0  # epipolar / resection inlier threshold once focal lengths are settled
    sigma_px: float | None = None  # image noise; None: estimated from the residuals
    known_f_rel_sigma: float = 1e-6  # a known focal length's pinning in `info` (σ_f = this × f)
    max_iterations: int = 50  # Levenberg–Marquardt iterations per adjustment round


@dataclass(frozen=True)
class ClusterSolution:
    """Everything the solve found; `estimate` is what the belief propagation consumes."""

    estimate: ClusterEstimate
    cameras: dict[int, PinholeCamera]  # final intrinsics (refined f, principal point, k1 where asked)
    T_world_cam: dict[int, np.ndarray]  # (4, 4), world = the cluster frame
    point_ids: np.ndarray  # (p,) the track point id of each row of estimate.points_world
    inlier: np.ndarray  # (len(tracks),) bool: sighting used in the final adjustment
    nucleus: np.ndarray  # point ids seen by every camera
    sigma_px: float  # σ̂ the information is scaled by
    timings_s: dict[str, float] = field(default_factory=dict)


# --------------------------------------------------------------------------------------------------------------
# public entry points


def calibrate_cluster(tracks: PointTracks, cameras: dict[int, CameraPrior], owner: int, *,
                      options: ClusterOptions | None = None) -> ClusterEstimate:
    """Calibrate the cluster `cameras` (the owner and its neighbours) from `tracks` (sightings by cameras outside
    `cameras` are ignored). Raises CalibrationError when the cluster is too small, has too small a nucleus, or a
    camera cannot be registered."""
    return solve_cluster(tracks, cameras, owner, options=options).estimate


def nucleus(tracks: PointTracks, cameras: list[int] | tuple[int, ...]) -> np.ndarray:
    """Point ids seen by every camera in `cameras` (sorted)."""
    ids = None
    for c in cameras:
        s = np.unique(tracks.point[tracks.cam == c])
        ids = s if ids is None else np.intersect1d(ids, s, assume_unique=True)
    return np.zeros(0, dtype=np.int64) if ids is None else ids


def solve_cluster(tracks: PointTracks, cameras: dict[int, CameraPrior], owner: int, *,
                  options: ClusterOptions | None = None) -> ClusterSolution:
    """`calibrate_cluster` with the details: intrinsics, poses, point ids, inlier sightings, σ̂, timings."""
    opt = options or ClusterOptions()
    t0 = time.perf_counter()
    prob = _Problem.build(tracks, cameras, owner, opt)
    nuc = nucleus(tracks, prob.cam_ids)
    if len(nuc) < opt.min_nucleus:
        raise CalibrationError(f"cluster of {owner}: nucleus of {len(nuc)} points seen by all {prob.m} cameras "
                               f"{prob.cam_ids.tolist()}, at least {opt.min_nucleus} needed")
    if opt.init == "incremental":
        state, use = _init_incremental(prob, opt)
    elif opt.init == "factorisation":
        state, use = _init_factorisation(prob, opt, nuc)
    else:
        raise CalibrationError(f"cluster options: init must be 'incremental' or 'factorisation', got {opt.init!r}")
    t_init = time.perf_counter()
    state, use, sigma = _refine(prob, opt, state, use)
    state = _normalise_gauge(prob, state, use)
    info, sigma = _information(prob, opt, state, use, sigma)
    t_ba = time.perf_counter()

    pts_used = np.unique(prob.pt[use])
    e = _residuals(prob, state, use)
    rms = float(np.sqrt(np.mean(np.sum(e * e, axis=1)))) if len(e) else float("nan")
    theta = np.column_stack([state.omega, state.C, state.f])
    est = ClusterEstimate(owner=owner, cameras=tuple(int(c) for c in prob.cam_ids), theta=theta, info=info,
                          points_world=state.X[pts_used], rms_px=rms, gauge=GAUGE)
    inlier = np.zeros(len(tracks), dtype=bool)
    inlier[prob.rows[use]] = True
    cams = {}
    T = {}
    for k, c in enumerate(prob.cam_ids):
        base = prob.start[k]
        dist = (float(state.k1[k]), *base.dist[1:])
        fx = float(state.f[k])
        cams[int(c)] = PinholeCamera(base.width, base.height, fx, fx * prob.aspect[k], float(state.cx[k]),
                                     float(state.cy[k]), dist)
        R = so3.exp(state.omega[k])
        T[int(c)] = se3.make(R.T, state.C[k])
    return ClusterSolution(est, cams, T, prob.point_ids[pts_used], inlier, nuc, sigma,
                           {"init": t_init - t0, "adjust": t_ba - t_init, "total": t_ba - t0})


# --------------------------------------------------------------------------------------------------------------
# gauge helpers for the belief propagation


def gauge_basis(theta: np.ndarray) -> np.ndarray:
    """(7m, 7) the infinitesimal similarities of the cluster frame at `theta` (m, 7): columns translation x, y, z,
    rotation x, y, z, scale. `info @ gauge_basis(theta) ≈ 0` for a cluster's information."""
    theta = np.asarray(theta, dtype=float)
    m = len(theta)
    N = np.zeros((THETA_DIM * m, 7))
    for k in range(m):
        w, C = theta[k, :3], theta[k, 3:6]
        R = so3.exp(w)
        r = THETA_DIM * k
        # X' = X + δt + δφ × X + δs X; C moves with it, R_cam_world' = R exp(−δφ^) = exp(−(R δφ)^) R
        N[r + 3:r + 6, 0:3] = np.eye(3)
        N[r + 3:r + 6, 3:6] = -so3.hat(C)
        N[r + 3:r + 6, 6] = C
        N[r:r + 3, 3:6] = -so3.left_jacobian_inv(w) @ R
    return N


def gauge_fixed_covariance(estimate: ClusterEstimate) -> np.ndarray:
    """(7m, 7m) covariance of θ in the estimate's gauge (owner's ω and C fixed at 0, RMS distance of the other
    centres from the owner fixed at 1): the constrained inverse [[Λ, Aᵀ], [A, 0]]⁻¹ top-left block, A the 7
    gauge constraints' Jacobian."""
    m = len(estimate.cameras)
    n = THETA_DIM * m
    o = estimate.index(estimate.owner)
    A = np.zeros((7, n))
    A[0:6, THETA_DIM * o:THETA_DIM * o + 6] = np.eye(6)
    others = [k for k in range(m) if k != o]
    for k in others:
        A[6, THETA_DIM * k + 3:THETA_DIM * k + 6] = estimate.theta[k, 3:6] / len(others)
    L = estimate.info
    s = max(float(np.max(np.abs(np.diag(L)))), 1e-300)
    K = np.block([[L / s, A.T], [A, np.zeros((7, 7))]])
    return np.linalg.inv(K)[:n, :n] / s


def marginal_info(estimate: ClusterEstimate, cameras: list[int] | tuple[int, ...]) -> np.ndarray:
    """Information of the θ of `cameras` alone (the others marginalised by the Schur complement; a pseudo-inverse
    of the remainder, which is singular along the gauge when fewer than 2 cameras are kept)."""
    keep = np.concatenate([np.arange(THETA_DIM) + THETA_DIM * estimate.index(c) for c in cameras])
    rest = np.setdiff1d(np.arange(len(estimate.info)), keep)
    L = estimate.info
    if len(rest) == 0:
        return L[np.ix_(keep, keep)].copy()
    Lrr = L[np.ix_(rest, rest)]
    Lkr = L[np.ix_(keep, rest)]
    out = L[np.ix_(keep, keep)] - Lkr @ np.linalg.pinv(Lrr, hermitian=True) @ Lkr.T
    return 0.5 * (out + out.T)


# --------------------------------------------------------------------------------------------------------------
# the problem and its model


@dataclass
class _State:
    omega: np.ndarray  # (m, 3) rotation vectors of R_cam_world
    C: np.ndarray  # (m, 3) centres
    f: np.ndarray  # (m,) fx in px
    cx: np.ndarray
    cy: np.ndarray
    k1: np.ndarray
    X: np.ndarray  # (p, 3)

    def copy(self) -> _State:
        return _State(*(a.copy() for a in (self.omega, self.C, self.f, self.cx, self.cy, self.k1, self.X)))

    def T_cam_world(self, k: int) -> np.ndarray:
        R = so3.exp(self.omega[k])
        return se3.make(R, -R @ self.C[k])


@dataclass
class _Problem:
    owner_k: int
    cam_ids: np.ndarray  # (m,) sorted camera ids
    start: list[PinholeCamera]  # starting intrinsics per camera
    f_free: np.ndarray  # (m,) bool
    aspect: np.ndarray  # (m,) fy / fx
    dist: np.ndarray  # (m, 5)
    point_ids: np.ndarray  # (p,) track id of each point index
    rows: np.ndarray  # (n,) row of the input tracks of each sighting
    cam: np.ndarray  # (n,) camera index
    pt: np.ndarray  # (n,) point index
    uv: np.ndarray  # (n, 2)
    xy: np.ndarray  # (n, 2) undistorted normalised coordinates with the starting intrinsics

    @property
    def m(self) -> int:
        return len(self.cam_ids)

    @property
    def p(self) -> int:
        return len(self.point_ids)

    @classmethod
    def build(cls, tracks: PointTracks, cameras: dict[int, CameraPrior], owner: int, opt: ClusterOptions):
        ids = np.array(sorted(int(c) for c in cameras), dtype=np.int64)
        id_list = ids.tolist()
        if owner not in cameras:
            raise CalibrationError(f"cluster of {owner}: the owner has no camera prior (priors for {id_list})")
        seen = set(np.unique(tracks.cam).tolist())
        unseen = [int(c) for c in ids if c not in seen]
        if unseen:
            raise CalibrationError(f"cluster of {owner}: cameras {unseen} have no sightings in the tracks")
        if len(ids) < max(opt.min_cameras, 3):
            raise CalibrationError(f"cluster of {owner}: {len(ids)} cameras {id_list}, at least "
                                   f"{max(opt.min_cameras, 3)} needed")
        rows = np.flatnonzero(np.isin(tracks.cam, ids))
        cam = np.searchsorted(ids, tracks.cam[rows])
        key = cam.astype(np.int64) * (int(tracks.point.max(initial=0)) + 1) + tracks.point[rows]
        if len(np.unique(key)) != len(key):
            raise CalibrationError(f"cluster of {owner}: a camera sees the same point twice in the tracks")
        point_ids, pt = np.unique(tracks.point[rows], return_inverse=True)
        start = [cameras[int(c)].start_camera() for c in ids]
        for c, s in zip(ids, start, strict=True):
            if not (s.fx > 0 and s.fy > 0):
                raise CalibrationError(f"cluster of {owner}: camera {c} has a non-positive focal length")
        uv = np.asarray(tracks.uv[rows], dtype=float)
        xy = np.empty_like(uv)
        for k, s in enumerate(start):
            sel = cam == k
            xy[sel] = s.undistort_pixels(uv[sel])
        return cls(int(np.searchsorted(ids, owner)), ids, start,
                   np.array([not cameras[int(c)].f_known for c in ids]),
                   np.array([s.fy / s.fx for s in start]), np.array([s.dist for s in start], dtype=float),
                   point_ids, rows, cam, pt, uv, xy)

    def initial_state(self) -> _State:
        m = self.m
        return _State(np.zeros((m, 3)), np.zeros((m, 3)), np.array([s.fx for s in self.start]),
                      np.array([s.cx for s in self.start]), np.array([s.cy for s in self.start]),
                      self.dist[:, 0].copy(), np.zeros((self.p, 3)))


def _project(prob: _Problem, s: _State, use: np.ndarray, jac: bool):
    """Pixels of the sightings `use` (index array) and, with `jac`, d(u,v)/d(camera's 10 columns) (n, 2, 10) and
    d(u,v)/dX (n, 2, 3)."""
    cam, pt = prob.cam[use], prob.pt[use]
    R = so3.exp(s.omega)
    Rr = R[cam]
    Xc = np.einsum("nij,nj->ni", Rr, s.X[pt] - s.C[cam])
    z = np.maximum(Xc[:, 2], 1e-9)  # behind the camera: a huge residual the robust loss caps
    x, y = Xc[:, 0] / z, Xc[:, 1] / z
    k1 = s.k1[cam]
    _, k2, p1, p2, k3 = prob.dist[cam].T
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    ay = prob.aspect[cam]
    fx = s.f[cam]
    fy = fx * ay
    uv = np.stack([fx * xd + s.cx[cam], fy * yd + s.cy[cam]], axis=1)
    if not jac:
        return uv
    n = len(use)
    dr = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
    Jd = np.empty((n, 2, 2))
    Jd[:, 0, 0] = radial + 2.0 * x * x * dr + 2.0 * p1 * y + 6.0 * p2 * x
    Jd[:, 0, 1] = 2.0 * x * y * dr + 2.0 * p1 * x + 2.0 * p2 * y
    Jd[:, 1, 0] = Jd[:, 0, 1]
    Jd[:, 1, 1] = radial + 2.0 * y * y * dr + 6.0 * p1 * y + 2.0 * p2 * x
    Jd[:, 0] *= fx[:, None]
    Jd[:, 1] *= fy[:, None]
    iz = 1.0 / z
    dxy = np.zeros((n, 2, 3))
    dxy[:, 0, 0] = iz
    dxy[:, 1, 1] = iz
    dxy[:, 0, 2] = -x * iz
    dxy[:, 1, 2] = -y * iz
    A = Jd @ dxy  # d(u,v)/dXc
    Jp = A @ Rr
    Jl = np.stack([so3.left_jacobian(w) for w in s.omega])
    Jc = np.empty((n, 2, _NCOL))
    Jc[:, :, 0:3] = -(A @ so3.hat(Xc)) @ Jl[cam]  # d(R v)/dω = −(R v)^ J_l(ω)
    Jc[:, :, 3:6] = -Jp
    Jc[:, 0, _COL_F] = xd
    Jc[:, 1, _COL_F] = ay * yd
    Jc[:, :, 7:9] = 0.0
    Jc[:, 0, 7] = 1.0
    Jc[:, 1, 8] = 1.0
    Jc[:, 0, _COL_K1] = fx * x * r2
    Jc[:, 1, _COL_K1] = fy * y * r2
    return uv, Jc, Jp


def _residuals(prob: _Problem, s: _State, use: np.ndarray) -> np.ndarray:
    return _project(prob, s, use, False) - prob.uv[use]


def _robust_sigma(e: np.ndarray) -> float:
    """Spread of the per-axis residuals from the median of |e| (robust to a minority of outliers)."""
    if len(e) == 0:
        return 1.0
    return float(max(1.4826 * np.median(np.abs(e)), 1e-3))


# --------------------------------------------------------------------------------------------------------------
# bundle adjustment


def _camera_columns(prob: _Problem, opt: ClusterOptions, free_cams: np.ndarray, fix_owner: bool,
                    f_free: np.ndarray | None = None) -> np.ndarray:
    """(m, 10) index of each camera column into the unknown vector, −1 where not estimated."""
    f_free = prob.f_free if f_free is None else f_free
    cols = np.full((prob.m, _NCOL), -1, dtype=np.int64)
    nxt = 0
    for k in range(prob.m):
        if not free_cams[k]:
            continue
        want = np.zeros(_NCOL, dtype=bool)
        if not (fix_owner and k == prob.owner_k):
            want[0:6] = True
        if f_free[k]:
            want[_COL_F] = True
            want[_COL_PP] = opt.refine_principal_point
            want[_COL_K1] = opt.refine_k1
        idx = np.flatnonzero(want)
        cols[k, idx] = nxt + np.arange(len(idx))
        nxt += len(idx)
    return cols


def levenberg_marquardt(s, total, linearise, solve, max_iterations: int, rel_tol: float):
    """Marquardt's loop of the cluster's and the network's adjustments: `linearise(s)` the system at state s,
    `solve(system, s, lam)` the trial state of damping lam (None when the damped system is not positive definite),
    `total(state)` the cost. Multiplicative damping (scale invariant): ×10 on a failed or rejected step, ÷3 (down to
    1e-9) on an accepted one; it stops when ten tries at one linearisation find no decrease, or the relative decrease
    falls below rel_tol."""
    cost = total(s)
    lam = 1e-3
    for _ in range(max_iterations):
        system = linearise(s)
        improved = False
        for _ in range(10):
            trial = solve(system, s, lam)
            if trial is None:
                lam *= 10.0
                continue
            new_cost = total(trial)
            if new_cost < cost:
                rel = (cost - new_cost) / max(cost, 1e-300)
                s, cost, improved = trial, new_cost, True
                lam = max(lam / 3.0, 1e-9)
                break
            lam *= 10.0
        if not improved or rel < rel_tol:
            break
    return s


def _adjust(prob: _Problem, opt: ClusterOptions, s: _State, use: np.ndarray, free_cams: np.ndarray,
            loss_scale_px: float, max_iterations: int, f_free_ok: bool = True, rel_tol: float = 1e-10) -> _State:
    """Robust Levenberg–Marquardt on the cameras `free_cams` (the owner's pose fixed) and the points seen in
    `use`: IRLS weights of the loss, the points' 3×3 blocks eliminated by the Schur complement so each step solves
    the (exact) reduced camera system."""
    f_free = prob.f_free & f_free_ok
    cols = _camera_columns(prob, opt, free_cams, fix_owner=True, f_free=f_free)
    c = loss_scale_px

    def solve(ne: _Normal, st: _State, lam: float) -> _State | None:
        step = _lm_step(ne, lam)
        return None if step is None else _apply_step(prob, st, cols, ne.pts, *step)

    return levenberg_marquardt(s, lambda st: _robust_cost(_residuals(prob, st, use), opt.loss, c),
                               lambda st: _normal_equations(prob, st, use, cols, opt.loss, c), solve,
                               max_iterations, rel_tol)


@dataclass
class _Normal:
    U: np.ndarray  # (nc, nc) camera block of JᵀWJ
    V: np.ndarray  # (q, 3, 3) point blocks (points `pts`)
    Wp: np.ndarray  # (q, nc, 3) camera–point blocks
    gc: np.ndarray  # (nc,) −JᵀWe, cameras
    gp: np.ndarray  # (q, 3) points
    pts: np.ndarray  # (q,) point indices
    e: np.ndarray  # (n, 2) residuals
    w: np.ndarray  # (n, 2) IRLS weights


def _normal_equations(prob: _Problem, s: _State, use: np.ndarray, cols: np.ndarray, loss: str, c: float) -> _Normal:
    """Gauss–Newton blocks with IRLS weights. A sighting touches its camera's 10 columns and its point's 3, and a
    camera sees a point once, so the camera–point blocks are assigned, not summed."""
    uv, Jc, Jp = _project(prob, s, use, True)
    e = uv - prob.uv[use]
    w = _loss_weights(e, loss, c)
    m = prob.m
    cam = prob.cam[use]
    free = np.flatnonzero(cols.ravel() >= 0)  # full index k·10 + j of each unknown, in unknown order
    free = free[np.argsort(cols.ravel()[free])]
    wJc = Jc * w[:, :, None]
    wJp = Jp * w[:, :, None]
    Ufull = np.zeros((m * _NCOL, m * _NCOL))
    gfull = np.zeros(m * _NCOL)
    for k in range(m):
        sel = cam == k
        blk = slice(k * _NCOL, (k + 1) * _NCOL)
        Ufull[blk, blk] = np.einsum("nri,nrj->ij", wJc[sel], Jc[sel])  # einsum: see _schur
        gfull[blk] = -np.einsum("nri,nr->i", wJc[sel], e[sel])
    pts, inv = np.unique(prob.pt[use], return_inverse=True)
    q = len(pts)
    order = np.argsort(inv, kind="stable")
    starts = np.flatnonzero(np.r_[True, inv[order][1:] != inv[order][:-1]])
    V = np.add.reduceat((np.swapaxes(wJp, 1, 2) @ Jp)[order], starts, axis=0)
    gp = -np.add.reduceat((np.swapaxes(wJp, 1, 2) @ e[:, :, None])[order, :, 0], starts, axis=0)
    Wfull = np.zeros((q, m, _NCOL, 3))
    Wfull[inv, cam] = np.swapaxes(wJc, 1, 2) @ Jp
    Wp = np.ascontiguousarray(Wfull.reshape(q, m * _NCOL, 3)[:, free, :])
    return _Normal(Ufull[np.ix_(free, free)], V, Wp, gfull[free], gp, pts, e, w)


def _schur(ne: _Normal, Vinv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Σ_q W_q V_q⁻¹ W_qᵀ and Σ_q W_q V_q⁻¹ g_q. By einsum's own loops, not BLAS: these products are thin
    (a few dozen rows, thousands of columns), where a threaded BLAS on a busy machine is 50× slower than one core."""
    Y = ne.Wp @ Vinv
    return np.einsum("qik,qjk->ij", Y, ne.Wp), np.einsum("qik,qk->i", Y, ne.gp)


def _lm_step(ne: _Normal, lam: float):
    """(δ cameras, δ points) of the damped system, or None when it is not positive definite."""
    nc = len(ne.gc)
    Vd = ne.V + (lam * np.einsum("qii->qi", ne.V) + 1e-12)[:, :, None] * np.eye(3)
    try:
        Vinv = np.linalg.inv(Vd)
    except np.linalg.LinAlgError:
        return None
    WVW, WVg = _schur(ne, Vinv)
    S = ne.U - WVW
    S[np.diag_indices(nc)] += lam * np.diag(ne.U) + 1e-12
    try:
        dc = scipy.linalg.cho_solve(scipy.linalg.cho_factor(S), ne.gc - WVg) if nc else np.zeros(0)
    except np.linalg.LinAlgError:
        return None
    dp = (Vinv @ (ne.gp - np.swapaxes(ne.Wp, 1, 2) @ dc)[:, :, None])[:, :, 0]
    return dc, dp


def _apply_step(prob: _Problem, s: _State, cols: np.ndarray, pts: np.ndarray, dc: np.ndarray,
                dp: np.ndarray) -> _State:
    t = s.copy()
    full = np.column_stack([t.omega, t.C, t.f, t.cx, t.cy, t.k1])  # (m, 10)
    has = cols >= 0
    full[has] += dc[cols[has]]
    t.omega, t.C = full[:, 0:3].copy(), full[:, 3:6].copy()
    t.f, t.cx, t.cy, t.k1 = (full[:, j].copy() for j in range(6, 10))
    t.X[pts] += dp
    return t


def _robust_cost(e: np.ndarray, loss: str, c: float) -> float:
    """½ c² Σ ρ((e/c)²) over residual components, scipy's loss functions."""
    z = (e / c) ** 2
    if loss == "huber":
        r = np.where(z <= 1.0, z, 2.0 * np.sqrt(z) - 1.0)
    elif loss == "cauchy":
        r = np.log1p(z)
    elif loss == "soft_l1":
        r = 2.0 * (np.sqrt(1.0 + z) - 1.0)
    else:
        r = z
    return float(0.5 * c * c * np.sum(r))


def _refine(prob: _Problem, opt: ClusterOptions, s: _State, use: np.ndarray):
    """Robust rounds, outlier culling, the last round; returns the state, the sightings used and σ̂."""
    free = np.ones(prob.m, dtype=bool)
    for _ in range(2):  # σ̂ and the loss's knee settle as the model does
        sig = _noise_sigma(prob, opt, s, use)
        s = _adjust(prob, opt, s, use, free, opt.loss_knee_sigma * sig, opt.max_iterations, rel_tol=1e-6)
    for last in (False, True):
        sig = opt.sigma_px or _noise_sigma(prob, opt, s, use)
        e = _residuals(prob, s, use)
        good = np.linalg.norm(e, axis=1) <= opt.outlier_sigma * sig
        use = _enough_views(prob, use[good], opt.min_views)
        s = _adjust(prob, opt, s, use, free, opt.loss_knee_sigma * sig, opt.max_iterations,
                    rel_tol=1e-12 if last else 1e-6)
    return s, use, sig


def _noise_sigma(prob: _Problem, opt: ClusterOptions, s: _State, use: np.ndarray) -> float:
    """The image noise σ (px per axis) from the residuals: their robust spread (median |e|) scaled up by
    √(2n / dof), since a fit leaves residuals smaller than the noise by the parameters it absorbs (a point seen
    twice keeps a quarter of the variance). Every residual's own spread is at most this σ, so a cut at 4 σ drops
    an inlier with probability ≤ e⁻⁸."""
    n_cam = int(_camera_columns(prob, opt, np.ones(prob.m, dtype=bool), fix_owner=False).max()) + 1
    return noise_sigma_for(prob, s, use, n_cam)


def noise_sigma_for(prob: _Problem, s: _State, use: np.ndarray, n_camera_params: int) -> float:
    """`_noise_sigma`'s rule for a fit with `n_camera_params` free camera parameters (the 7 of the gauge given
    back), the points' 3 each."""
    e = _residuals(prob, s, use)
    n = len(use)
    dof = 2 * n - 3 * len(np.unique(prob.pt[use])) - n_camera_params + 7
    return _robust_sigma(e) * math.sqrt(2 * n / max(dof, 1))


def _enough_views(prob: _Problem, use: np.ndarray, min_views: int) -> np.ndarray:
    cnt = np.bincount(prob.pt[use], minlength=prob.p)
    return use[cnt[prob.pt[use]] >= min_views]


def _normalise_gauge(prob: _Problem, s: _State, use: np.ndarray) -> _State:
    """Owner at the origin with identity rotation, RMS distance of the other centres 1."""
    s = _to_owner_frame(prob, s)
    o = prob.owner_k
    others = [k for k in range(prob.m) if k != o]
    scale = float(np.sqrt(np.mean(np.sum(s.C[others] ** 2, axis=1))))
    if not scale > 0:
        raise CalibrationError(f"cluster of {prob.cam_ids[o]}: all camera centres coincide")
    s.C /= scale
    s.X /= scale
    s.omega[o] = 0.0
    s.C[o] = 0.0
    return s


def _loss_weights(e: np.ndarray, loss: str, c: float) -> np.ndarray:
    """ρ'(z) at z = (e/c)² per residual component (scipy's loss conventions): the IRLS weight."""
    z = (e / c) ** 2
    if loss == "huber":
        return np.where(z <= 1.0, 1.0, 1.0 / np.sqrt(np.maximum(z, 1e-300)))
    if loss == "cauchy":
        return 1.0 / (1.0 + z)
    if loss == "soft_l1":
        return 1.0 / np.sqrt(1.0 + z)
    return np.ones_like(z)


def _information(prob: _Problem, opt: ClusterOptions, s: _State, use: np.ndarray, sigma_robust: float):
    """The (7m × 7m) information of θ with points (and principal point, k1) marginalised, and σ̂."""
    cols = _camera_columns(prob, opt, np.ones(prob.m, dtype=bool), fix_owner=False)
    nc = int(cols.max()) + 1
    ne = _normal_equations(prob, s, use, cols, opt.loss, opt.loss_knee_sigma * sigma_robust)
    e, w, pts, n = ne.e, ne.w, ne.pts, len(use)
    # a point whose sightings were all cut (or that sits on a baseline) has a singular block: the pseudo-inverse
    # marginalises what its sightings determine and nothing else
    S = ne.U - _schur(ne, np.linalg.pinv(ne.V, hermitian=True))[0]
    # σ̂ from the weighted residuals with the degrees of freedom (the 7 gauge directions are not parameters)
    if opt.sigma_px is not None:
        sigma = float(opt.sigma_px)
    else:
        dof = max(2 * n - (nc - 7) - 3 * len(pts), 1)
        sigma = float(np.sqrt(np.sum(w * e * e) / dof))
    # θ columns of each camera, in ClusterEstimate order; nuisance columns marginalised
    theta_cols = []
    for k in range(prob.m):
        theta_cols.extend(cols[k, :7].tolist())
    tc = np.array(theta_cols)
    present = tc >= 0
    keep = tc[present]
    nuis = np.setdiff1d(np.arange(nc), keep)
    L = S[np.ix_(keep, keep)]
    if len(nuis):
        Lkn = S[np.ix_(keep, nuis)]
        L = L - Lkn @ np.linalg.solve(S[np.ix_(nuis, nuis)], Lkn.T)
    info = np.zeros((THETA_DIM * prob.m, THETA_DIM * prob.m))
    pos = np.flatnonzero(present)
    info[np.ix_(pos, pos)] = L / sigma**2
    for k in range(prob.m):
        if not prob.f_free[k]:
            i = THETA_DIM * k + 6
            info[i, i] = 1.0 / (opt.known_f_rel_sigma * s.f[k]) ** 2
    # remove the rounding off the gauge null space (info N is zero to working precision)
    N = gauge_basis(np.column_stack([s.omega, s.C, s.f]))
    Q, _ = np.linalg.qr(N)
    P = np.eye(len(info)) - Q @ Q.T
    info = P @ info @ P
    return 0.5 * (info + info.T), sigma


# --------------------------------------------------------------------------------------------------------------
# triangulation


def _triangulate(prob: _Problem, s: _State, use: np.ndarray, thr_px: float, min_views: int):
    """Multi-view DLT of every point seen `min_views` times in `use` with the state's cameras; while a point has a
    sighting behind its camera or beyond `thr_px`, its worst sighting is dropped and it is triangulated again from
    the rest (one wrong match in a track does not cost the track). Writes s.X; returns the sightings kept (index
    array into the problem)."""
    xy_all = _normalised(prob, s, use)
    P = np.stack([s.T_cam_world(k)[:3] for k in range(prob.m)])
    cand = np.isin(use, _enough_views(prob, use, min_views))
    for _ in range(prob.m):
        rows = np.flatnonzero(cand)
        if len(rows) == 0:
            break
        cam, pt = prob.cam[use[rows]], prob.pt[use[rows]]
        X, ok_pt = _dlt(P, cam, pt, xy_all[rows], prob.p)
        s.X[ok_pt] = X[ok_pt]
        pc = np.einsum("nij,nj->ni", P[cam, :, :3], X[pt]) + P[cam, :, 3]
        z = pc[:, 2]
        front = z > 1e-9
        err = np.full(len(rows), np.inf)
        err[front] = np.linalg.norm(pc[front, :2] / z[front, None] - xy_all[rows][front], axis=1) * s.f[cam[front]]
        err[~ok_pt[pt]] = np.inf
        bad = err >= thr_px
        if not bad.any():
            break
        # each point's worst sighting, where that one is bad
        order = np.lexsort((-err, pt))
        first = order[np.r_[True, pt[order][1:] != pt[order][:-1]]]
        worst = first[bad[first]]
        cand[rows[worst]] = False
        cand &= np.isin(use, _enough_views(prob, use[cand], min_views))
    return use[cand]


def _dlt(P: np.ndarray, cam: np.ndarray, pt: np.ndarray, xy: np.ndarray, n_points: int):
    """Batched linear triangulation, points grouped by their number of views."""
    X = np.zeros((n_points, 3))
    ok = np.zeros(n_points, dtype=bool)
    order = np.argsort(pt, kind="stable")
    pts, starts, counts = np.unique(pt[order], return_index=True, return_counts=True)
    for cnt in np.unique(counts):
        if cnt < 2:
            continue
        g = np.flatnonzero(counts == cnt)
        idx = order[starts[g][:, None] + np.arange(cnt)]  # (G, cnt)
        Pg = P[cam[idx]]  # (G, cnt, 3, 4)
        xg = xy[idx]
        A = np.concatenate([xg[..., 0:1] * Pg[:, :, 2] - Pg[:, :, 0], xg[..., 1:2] * Pg[:, :, 2] - Pg[:, :, 1]],
                           axis=1)
        A /= np.linalg.norm(A, axis=2, keepdims=True)
        _, _, Vt = np.linalg.svd(A)
        h = Vt[:, -1]
        good = np.abs(h[:, 3]) > 1e-12
        X[pts[g[good]]] = h[good, :3] / h[good, 3:4]
        ok[pts[g[good]]] = True
    return X, ok


def _normalised(prob: _Problem, s: _State, use: np.ndarray) -> np.ndarray:
    """Undistorted normalised coordinates of sightings with the state's intrinsics."""
    out = np.empty((len(use), 2))
    cam = prob.cam[use]
    for k in range(prob.m):
        sel = cam == k
        if not sel.any():
            continue
        c = PinholeCamera(prob.start[k].width, prob.start[k].height, s.f[k], s.f[k] * prob.aspect[k], s.cx[k],
                          s.cy[k], (s.k1[k], *prob.dist[k, 1:]))
        out[sel] = c.undistort_pixels(prob.uv[use[sel]])
    return out


# --------------------------------------------------------------------------------------------------------------
# incremental initialisation


def _init_incremental(prob: _Problem, opt: ClusterOptions):
    import cv2

    o = prob.owner_k
    s = prob.initial_state()
    # the neighbour sharing most points with the owner
    own_pts = set(prob.pt[prob.cam == o].tolist())
    shared = [len(own_pts & set(prob.pt[prob.cam == k].tolist())) if k != o else -1 for k in range(prob.m)]
    b = int(np.argmax(shared))
    ro, rb = _pair_rows(prob, o, b)
    xo, xb = prob.xy[ro], prob.xy[rb]
    if not prob.f_free[o] and not prob.f_free[b]:
        thr = opt.ransac_px / math.sqrt(s.f[o] * s.f[b])
        E, mask = cv2.findEssentialMat(xo, xb, np.eye(3), method=cv2.USAC_MAGSAC, prob=0.9999, threshold=thr)
    else:
        Ko, Kb = np.diag([s.f[o], s.f[o], 1.0]), np.diag([s.f[b], s.f[b], 1.0])
        po, pb = xo * s.f[o], xb * s.f[b]
        F, mask = cv2.findFundamentalMat(po, pb, cv2.USAC_MAGSAC, opt.ransac_px, 0.9999)
        E = None if F is None else Kb.T @ F[:3] @ Ko
    if E is None or mask is None or int(mask.sum()) < 8:
        raise CalibrationError(f"cluster of {prob.cam_ids[o]}: no epipolar geometry between cameras "
                               f"{prob.cam_ids[o]} and {prob.cam_ids[b]}")
    E = E[:3]
    _, R, t, _ = cv2.recoverPose(E, xo, xb, np.eye(3), mask=mask.copy())
    s.omega[b] = so3.log(R)
    s.C[b] = -R.T @ t.ravel()
    registered = np.zeros(prob.m, dtype=bool)
    registered[[o, b]] = True
    loose = _loose_px(prob)
    use = _triangulate(prob, s, np.flatnonzero(registered[prob.cam]), loose, 2)
    while not registered.all():
        have = np.zeros(prob.p, dtype=bool)
        have[prob.pt[use]] = True
        counts = [int(np.sum(have[prob.pt[prob.cam == k]])) if not registered[k] else -1 for k in range(prob.m)]
        c = int(np.argmax(counts))
        rows = np.flatnonzero((prob.cam == c) & have[prob.pt])
        _register(prob, opt, s, c, rows, loose)
        registered[c] = True
        use = _triangulate(prob, s, np.flatnonzero(registered[prob.cam]), loose, 2)
        sig = _robust_sigma(_residuals(prob, s, use))
        s = _adjust(prob, opt, s, use, registered, opt.loss_knee_sigma * max(sig, opt.ransac_px), 15,
                    f_free_ok=registered.sum() >= 3, rel_tol=1e-5)
    use = _triangulate(prob, s, np.arange(len(prob.cam)), loose, opt.min_views)
    return s, use


def _pair_rows(prob: _Problem, a: int, b: int) -> tuple[np.ndarray, np.ndarray]:
    ra = np.flatnonzero(prob.cam == a)
    rb = np.flatnonzero(prob.cam == b)
    _, ia, ib = np.intersect1d(prob.pt[ra], prob.pt[rb], assume_unique=True, return_indices=True)
    return ra[ia], rb[ib]


def _loose_px(prob: _Problem) -> float:
    """Inlier threshold while focal lengths are still guesses: 3 % of the largest image diagonal."""
    return 0.03 * max(math.hypot(c.width, c.height) for c in prob.start)


def _register(prob: _Problem, opt: ClusterOptions, s: _State, c: int, rows: np.ndarray, loose_px: float) -> None:
    """Resect camera c from the points triangulated so far (SQPnP in RANSAC with its focal guess), then refine its
    pose (and focal length when unknown) on the inliers with the points fixed."""
    xy = _normalised(prob, s, rows)
    got = resect(s.X[prob.pt[rows]], xy, loose_px / s.f[c], min_points=6)
    if got is None:
        raise CalibrationError(f"cluster of {prob.cam_ids[prob.owner_k]}: camera {prob.cam_ids[c]} could not be "
                               f"resected from the {len(rows)} points it shares with the cameras posed before it")
    T, inl = got
    s.omega[c] = so3.log(T[:3, :3])
    s.C[c] = -T[:3, :3].T @ T[:3, 3]
    r = rows[inl]
    free_f = bool(prob.f_free[c])

    def fun(v):
        t = s.copy()
        t.omega[c], t.C[c] = v[:3], v[3:6]
        if free_f:
            t.f[c] = v[6]
        return _residuals(prob, t, r).ravel()

    v0 = np.concatenate([s.omega[c], s.C[c], [s.f[c]] if free_f else []])
    res = least_squares(fun, v0, method="trf", loss="cauchy", f_scale=max(opt.ransac_px, 1.0), x_scale="jac",
                        max_nfev=50)
    s.omega[c], s.C[c] = res.x[:3], res.x[3:6]
    if free_f and res.x[6] > 0:
        s.f[c] = res.x[6]


# --------------------------------------------------------------------------------------------------------------
# factorisation initialisation (Sturm–Triggs) and metric upgrade (absolute dual quadric)


def projective_factorisation(x: np.ndarray, iterations: int = 300,
                             tol: float = 1e-14) -> tuple[np.ndarray, np.ndarray]:
    """Sturm–Triggs factorisation of the points `x` (m views, n points, 2) seen in every view: each view
    Hartley-normalised (centroid at 0, mean distance √2), then projective depths λ (from 1) and the rank-4 SVD of
    the rescaled measurement matrix W = [λ_kj x̃_kj] in turn, rows and columns balanced each pass, each depth
    refitted to its ray from the rank-4 reprojection. Returns cameras
    P (m, 3, 4) in the input pixel coordinates and homogeneous points X (4, n), x_kj ∝ P_k X_j."""
    x = np.asarray(x, dtype=float)
    m, n, _ = x.shape
    if n < 8 or m < 2:
        raise CalibrationError(f"projective factorisation: needs ≥ 2 views of ≥ 8 points, got {m} × {n}")
    T = np.zeros((m, 3, 3))
    xn = np.empty((m, 3, n))
    for k in range(m):
        c = x[k].mean(axis=0)
        d = np.mean(np.linalg.norm(x[k] - c, axis=1))
        sc = math.sqrt(2.0) / max(d, 1e-12)
        T[k] = [[sc, 0, -sc * c[0]], [0, sc, -sc * c[1]], [0, 0, 1]]
        xn[k] = T[k] @ np.vstack([x[k].T, np.ones(n)])
    lam = np.ones((m, n))
    prev = np.inf
    P4 = X4 = None
    for _ in range(iterations):
        for _ in range(3):  # balance: columns, then camera triplets, to unit norm
            Wl = lam[:, None, :] * xn
            lam /= np.sqrt(np.sum(Wl**2, axis=(0, 1)))[None, :]
            Wl = lam[:, None, :] * xn
            lam /= np.sqrt(np.sum(Wl**2, axis=(1, 2)))[:, None]
        W = (lam[:, None, :] * xn).reshape(3 * m, n)
        U, sv, Vt = np.linalg.svd(W, full_matrices=False)
        P4 = U[:, :4] * sv[:4]
        X4 = Vt[:4]
        resid = float(np.sum(sv[4:] ** 2) / np.sum(sv**2))
        # new depths: each measurement ray's least-squares fit to the rank-4 reprojection, λ = x̃ᵀ(PX) / |x̃|²
        lam = np.sum((P4 @ X4).reshape(m, 3, n) * xn, axis=1) / np.sum(xn * xn, axis=1)
        if abs(prev - resid) < tol:
            break
        prev = resid
    P = np.stack([np.linalg.inv(T[k]) @ P4[3 * k:3 * k + 3] for k in range(m)])
    return P, X4


def metric_upgrade(P: np.ndarray, iterations: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """The rectifying homography H (4, 4) from the absolute dual quadric Ω* for cameras P (m, 3, 4) whose
    coordinates put the principal point at 0 with the focal length near 1 (pixels centred at the principal point
    and divided by the focal guess): ω*_k = P_k Ω* P_kᵀ ∝ diag(a_k², a_k², 1). Linear in Ω*, with Pollefeys et al.
    (2002)'s weights (skew and principal point hard, unit aspect firm, a_k ≈ 1 soft), reweighted by
    ν_k = (P_k Ω* P_kᵀ)₃₃, rank 3 enforced. Returns H (P_k H = K_k [R_k | t_k] up to scale) and the a_k."""
    m = len(P)
    iu = np.triu_indices(4)

    def coeffs(Pk, i, j):  # (P Ω Pᵀ)_ij as a linear form in Ω's upper triangle
        M = np.outer(Pk[i], Pk[j])
        M = M + M.T - np.diag(np.diag(M))
        return M[iu]

    nu = np.ones(m)
    Om = None
    for _ in range(iterations):
        rows = []
        for k in range(m):
            Pk = P[k] / np.linalg.norm(P[k])
            c = {ij: coeffs(Pk, *ij) for ij in [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)]}
            wk = 1.0 / nu[k]
            rows += [wk / 0.01 * c[(0, 2)], wk / 0.01 * c[(1, 2)], wk / 0.01 * c[(0, 1)],
                     wk / 0.2 * (c[(0, 0)] - c[(1, 1)]),
                     wk / 9.0 * (c[(0, 0)] - c[(2, 2)]), wk / 9.0 * (c[(1, 1)] - c[(2, 2)])]
        _, _, Vt = np.linalg.svd(np.array(rows))
        q = Vt[-1]
        Om = np.zeros((4, 4))
        Om[iu] = q
        Om = Om + Om.T - np.diag(np.diag(Om))
        ev, V = np.linalg.eigh(Om)
        if np.sum(ev > 0) < 2:  # the sign of a homogeneous solution is arbitrary: Ω* is positive semidefinite
            ev, Om = -ev[::-1], -Om
            V = V[:, ::-1]
        order = np.argsort(ev)[::-1]
        ev, V = ev[order], V[:, order]
        ev[3] = 0.0
        ev = np.maximum(ev, 1e-12 * ev[0])
        ev[3] = 0.0
        Om = (V * ev) @ V.T
        nu = np.array([abs((P[k] / np.linalg.norm(P[k])) @ Om @ (P[k] / np.linalg.norm(P[k])).T)[2, 2]
                       for k in range(m)])
    H = V * np.r_[np.sqrt(ev[:3]), 1.0]
    a = np.empty(m)
    for k in range(m):
        w = P[k] @ Om @ P[k].T
        a[k] = math.sqrt(max(0.5 * (w[0, 0] + w[1, 1]) / w[2, 2], 1e-12))
    return H, a


def _init_factorisation(prob: _Problem, opt: ClusterOptions, nuc: np.ndarray):
    """The paper's start on the nucleus, then triangulation of the other points seen by ≥ 2 cameras."""
    s = prob.initial_state()
    m = prob.m
    nuc_idx = np.searchsorted(prob.point_ids, nuc)
    # nucleus in coordinates centred at the principal point and divided by the focal guess
    x = np.empty((m, len(nuc_idx), 2))
    for k in range(m):
        rows = np.flatnonzero(prob.cam == k)
        order = np.argsort(prob.pt[rows])
        r = rows[order][np.searchsorted(prob.pt[rows][order], nuc_idx)]
        x[k] = prob.xy[r]  # undistorted, centred at the principal point, divided by the focal guess
    P, Xh = projective_factorisation(x)
    H, _ = metric_upgrade(P)
    Pm = np.einsum("kij,jl->kil", P, H)
    Xm = np.linalg.solve(H, Xh)
    Xe = (Xm[:3] / Xm[3]).T
    Rs, Cs = [], []
    for k in range(m):
        M = Pm[k, :, :3]
        if np.linalg.det(M) < 0:
            M = -M
            Pm[k] = -Pm[k]
        K, R = scipy.linalg.rq(M)
        D = np.diag(np.sign(np.diag(K)))
        K, R = K @ D, D @ R
        Rs.append(R)
        Cs.append(-np.linalg.solve(M, Pm[k, :, 3]))
        s.f[k] = s.f[k] * 0.5 * (K[0, 0] + K[1, 1]) / K[2, 2]
    Rs, Cs = np.array(Rs), np.array(Cs)
    depth = np.einsum("ki,kni->kn", Rs[:, 2], Xe[None] - Cs[:, None])
    if np.median(depth) < 0:  # the reconstruction came out point-reflected (which keeps each R): flip it
        Xe, Cs = -Xe, -Cs
    for k in range(m):
        s.omega[k] = so3.log(Rs[k])
        s.C[k] = Cs[k]
    s.X[nuc_idx] = Xe
    for k in range(m):  # a known focal length is used as given, whatever the upgrade found
        if not prob.f_free[k]:
            s.f[k] = prob.start[k].fx
    s = _to_owner_frame(prob, s)
    use = _triangulate(prob, s, np.arange(len(prob.cam)), _loose_px(prob), opt.min_views)
    return s, use


def _to_owner_frame(prob: _Problem, s: _State) -> _State:
    """Re-express a state with the owner at the origin and identity rotation (the scale kept)."""
    o = prob.owner_k
    R_o, C_o = so3.exp(s.omega[o]), s.C[o].copy()
    s = s.copy()
    for k in range(prob.m):
        s.omega[k] = so3.log(so3.exp(s.omega[k]) @ R_o.T)
        s.C[k] = R_o @ (s.C[k] - C_o)
    s.X = (s.X - C_o) @ R_o.T
    return s
