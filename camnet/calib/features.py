"""Per-node cluster calibration from scene-point tracks: poses and focal lengths of a node and its vision-graph
neighbours, with their joint information matrix (the structure marginalised), as `ClusterEstimate`.

Follows 001_a1a2ebdf638b6390.txt (Devarajan, Cheng, Radke): a cluster is ≥ 3 cameras with a *nucleus* of ≥ 8
points seen by all of them; it is initialised, then refined by a robust bundle adjustment over every member's
θ_k = (ω_k, C_k, f_k) and the cluster's points; the covariance of the camera parameters comes from the adjustment
with the structure marginalised.

Initialisation. Two starts are implemented:

* ``"incremental"`` (the default): a start pair posed from the fundamental matrix (OpenCV USAC/MAGSAC, no focal
  length needed for the inlier test) made an essential matrix with the focal guesses, then the other cameras
  registered one by one ("Registration" below); a member that cannot be is refused and the cluster solved without
  it when the rest still has `min_cameras`, the owner and a nucleus of `min_nucleus` (`ClusterSolution.refused`
  says which and why; else CalibrationError).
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

Registration (`_grow`, `RegistrationOptions`; the central feature solve, camnet/calib/feature_solve.py, grows its
model by the same code). The scenes are mostly planar facades and walls, where focal length and distance trade off
(two-view focal estimation is degenerate on a plane, and so is a resection's), so a focal-length minimum that still
fits the pixels is near. Against it:

* the start pair is the pair sharing most points whose two-view reconstruction has a median triangulation angle
  ≥ `min_start_angle_deg` (3°), not necessarily the owner's (a short baseline leaves depth and focal length
  free); when a model leaves cameras out, up to `max_starts` (3) models are grown from start pairs outside it and
  the one registering most cameras is kept (`_start_and_grow`);

* each unknown focal length has a Gaussian prior around its guess, σ = `focal_prior_rel_sigma` (25 %) of the
  guess, one more residual of every adjustment, weighted by the image noise (a guess from a nominal field of view
  is within ±20 % for the cameras simulated);
* a camera is resected at its focal guess (SQPnP in RANSAC, pose refined with the points fixed) and only when it
  sees `min_register_points` (25) triangulated points (with 10–15, cameras resected from a few points on one wall
  were posed metres off and pulled the rest after them); its focal length is refined only in the adjustment that
  follows, with every registered camera;
* that adjustment is global (`global_iterations`, 30) after every registration (`global_every` 1: after every 4,
  errors of the first cameras carried into a wrong minimum); before it the points are re-triangulated and
  sightings beyond `track_px` (4 px) dropped;
* a registration is undone (the camera refused) when its adjustment moves a focal length beyond `max_focal_jump`
  (3) prior σ from its guess, or when fewer than `min_kept_fraction` (half) of its resection points still fit.

The focal priors are part of the cost of every adjustment, the final one included, but not of `info`: `info` is
what the pixels say, so that the belief propagation, which adds the information of several clusters sharing a
camera, does not count one camera's prior once per cluster.

Adjustment. Levenberg–Marquardt with the points' 3×3 blocks eliminated by the Schur complement (the shape of
camnet/calib/bundle.py's wand adjuster), an analytic Jacobian, IRLS weights of SciPy's robust losses and
Marquardt's scale-invariant damping. Not `scipy.optimize.least_squares`: on a sparse Jacobian its trust region is
solved inexactly by LSMR, and in the long, curved valley that unknown focal lengths make (optical axes that nearly
meet), it stalled — 3 cameras, 400 points, focal guesses 25 % off: stopped on `xtol` at cost 6.4e4 where the
exact solution is at 1.8e2 — while its exact (dense) solver reached the minimum but took about 40 s on that
cluster. Each LM step here solves the reduced camera system exactly, assembled with SciPy's sparse products (a
6-camera, 2000-point cluster, start included, takes 2–4 s on one core; the central solve's network of tens of
cameras uses the same `_adjust`). Residuals are distorted-pixel reprojection errors; the projection is the OpenCV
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
import scipy.sparse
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
class RegistrationOptions:
    """The incremental registration both the cluster solve and the central feature solve grow their models by
    (`_grow`; module docstring, "Registration")."""

    min_start_angle_deg: float = 3.0  # a start pair's median triangulation angle
    max_starts: int = 3  # models grown from different start pairs when one leaves cameras out; the largest is kept
    max_start_attempts: int = 30  # candidate start pairs examined (by shared tracks)
    min_register_points: int = 25  # triangulated points a camera must see to be resected
    local_iterations: int = 8  # LM iterations of the pose-only adjustment of the start pair
    global_iterations: int = 30  # LM iterations of the adjustment of every registered camera after each registration
    global_every: int = 1  # that adjustment after every this many registrations (`local_iterations` between)
    track_px: float = 4.0  # a sighting's reprojection limit after each registration (loose for the start pair)
    resect_focal: bool = False  # estimate the focal length in the resection (else only in the adjustments)
    min_kept_fraction: float = 0.5  # of a resection's points whose sightings must still fit after its adjustment
    max_focal_jump: float = 3.0  # a registration that moves a focal length beyond this many prior σ is undone
    floor_px: float = 1.5  # the least noise the registration's adjustments assume (loss knee, resection refit)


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
    # σ of the Gaussian prior on each unknown focal length around its guess, relative to the guess (None: no prior)
    focal_prior_rel_sigma: float | None = 0.25
    registration: RegistrationOptions = field(default_factory=RegistrationOptions)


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
    refused: dict[int, str] = field(default_factory=dict)  # members the registration left out, and why


# --------------------------------------------------------------------------------------------------------------
# public entry points


def calibrate_cluster(tracks: PointTracks, cameras: dict[int, CameraPrior], owner: int, *,
                      options: ClusterOptions | None = None) -> ClusterEstimate:
    """Calibrate the cluster `cameras` (the owner and its neighbours) from `tracks` (sightings by cameras outside
    `cameras` are ignored). Raises CalibrationError when the cluster is too small, has too small a nucleus, or is
    left so by the members the registration refuses (the estimate leaves out a refused member when the rest is a
    cluster; `solve_cluster`'s `refused` says which)."""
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
    refused: dict[int, str] = {}
    if opt.init == "incremental":
        state, registered, refused = _init_incremental(prob, opt)
        if refused:
            prob, state, nuc = _without(prob, opt, state, registered, tracks, cameras, refused)
        use = _triangulate(prob, state, np.arange(len(prob.cam)), _loose_px(prob), opt.min_views)
    elif opt.init == "factorisation":
        state, use = _init_factorisation(prob, opt, nuc)
    else:
        raise CalibrationError(f"cluster options: init must be 'incremental' or 'factorisation', got {opt.init!r}")
    t_init = time.perf_counter()
    n_cam = int(_camera_columns(prob, opt, np.ones(prob.m, dtype=bool), fix_owner=False).max()) + 1
    state, use, sigma = _refine(prob, opt, state, use, np.ones(prob.m, dtype=bool), n_cam, 1e-12)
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
                           {"init": t_init - t0, "adjust": t_ba - t_init, "total": t_ba - t0}, refused)


def _without(prob: _Problem, opt: ClusterOptions, s: _State, registered: np.ndarray, tracks: PointTracks,
             cameras: dict[int, CameraPrior], refused: dict[int, str]):
    """The cluster of the registered members (the problem rebuilt on them, the state carried over), when it still
    has `min_cameras` members and a nucleus of `min_nucleus`; else CalibrationError naming the refusals."""
    owner = int(prob.cam_ids[prob.owner_k])
    keep = {int(c): cameras[int(c)] for c in prob.cam_ids[registered]}
    why = "; ".join(f"camera {c}: {w}" for c, w in sorted(refused.items()))
    nuc = nucleus(tracks, sorted(keep))
    if len(keep) < max(opt.min_cameras, 3) or len(nuc) < opt.min_nucleus:
        raise CalibrationError(f"cluster of {owner}: {len(keep)} of {prob.m} cameras registered with a nucleus of "
                               f"{len(nuc)} points ({why})")
    sub = _Problem.build(tracks, keep, owner, opt)
    k = np.searchsorted(prob.cam_ids, sub.cam_ids)
    t = sub.initial_state()
    t.omega, t.C, t.f, t.cx, t.cy, t.k1 = (a[k].copy() for a in (s.omega, s.C, s.f, s.cx, s.cy, s.k1))
    t.X = s.X[np.searchsorted(prob.point_ids, sub.point_ids)].copy()
    return sub, t, nuc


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
            loss_scale_px: float, max_iterations: int, f_free_ok: bool = True, rel_tol: float = 1e-8,
            fixed: int | None = None, f_prior_w: np.ndarray | None = None) -> _State:
    """Robust Levenberg–Marquardt on the cameras `free_cams` (camera `fixed`'s pose held, by default the owner's)
    and the points seen in `use`: IRLS weights of the loss, the points' 3×3 blocks eliminated by the Schur
    complement, so each step solves the (exact) reduced camera system S = U − W V⁻¹ Wᵀ. W (cameras × 3 points) is
    a sparse matrix of one 10×3 block per sighting and the products are SciPy's sparse ones: a point touches a few of
    a network's cameras, so a dense sum over points of all-camera blocks would grow with the square of the cameras.
    `f_prior_w` (m,): the weight (in the cost's px² units) of each unknown focal length's Gaussian prior around its
    starting value, ½ w (f − f₀)² added to the cost (None or 0: none)."""
    fix = prob.owner_k if fixed is None else fixed
    f_free = prob.f_free & f_free_ok
    cols = _camera_columns(prob, opt, free_cams, fix_owner=False, f_free=f_free)
    cols[fix, 0:6] = -1
    free = np.flatnonzero(cols.ravel() >= 0)
    free = free[np.argsort(cols.ravel()[free])]
    free_mask = (cols >= 0).astype(float)
    m = prob.m
    cam, pt = prob.cam[use], prob.pt[use]
    pts, inv = np.unique(pt, return_inverse=True)
    q = len(pts)
    order = np.argsort(inv, kind="stable")
    starts = np.flatnonzero(np.r_[True, inv[order][1:] != inv[order][:-1]])
    w_rows = (cam[:, None] * _NCOL + np.arange(_NCOL)[None, :])[:, :, None].repeat(3, axis=2)  # (n, 10, 3)
    w_cols = (inv[:, None] * 3 + np.arange(3)[None, :])[:, None, :].repeat(_NCOL, axis=1)
    c = loss_scale_px
    f0 = np.array([b.fx for b in prob.start])
    wf = np.zeros(m) if f_prior_w is None else np.where(f_free, f_prior_w, 0.0)

    def total(st: _State) -> float:
        return _robust_cost(_residuals(prob, st, use), opt.loss, c) + 0.5 * float(np.sum(wf * (st.f - f0) ** 2))

    def linearise(st: _State):
        uv, Jc, Jp = _project(prob, st, use, True)
        e = uv - prob.uv[use]
        w = _loss_weights(e, opt.loss, c)
        Jc = Jc * free_mask[cam][:, None, :]
        wJc, wJp = Jc * w[:, :, None], Jp * w[:, :, None]
        U = np.zeros((m, _NCOL, _NCOL))
        gc = np.zeros((m, _NCOL))
        for k in range(m):
            sel = cam == k
            if sel.any():
                U[k] = np.einsum("nri,nrj->ij", wJc[sel], Jc[sel])
                gc[k] = -np.einsum("nri,nr->i", wJc[sel], e[sel])
        U[:, 6, 6] += wf
        gc[:, 6] -= wf * (st.f - f0)
        V = np.add.reduceat((np.swapaxes(wJp, 1, 2) @ Jp)[order], starts, axis=0)
        gp = -np.add.reduceat((np.swapaxes(wJp, 1, 2) @ e[:, :, None])[order, :, 0], starts, axis=0)
        Wr = np.swapaxes(wJc, 1, 2) @ Jp  # (n, 10, 3)
        Wsp = scipy.sparse.csr_matrix((Wr.ravel(), (w_rows.ravel(), w_cols.ravel())), shape=(m * _NCOL, 3 * q))
        Ud_f = scipy.linalg.block_diag(*U)[np.ix_(free, free)]
        return V, gp, Wsp, Ud_f, gc.ravel()[free]

    def solve(system, st: _State, lam: float) -> _State | None:
        V, gp, Wsp, Ud_f, g_f = system
        Vd = V + (lam * np.einsum("qii->qi", V) + 1e-12)[:, :, None] * np.eye(3)
        try:
            Vinv = np.linalg.inv(Vd)
        except np.linalg.LinAlgError:
            return None
        Vsp = scipy.sparse.bsr_matrix((Vinv, np.arange(q), np.arange(q + 1)), shape=(3 * q, 3 * q))
        Y = (Wsp @ Vsp).tocsr()
        WVW = (Y @ Wsp.T).toarray()[np.ix_(free, free)]
        WVg = (Y @ gp.ravel())[free]
        S = Ud_f - WVW
        S[np.diag_indices(len(free))] += lam * np.diag(Ud_f) + 1e-12
        try:
            dc = scipy.linalg.cho_solve(scipy.linalg.cho_factor(S), g_f - WVg)
        except np.linalg.LinAlgError:
            return None
        dfull = np.zeros(m * _NCOL)
        dfull[free] = dc
        dp = (Vinv @ (gp - (Wsp.T @ dfull).reshape(q, 3))[:, :, None])[:, :, 0]
        return _apply(st, dfull.reshape(m, _NCOL), pts, dp)

    return levenberg_marquardt(s, total, linearise, solve, max_iterations, rel_tol)


def _apply(s: _State, d: np.ndarray, pts: np.ndarray, dp: np.ndarray) -> _State:
    t = s.copy()
    t.omega, t.C = t.omega + d[:, 0:3], t.C + d[:, 3:6]
    t.f, t.cx, t.cy, t.k1 = t.f + d[:, 6], t.cx + d[:, 7], t.cy + d[:, 8], t.k1 + d[:, 9]
    t.X[pts] += dp
    return t


def _f_prior_w(prob: _Problem, opt: ClusterOptions, sigma_px: float) -> np.ndarray | None:
    """Weights of the focal priors in the cost's px² units: (σ_px / σ_f)², σ_f = rel σ × the guess."""
    if opt.focal_prior_rel_sigma is None:
        return None
    f0 = np.array([b.fx for b in prob.start])
    return (sigma_px / (opt.focal_prior_rel_sigma * f0)) ** 2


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


def _refine(prob: _Problem, opt: ClusterOptions, s: _State, use: np.ndarray, free: np.ndarray, n_camera_params: int,
            last_rel_tol: float, fixed: int | None = None):
    """The final adjustment of the cluster and the network solves: two robust rounds (σ̂ and the loss's knee settle
    as the model does), the sightings beyond `outlier_sigma` σ̂ dropped, the last round; the focal priors in each.
    Camera `fixed`'s pose is held (default: the owner's). Returns the state, the sightings used and σ̂."""
    for _ in range(2):
        sig = noise_sigma_for(prob, s, use, n_camera_params)
        s = _adjust(prob, opt, s, use, free, opt.loss_knee_sigma * sig, opt.max_iterations, rel_tol=1e-6,
                    fixed=fixed, f_prior_w=_f_prior_w(prob, opt, sig))
    for last in (False, True):
        sig = opt.sigma_px or noise_sigma_for(prob, s, use, n_camera_params)
        e = _residuals(prob, s, use)
        use = _enough_views(prob, use[np.linalg.norm(e, axis=1) <= opt.outlier_sigma * sig], opt.min_views)
        s = _adjust(prob, opt, s, use, free, opt.loss_knee_sigma * sig, opt.max_iterations,
                    rel_tol=last_rel_tol if last else 1e-6, fixed=fixed, f_prior_w=_f_prior_w(prob, opt, sig))
    return s, use, sig


def noise_sigma_for(prob: _Problem, s: _State, use: np.ndarray, n_camera_params: int) -> float:
    """The image noise σ (px per axis) of a fit with `n_camera_params` free camera parameters (the 7 of the gauge
    given back): the residuals' robust spread (median |e|) scaled up by √(2n / dof), since a fit leaves residuals
    smaller than the noise by the parameters it absorbs (the points' 3 each; a point seen twice keeps a quarter of
    the variance). Every residual's own spread is at most this σ, so a cut at 4 σ drops an inlier with probability
    ≤ e⁻⁸."""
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


def reduced_camera_system(prob: _Problem, opt: ClusterOptions, s: _State, use: np.ndarray, cameras: np.ndarray,
                          sigma_robust: float) -> tuple[np.ndarray, np.ndarray, float]:
    """The Gauss-Newton system of the `cameras`' (mask) parameters at `s`, the points marginalised (S = U −
    W V⁻¹ Wᵀ, the adjustment's IRLS weights with the loss's knee at `loss_knee_sigma` × `sigma_robust`), unscaled;
    the camera columns (`_camera_columns`); and σ̂ from the weighted residuals over the degrees of freedom (the 7
    gauge directions are not parameters), or `opt.sigma_px` when given."""
    cols = _camera_columns(prob, opt, cameras, fix_owner=False)
    nc = int(cols.max()) + 1
    ne = _normal_equations(prob, s, use, cols, opt.loss, opt.loss_knee_sigma * sigma_robust)
    # a point whose sightings were all cut (or that sits on a baseline) has a singular block: the pseudo-inverse
    # marginalises what its sightings determine and nothing else
    S = ne.U - _schur(ne, np.linalg.pinv(ne.V, hermitian=True))[0]
    if opt.sigma_px is not None:
        return S, cols, float(opt.sigma_px)
    dof = max(2 * len(use) - (nc - 7) - 3 * len(ne.pts), 1)
    return S, cols, float(np.sqrt(np.sum(ne.w * ne.e * ne.e) / dof))


def _information(prob: _Problem, opt: ClusterOptions, s: _State, use: np.ndarray, sigma_robust: float):
    """The (7m × 7m) information of θ with points (and principal point, k1) marginalised, and σ̂."""
    S, cols, sigma = reduced_camera_system(prob, opt, s, use, np.ones(prob.m, dtype=bool), sigma_robust)
    nc = int(cols.max()) + 1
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
    """`_start_and_grow` on the cluster. Returns (state, registered, camera id → why refused); CalibrationError when
    no pair starts a model or the owner is not in it."""
    best = _start_and_grow(prob, opt, opt.ransac_px)
    owner = int(prob.cam_ids[prob.owner_k])
    if best is None:
        raise CalibrationError(f"cluster of {owner}: no pair of cameras shares {opt.registration.min_register_points} "
                               f"triangulated points at a median angle ≥ {opt.registration.min_start_angle_deg}°")
    _ka, s, registered, _use, refused = best
    if not registered[prob.owner_k]:
        raise CalibrationError(f"cluster of {owner}: the owner is not registered ({refused.get(owner, '')})")
    return s, registered, refused


def _pair_rows(prob: _Problem, a: int, b: int) -> tuple[np.ndarray, np.ndarray]:
    ra = np.flatnonzero(prob.cam == a)
    rb = np.flatnonzero(prob.cam == b)
    _, ia, ib = np.intersect1d(prob.pt[ra], prob.pt[rb], assume_unique=True, return_indices=True)
    return ra[ia], rb[ib]


def _loose_px(prob: _Problem) -> float:
    """Inlier threshold while focal lengths are still guesses: 3 % of the largest image diagonal."""
    return 0.03 * max(math.hypot(c.width, c.height) for c in prob.start)


def _start_pair(prob: _Problem, ransac_px: float, s: _State, a: int, b: int):
    """Pose b relative to a (a at the origin) from the fundamental matrix (MAGSAC, `ransac_px`) made an essential
    matrix with the focal guesses; returns the median triangulation angle (deg) of the shared points, or None."""
    import cv2

    ra, rb = _pair_rows(prob, a, b)
    if len(ra) < 12:
        return None
    xa, xb = prob.xy[ra], prob.xy[rb]
    Ka, Kb = np.diag([s.f[a], s.f[a], 1.0]), np.diag([s.f[b], s.f[b], 1.0])
    try:
        F, mask = cv2.findFundamentalMat(xa * s.f[a], xb * s.f[b], cv2.USAC_MAGSAC, ransac_px, 0.9999)
    except cv2.error:
        return None
    if F is None or mask is None or int(mask.sum()) < 12:
        return None
    E = Kb.T @ F[:3] @ Ka
    _, R, t, m2 = cv2.recoverPose(E, xa, xb, np.eye(3), mask=mask.copy())
    s.omega[a], s.C[a] = 0.0, 0.0
    s.omega[b] = so3.log(R)
    s.C[b] = -R.T @ t.ravel()
    good = m2.ravel() > 0
    if good.sum() < 12:
        return None
    da = np.column_stack([xa[good], np.ones(good.sum())])
    db = np.column_stack([xb[good], np.ones(good.sum())]) @ R  # b's rays in a's axes
    cosang = np.sum(da * db, axis=1) / np.linalg.norm(da, axis=1) / np.linalg.norm(db, axis=1)
    return float(np.degrees(np.median(np.arccos(np.clip(cosang, -1, 1)))))


def _start_and_grow(prob: _Problem, opt: ClusterOptions, ransac_px: float, extend=None):
    """Models grown (`_grow`) from start pairs in order of the tracks they share (at least 12), a pair kept as a
    start when its median triangulation angle is ≥ `min_start_angle_deg`; when a model leaves cameras out, the next
    start pair outside it is tried, up to `max_starts` models from `max_start_attempts` pairs; the model registering
    most cameras is kept. Returns (start camera ka, state, registered, sightings used, camera id → why refused), or
    None when no pair starts a model."""
    ropt = opt.registration
    by_cam = [set(prob.pt[prob.cam == k].tolist()) for k in range(prob.m)]
    cand = sorted(((len(by_cam[a] & by_cam[b]), int(prob.cam_ids[a]), int(prob.cam_ids[b]), a, b)
                   for a in range(prob.m) for b in range(a + 1, prob.m)), reverse=True)
    best = None
    starts = 0
    for attempt, (n, _ia, _ib, ka, kb) in enumerate(cand):
        if n < 12 or attempt >= ropt.max_start_attempts or starts >= ropt.max_starts:
            break
        if best is not None and (best[2][ka] or best[2][kb]):
            continue  # this pair is in the model already grown
        s = prob.initial_state()
        ang = _start_pair(prob, ransac_px, s, ka, kb)
        if ang is None or ang < ropt.min_start_angle_deg:
            continue
        got = _grow(prob, opt, s, ka, kb, extend)
        if got is None:
            continue
        starts += 1
        if best is None or got[1].sum() > best[2].sum():
            best = (ka, *got)
        if best[2].all():
            break
    return best


def _register_camera(prob: _Problem, opt: ClusterOptions, s: _State, c: int, rows: np.ndarray,
                     loose_px: float) -> None:
    """Resect camera c at its focal guess (SQPnP in RANSAC, `camnet.geometry.resection`) and refine its pose on the
    inliers with the points fixed; with `resect_focal`, then pose and focal length with the focal prior as one more
    residual (a plane's points leave focal length and distance trading off; the prior keeps f near the guess
    unless the pixels say otherwise). Raises CalibrationError when it cannot be resected or (`resect_focal`) the
    focal length lands beyond `max_focal_jump` prior σ of its guess."""
    ropt = opt.registration
    f0 = prob.start[c].fx
    s.f[c] = f0
    xy = _normalised(prob, s, rows)
    got = resect(s.X[prob.pt[rows]], xy, loose_px / f0, min_points=6)
    if got is None:
        raise CalibrationError(f"camera {prob.cam_ids[c]} could not be resected from {len(rows)} points")
    T, inl = got
    r = rows[inl]
    free_f = bool(prob.f_free[c]) and opt.focal_prior_rel_sigma is not None and ropt.resect_focal
    sd_f = (opt.focal_prior_rel_sigma or 1.0) * f0
    sigma_px = ropt.floor_px

    def fun(v):
        t = s.copy()
        t.omega[c], t.C[c] = v[:3], v[3:6]
        if len(v) > 6:
            t.f[c] = v[6]
        e = _residuals(prob, t, r).ravel()
        return np.r_[e, sigma_px * (v[6] - f0) / sd_f] if len(v) > 6 else e

    v = np.r_[so3.log(T[:3, :3]), -T[:3, :3].T @ T[:3, 3]]
    v = least_squares(fun, v, method="trf", loss="cauchy", f_scale=sigma_px, x_scale="jac", max_nfev=50).x
    if free_f:
        v = least_squares(fun, np.r_[v, f0], method="trf", loss="cauchy", f_scale=sigma_px, x_scale="jac",
                          max_nfev=50).x
        if not abs(v[6] - f0) <= ropt.max_focal_jump * sd_f:
            raise CalibrationError(f"camera {prob.cam_ids[c]}: resection puts its focal length at {v[6]:.0f} px, "
                                   f"{ropt.max_focal_jump} prior σ from the guess {f0:.0f} px")
        s.f[c] = v[6]
    s.omega[c], s.C[c] = v[:3], v[3:6]


def _grow(prob: _Problem, opt: ClusterOptions, s: _State, ka: int, kb: int, extend=None):
    """From the posed start pair (ka, kb; ka's pose is held in every adjustment), register every camera that can
    be: resected (`_register_camera`) where it sees `min_register_points` triangulated points, else posed by
    `extend(prob, s, registered, failed, have)` when given (returns the camera posed, or None); after each
    registration the points re-triangulated, sightings beyond `track_px` dropped and an adjustment of every
    registered camera with the focal priors (`global_iterations`, after every `global_every`); the registration
    undone (the camera refused) when that adjustment moves a focal length beyond `max_focal_jump` prior σ of its
    guess or keeps fewer than `min_kept_fraction` of its resection's points. Returns (state, registered, sightings
    used, camera id → why refused), or None when the start pair triangulates fewer than `min_register_points`."""
    ropt = opt.registration
    refused: dict[int, str] = {}
    m = prob.m
    registered = np.zeros(m, dtype=bool)
    registered[[ka, kb]] = True
    failed = np.zeros(m, dtype=bool)
    loose = _loose_px(prob)
    floor = ropt.floor_px
    use = _triangulate(prob, s, np.flatnonzero(registered[prob.cam]), loose, 2)
    if len(np.unique(prob.pt[use])) < ropt.min_register_points:  # the pair's geometry explains too few tracks
        return None
    s = _adjust(prob, opt, s, use, registered, 2.0 * floor, ropt.local_iterations, f_free_ok=False, fixed=ka)
    since_global = 0
    f0 = np.array([b.fx for b in prob.start])
    while True:
        have = np.zeros(prob.p, dtype=bool)
        have[prob.pt[use]] = True
        counts = np.array([int(np.sum(have[prob.pt[prob.cam == k]])) if not (registered[k] or failed[k]) else -1
                           for k in range(m)])
        if extend is not None and counts.max() < ropt.min_register_points and (
                c := extend(prob, s, registered, failed, have)) is not None:
            counts[c] = -2  # posed by `extend`: registered below without a resection
        if counts.max() < ropt.min_register_points and not (counts == -2).any():
            for k in np.flatnonzero(~registered & ~failed):
                refused[int(prob.cam_ids[k])] = (f"sees {max(counts[k], 0)} triangulated points, "
                                                 f"{ropt.min_register_points} needed")
            break
        c = int(np.argmax(counts)) if not (counts == -2).any() else int(np.flatnonzero(counts == -2)[0])
        rows = np.flatnonzero((prob.cam == c) & have[prob.pt])
        before = (s.copy(), use)
        try:
            if counts[c] != -2:
                _register_camera(prob, opt, s, c, rows, loose)
        except CalibrationError:
            failed[c] = True
            refused[int(prob.cam_ids[c])] = f"could not be resected from {len(rows)} points"
            continue
        registered[c] = True
        since_global += 1
        use = _triangulate(prob, s, np.flatnonzero(registered[prob.cam]), loose, 2)
        sig = _robust_sigma(_residuals(prob, s, use))
        # the loose threshold admitted what the focal guesses could not explain; once the new camera is refined,
        # a sighting beyond track_px is a wrong match and leaves before it pulls the adjustment
        use = _triangulate(prob, s, use, max(ropt.track_px, opt.outlier_sigma * sig), 2)
        sig = max(_robust_sigma(_residuals(prob, s, use)), floor)
        it = ropt.global_iterations if since_global >= ropt.global_every else ropt.local_iterations
        if since_global >= ropt.global_every:
            since_global = 0
        s = _adjust(prob, opt, s, use, registered, opt.loss_knee_sigma * sig, it, f_free_ok=registered.sum() >= 3,
                    rel_tol=1e-5, fixed=ka, f_prior_w=_f_prior_w(prob, opt, sig))
        jump = registered & prob.f_free & (np.abs(s.f / f0 - 1.0) > ropt.max_focal_jump * (opt.focal_prior_rel_sigma
                                                                                           or np.inf))
        if jump.any():
            # the focal lengths ran off along a plane's focal–distance valley: this camera is not added
            s, use = before
            registered[c], failed[c] = False, True
            refused[int(prob.cam_ids[c])] = (f"its adjustment moved camera {prob.cam_ids[np.argmax(jump)]}'s "
                                             f"focal length beyond {ropt.max_focal_jump} prior σ of its guess")
            continue
        kept = int(np.isin(rows, use).sum())
        if counts[c] != -2 and kept < max(ropt.min_register_points, ropt.min_kept_fraction * len(rows)):
            # a wrong resection: its points' sightings no longer fit once the structure is re-triangulated
            s, use = before
            registered[c], failed[c] = False, True
            refused[int(prob.cam_ids[c])] = f"resected from {len(rows)} points but {kept} fit after the adjustment"
            continue
    return s, registered, use, refused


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
