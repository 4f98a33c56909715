"""A world frame the user chooses (docs/calibrate.md, "A world frame: `camnet calibrate frame`").

A solve's poses are in the reference camera's frame (`calib`). Three ways to set `T_world_calib`, z up from the
floor, x along an axis on the floor, the origin on the floor:

* **wand on the floor** (`frame_from_wand_on_floor`): the wand laid still on the floor in two or more placements.
  All their LEDs fit the floor plane; the first placement's LED 1 is the origin and LED 1 → LED 2 the +x axis.
  z points to the side of the floor the cameras are on.
* **marked points** (`frame_from_marked_points`): an L-frame or any three marks: the origin, a point on +x and a
  point in the xy plane on the +y side (z = x × y, right-handed, as on an L-frame's long and short arms).
* **the wand's lowest positions** (`frame_from_lowest_wand`): a wanding session in which the wand touched the
  floor in several places. The floor is the supporting plane of the LED positions' lower envelope (the convex
  hull's facet on which the most positions lie within their own uncertainty, refitted by SVD); "down" is taken
  from the cameras (their mean image-up direction, cameras mounted roughly level). The axis: the viewing
  direction of one camera projected onto the floor, the origin below that camera.

Marked points and placements are static: each is triangulated from all of its sightings at once (N-view DLT and
Gauss-Newton, camnet/geometry/triangulation.py). Every function here is pure (numbers in, numbers out); the files
are read by `run_frame`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from camnet.calib.formats import Calibration, CameraPose, Observations, sorted_ids
from camnet.errors import InputError
from camnet.geometry import se3
from camnet.geometry.camera import PinholeCamera
from camnet.geometry.triangulation import depths, refine_point, triangulate_dlt

METHODS = ("wand_on_floor", "marked_points", "lowest_wand")
# χ²(2) 99.9 %: a sighting of a static point beyond it (in units of the robust σ of that point's sightings) is
# rejected once, as the solve gates its LED sightings
_GATE_CHI2 = 13.82
# the plane needs points off one line: the second principal spread at least this fraction of the first. At 0.1 the
# tilt about the long direction is determined ten times less well than about the short one
_MIN_SPREAD_RATIO = 0.1
# three marks closer than this to one line (angle at the origin between x and the plane point) are refused
_MIN_MARK_ANGLE_DEG = 5.0
# a placement whose triangulated LED distance is off the wand length by more than this is not the wand
_WAND_LENGTH_TOLERANCE = 0.1


@dataclass
class StaticPoint:
    """One marked point (or one LED of a still wand), triangulated from all its sightings."""

    position: np.ndarray  # (3,) in the calibration's frame, m
    cameras: list[str]  # the cameras whose sightings were used
    sightings: int  # used (inliers)
    rejected: int  # beyond the 99.9 % gate
    rms_px: float  # per-coordinate RMS of the used sightings


@dataclass
class WorldFrame:
    """`T_world_calib` and how it was set."""

    T_world_calib: np.ndarray  # 4×4: x_world = T_world_calib @ x_calib
    method: str  # one of METHODS
    description: str  # a sentence: what defines z, x and the origin
    figures: dict = field(default_factory=dict)  # JSON-safe figures of the fit (m, deg, counts)
    notes: list[str] = field(default_factory=list)


# --------------------------------------------------------------------------------------------
# Static points from observations
# --------------------------------------------------------------------------------------------
def triangulate_static(obs: Observations, intrinsics: dict[str, PinholeCamera], calibration: Calibration,
                       led: int = 1, *, source: str = "observations") -> StaticPoint:
    """The point LED `led` (1 or 2) marks in every row of `obs`, seen by the calibration's cameras. Needs two
    cameras; rows of cameras the calibration does not hold are left out."""
    uv_all = obs.uv1 if led == 1 else obs.uv2
    seen = np.isfinite(uv_all[:, 0])
    T_cw, xy, f_px, cam_of = [], [], [], []
    for cid in sorted_ids(obs.camera_id[seen]):
        if cid not in calibration.cameras or cid not in intrinsics:
            continue
        sel = seen & (obs.camera_id == cid)
        k = intrinsics[cid]
        xy.append(k.undistort_pixels(uv_all[sel]))
        n = int(sel.sum())
        T_cw.append(np.repeat(se3.inverse(calibration.cameras[cid].T_world_camera)[None], n, axis=0))
        f_px.append(np.repeat([[k.fx, k.fy]], n, axis=0))
        cam_of += [cid] * n
    cams = sorted_ids(set(cam_of))
    if len(cams) < 2:
        seen_by = sorted_ids(obs.camera_id[seen])
        raise InputError(f"LED {led} is seen by {len(cams)} calibrated camera(s) "
                         f"({', '.join(cams) or 'none'}; cameras with rows: {', '.join(seen_by) or 'none'}); a "
                         "point is triangulated from two or more", where=source)
    T = np.concatenate(T_cw)
    x = np.concatenate(xy)
    f = np.concatenate(f_px)
    cam_arr = np.asarray(cam_of, dtype=object)
    keep = np.ones(len(x), dtype=bool)
    X = _triangulate(T, x)
    e = _residuals_px(T, x, f, X)
    r = np.linalg.norm(e, axis=1)
    sigma = float(np.median(r)) / math.sqrt(2 * math.log(2))  # the median of |e| is 1.1774 σ for 2-D Gaussian noise
    if sigma > 0:
        keep = r**2 <= _GATE_CHI2 * sigma**2
        if len(set(cam_arr[keep])) >= 2 and not keep.all():
            X = _triangulate(T[keep], x[keep])
            e = _residuals_px(T, x, f, X)
        else:
            keep[:] = True
    if np.median([depths(Ti, X) for Ti in T[keep]]) <= 0:
        raise InputError(f"LED {led} triangulates behind its cameras: these observations do not fit the "
                         "calibration (another network, or the cameras moved)", where=source)
    used = sorted_ids(set(cam_arr[keep]))
    return StaticPoint(X, used, int(keep.sum()), int((~keep).sum()),
                       float(np.sqrt(np.mean(e[keep] ** 2))))


def _triangulate(T_cams_world: np.ndarray, xy: np.ndarray) -> np.ndarray:
    return refine_point(T_cams_world, xy, triangulate_dlt(T_cams_world, xy), iterations=10)


def _residuals_px(T_cams_world: np.ndarray, xy: np.ndarray, f_px: np.ndarray, X: np.ndarray) -> np.ndarray:
    p = np.einsum("nij,j->ni", T_cams_world[:, :3, :3], X) + T_cams_world[:, :3, 3]
    return (p[:, :2] / p[:, 2:3] - xy) * f_px


# --------------------------------------------------------------------------------------------
# Geometry
# --------------------------------------------------------------------------------------------
def fit_plane(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares plane by SVD: (unit normal, centroid, singular values / sqrt(n), i.e. the RMS spread along
    the principal directions, the last one the RMS distance from the plane)."""
    P = np.asarray(points, dtype=float)
    c = P.mean(axis=0)
    _, s, Vt = np.linalg.svd(P - c, full_matrices=False)
    return Vt[2], c, s / math.sqrt(len(P))


def cameras_up(calibration: Calibration) -> tuple[np.ndarray, float]:
    """The cameras' mean image-up direction (−y of each camera) in the calibration's frame, as a unit vector,
    and the length of the mean of the unit vectors (1: all agree; near 0: no common up)."""
    ups = np.array([-np.asarray(p.R_world_camera, float)[:, 1] for p in calibration.cameras.values()])
    m = ups.mean(axis=0)
    n = float(np.linalg.norm(m))
    return (m / n if n > 0 else m), n


def frame_from_floor(up: np.ndarray, floor_point: np.ndarray, origin: np.ndarray, x_dir: np.ndarray
                     ) -> np.ndarray:
    """T_world_calib of the frame with z = `up` (the floor's normal), the origin `origin` dropped onto the floor
    plane through `floor_point`, and x along `x_dir` projected onto the floor."""
    z = np.asarray(up, float) / np.linalg.norm(up)
    o = np.asarray(origin, float) - float(z @ (np.asarray(origin, float) - floor_point)) * z
    x = np.asarray(x_dir, float) - float(z @ x_dir) * z
    nx = float(np.linalg.norm(x))
    if nx < 1e-9 * max(1.0, float(np.linalg.norm(x_dir))):
        raise InputError("the x axis is perpendicular to the floor: it has no direction on the floor")
    x /= nx
    T_calib_world = np.eye(4)
    T_calib_world[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T_calib_world[:3, 3] = o
    return se3.inverse(T_calib_world)


def _up_toward_cameras(normal: np.ndarray, point: np.ndarray, calibration: Calibration) -> tuple[np.ndarray, int]:
    """The normal's sign that puts most camera centres above the plane; with how many are below it then."""
    h = np.array([float(normal @ (p.t_world_camera - point)) for p in calibration.cameras.values()])
    sign = 1.0 if np.sum(h > 0) >= np.sum(h < 0) else -1.0
    return sign * normal, int(np.sum(sign * h < 0))


# --------------------------------------------------------------------------------------------
# The three methods
# --------------------------------------------------------------------------------------------
def frame_from_wand_on_floor(placements: list[tuple[np.ndarray, np.ndarray]], calibration: Calibration, *,
                             led_height_m: float = 0.0, tolerance_m: float = 0.02) -> WorldFrame:
    """The wand laid on the floor: `placements` are (LED 1, LED 2) positions in the calibration's frame, two or
    more. The floor is the plane of all the LEDs (lowered by `led_height_m`, the LEDs' centres above the floor
    when the wand lies on it); the first placement gives the origin (its LED 1) and +x (towards its LED 2)."""
    if len(placements) < 2:
        raise InputError(f"{len(placements)} wand placement(s): the wand on the floor gives a line; the floor "
                         "plane needs a second placement off that line (two or more)", where="--wand-on-floor")
    L = calibration.wand_length_m
    for i, (a, b) in enumerate(placements):
        d = float(np.linalg.norm(np.asarray(b) - a))
        if math.isfinite(L) and L > 0 and abs(d - L) > _WAND_LENGTH_TOLERANCE * L:
            raise InputError(f"placement {i + 1}: its LEDs triangulate {d:.4f} m apart, the wand is {L:g} m "
                             f"(beyond {_WAND_LENGTH_TOLERANCE:.0%}): not this wand, or a calibration of another "
                             "network", where="--wand-on-floor")
    P = np.array([p for pl in placements for p in pl], dtype=float)
    normal, c, s = fit_plane(P)
    if s[1] < _MIN_SPREAD_RATIO * s[0]:
        raise InputError(f"the {len(placements)} placements lie along one line (RMS spread {s[0]:.3f} m along it, "
                         f"{s[1]:.3f} m across): lay the wand in another direction or place", where="--wand-on-floor")
    off = np.abs((P - c) @ normal)
    if off.max() > tolerance_m:
        raise InputError(f"the placements' LEDs are not on one plane: {off.max() * 1e3:.1f} mm from their best "
                         f"plane (tolerance {tolerance_m * 1e3:g} mm, --tolerance-m)", where="--wand-on-floor")
    up, below = _up_toward_cameras(normal, c, calibration)
    a0, b0 = placements[0]
    T = frame_from_floor(up, c - led_height_m * up, a0, np.asarray(b0) - a0)
    notes = [] if not below else [f"{below} camera(s) lie below the floor plane"]
    return WorldFrame(T, "wand_on_floor",
                      "z up from the floor through the wand's placements (towards the cameras), origin at the "
                      "first placement's LED 1, x towards its LED 2",
                      {"placements": len(placements), "floor_rms_m": float(s[2]), "floor_max_m": float(off.max()),
                       "led_height_m": led_height_m, "wand_lengths_m": [float(np.linalg.norm(np.asarray(b) - a))
                                                                         for a, b in placements]}, notes)


def frame_from_marked_points(origin: np.ndarray, x_point: np.ndarray, plane_point: np.ndarray,
                             calibration: Calibration, *, led_height_m: float = 0.0) -> WorldFrame:
    """Three marks (an L-frame's corner, a point of its long arm, a point of its short arm): the origin, +x, and
    the xy plane with the plane point on the +y side; z = x × y. `led_height_m`: the marks' centres above the
    surface they mark."""
    o, xp, pp = (np.asarray(v, float) for v in (origin, x_point, plane_point))
    x, v = xp - o, pp - o
    lx, lv = float(np.linalg.norm(x)), float(np.linalg.norm(v))
    if min(lx, lv) < 1e-6:
        raise InputError(f"the marks coincide (origin to x point {lx:.4f} m, origin to plane point {lv:.4f} m)",
                         where="--origin")
    ang = math.degrees(math.acos(np.clip(abs(float(x @ v)) / (lx * lv), -1.0, 1.0)))
    if ang < _MIN_MARK_ANGLE_DEG:
        raise InputError(f"the three marks are collinear: the plane point is {ang:.2f}° off the x axis' line "
                         f"(at least {_MIN_MARK_ANGLE_DEG:g}°): put it to the side of the x axis",
                         where="--plane-point")
    z = np.cross(x, v)
    z /= np.linalg.norm(z)
    T = frame_from_floor(z, o - led_height_m * z, o - led_height_m * z, x)
    _, below = _up_toward_cameras(z, o, calibration)
    notes = []
    if below > len(calibration.cameras) / 2:
        notes.append(f"{below} of {len(calibration.cameras)} cameras lie below the marks' plane (z = x × y points "
                     "away from them): was the plane point on the −y side?")
    return WorldFrame(T, "marked_points",
                      "z = x × y of three marks: origin at the first, x towards the second, the third in the xy "
                      "plane on the +y side",
                      {"origin_to_x_m": lx, "origin_to_plane_point_m": lv, "angle_deg": ang,
                       "led_height_m": led_height_m}, notes)


def axis_from_camera(T_calib_cam: np.ndarray, up: np.ndarray) -> tuple[np.ndarray, str]:
    """The camera's viewing direction on the floor (its z projected); within 10° of vertical, its image-up (−y)
    projected instead. Returns the direction and which was used."""
    R = np.asarray(T_calib_cam, float)[:3, :3]
    for v, what in ((R[:, 2], "viewing direction"), (-R[:, 1], "image-up direction")):
        h = v - float(up @ v) * up
        if np.linalg.norm(h) > math.sin(math.radians(10.0)):
            return h / np.linalg.norm(h), what
    raise InputError("the axis camera's viewing and image-up directions are both vertical")  # not for a rotation


def led_covariances(fit, calibration: Calibration, intrinsics: dict[str, PinholeCamera]) -> np.ndarray:
    """The covariance (m²) of every LED position of a `solve.fit_wand` result, (frames, 2, 3, 3): σ̂² (ΣJᵀJ)⁻¹
    over the LED's inlier sightings, J the pinhole projection's Jacobian in pixels at the fitted position. The LED
    counts as triangulated on its own (without the wand-length link to the other LED), so this bounds the fit's
    own covariance from above. NaN where fewer than two inlier views saw the LED."""
    F = len(fit.led_world_m)
    A = np.zeros((F, 2, 3, 3))
    n_views = np.zeros((F, 2), dtype=np.int64)
    for i, cid in enumerate(fit.camera_ids):
        sel = fit.inlier & (fit.camera == i)
        if not sel.any():
            continue
        T_cw = se3.inverse(calibration.cameras[cid].T_world_camera)
        R, t = T_cw[:3, :3], T_cw[:3, 3]
        k = intrinsics[cid]
        fr, led = fit.frame[sel], fit.led[sel]
        p = fit.led_world_m[fr, led] @ R.T + t
        z = p[:, 2:3]
        J = np.stack([k.fx / z * (R[0] - p[:, 0:1] / z * R[2]), k.fy / z * (R[1] - p[:, 1:2] / z * R[2])], axis=1)
        np.add.at(A, (fr, led), np.einsum("nai,naj->nij", J, J))
        np.add.at(n_views, (fr, led), 1)
    cov = np.full((F, 2, 3, 3), np.nan)
    ok = n_views >= 2
    cov[ok] = fit.sigma_px**2 * np.linalg.inv(A[ok])
    return cov


def _places(P: np.ndarray, support: np.ndarray, up: np.ndarray, radius_m: float, min_count: int
            ) -> list[np.ndarray]:
    """Indices of the groups of supported positions (single linkage at `radius_m` on the floor) that are compact
    (every member within `radius_m` of the group's centre) and have `min_count` members or more."""
    from scipy.cluster.hierarchy import fcluster, linkage

    idx = np.flatnonzero(support)
    if len(idx) < min_count:
        return []
    if len(idx) == 1:
        return [idx]
    Q = P[idx] - np.outer(P[idx] @ up, up)  # on the floor: heights do not split a place
    labels = fcluster(linkage(Q, method="single"), t=radius_m, criterion="distance")
    out = []
    for lab in np.unique(labels):
        members = idx[labels == lab]
        q = Q[labels == lab]
        if len(members) >= min_count and np.linalg.norm(q - q.mean(axis=0), axis=1).max() <= radius_m:
            out.append(members)
    return out


def _variance_along(normals: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """nᵀ C n for every normal (k, 3) and covariance (n, 3, 3): (k, n)."""
    iu = ([0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2])
    c6 = cov[:, iu[0], iu[1]]
    n = normals
    n6 = np.column_stack([n[:, 0] ** 2, n[:, 1] ** 2, n[:, 2] ** 2, 2 * n[:, 0] * n[:, 1], 2 * n[:, 0] * n[:, 2],
                          2 * n[:, 1] * n[:, 2]])
    return n6 @ c6.T


def frame_from_lowest_wand(led_world_m: np.ndarray, led_cov_m2: np.ndarray, calibration: Calibration, *,
                           flatness_m: float = 0.003, band_sigma: float = 3.0, max_rms_sigma: float = 1.3,
                           place_frames: int = 5, place_radius_m: float = 0.02, led_height_m: float = 0.0,
                           axis_camera: str | None = None, max_tilt_deg: float = 45.0) -> WorldFrame:
    """The floor from the lower envelope of a wanding session's LED positions (`led_world_m`, (n, 3) in the
    calibration's frame, with their covariances `led_cov_m2`, (n, 3, 3)), "up" from the cameras.

    The floor is the plane below all positions on which the most of them lie within `band_sigma` × their own
    height uncertainty (the position's σ along the normal and the floor's unevenness `flatness_m`, RMS, added in
    quadrature): the convex hull's downward facets are the candidates, the best one is refitted by SVD to its
    positions until they stay the same. Of these, the floor keeps the **places**: groups of at least
    `place_frames` positions within `place_radius_m` of their centre (the wand held still on the floor a moment);
    a stretch of the wand's path that passes through the band is a chain, not a place. It is refused with fewer
    than three places, when the places lie along one line, or when their positions' heights scatter more than
    `max_rms_sigma` × their uncertainty (positions on a plane scatter as their noise, RMS ≤ 1 σ).

    Assumes: the wand touched the floor in several places spread over an area (not along one line); nothing was
    seen below the floor; the cameras are mounted roughly level, so that their mean image-up is within
    `max_tilt_deg` of the floor's normal (it decides which hull facets can be the floor and which side is up).
    The x axis is `axis_camera`'s (default: the reference camera) viewing direction projected onto the floor, the
    origin the point of the floor below it."""
    P = np.asarray(led_world_m, dtype=float).reshape(-1, 3)
    C = np.asarray(led_cov_m2, dtype=float).reshape(-1, 3, 3)
    ok = np.isfinite(P).all(axis=1) & np.isfinite(C).all(axis=(1, 2))
    P, C = P[ok], C[ok]
    up0, agree = cameras_up(calibration)
    if agree < 0.5:
        raise InputError(f"the cameras do not agree on which way is up (their mean image-up has length "
                         f"{agree:.2f} of 1; at least 0.5 needed): gravity cannot be taken from them; set the frame "
                         "with --wand-on-floor or marked points", where="--lowest-wand")
    if len(P) < 3 * place_frames:
        raise InputError(f"{len(P)} LED positions; three places of {place_frames} need {3 * place_frames}",
                         where="--lowest-wand")
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(P)
    except QhullError as e:
        raise InputError(f"the LED positions span no volume ({str(e).splitlines()[0]})",
                         where="--lowest-wand") from None
    eq = hull.equations  # outward normal n and offset d: n·p + d ≤ 0 inside
    cand = eq[eq[:, :3] @ up0 < -math.cos(math.radians(max_tilt_deg))]
    if not len(cand):
        raise InputError(f"no face of the LED positions' hull faces down within {max_tilt_deg:g}° of the cameras' "
                         "down direction", where="--lowest-wand")
    counts = np.zeros(len(cand), dtype=np.int64)
    for i in range(0, len(cand), 256):  # (facets × positions) in slices: memory stays at 256 · n
        e = cand[i:i + 256]
        band = band_sigma * np.sqrt(_variance_along(e[:, :3], C) + flatness_m**2)
        counts[i:i + 256] = np.sum(P @ e[:, :3].T + e[:, 3] >= -band.T, axis=0)
    best = cand[int(np.argmax(counts))]
    up, c = -best[:3], -best[3] * best[:3]  # a point of the facet's plane: n·p = -d
    support = np.zeros(len(P), dtype=bool)
    for _ in range(10):  # refit on the positions within the band, until the band keeps the same positions
        sig = np.sqrt(_variance_along(up[None], C)[0] + flatness_m**2)
        new = np.abs((P - c) @ up) <= band_sigma * sig
        if new.sum() < 3 or np.array_equal(new, support):
            break
        support = new
        n, c, s = fit_plane(P[support])
        up = n if n @ up > 0 else -n
    places = _places(P, support, up, place_radius_m, place_frames)
    if len(places) < 3:
        raise InputError(f"the lowest LED positions do not form a floor: {int(support.sum())} lie on the lowest "
                         f"plane within {band_sigma:g} σ of their height, in {len(places)} place(s) where the wand "
                         f"stood still for {place_frames} frames or more (within {place_radius_m * 1e3:g} mm; at "
                         "least 3 needed): touch the floor in several places, holding the wand still a moment",
                         where="--lowest-wand")
    support = np.zeros(len(P), dtype=bool)
    support[np.concatenate(places)] = True
    n_sup = int(support.sum())
    n, c, s = fit_plane(P[support])
    up = n if n @ up > 0 else -n
    sig = np.sqrt(_variance_along(up[None], C)[0] + flatness_m**2)
    h = (P - c) @ up
    rms_sigma = float(np.sqrt(np.mean((h[support] / sig[support]) ** 2)))
    if rms_sigma > max_rms_sigma:
        raise InputError(f"the lowest LED positions do not form a floor: the {n_sup} in the {len(places)} places "
                         f"scatter {rms_sigma:.2f} σ about their plane (at most {max_rms_sigma:g}; a floor the wand "
                         f"touched: ≤ 1), or the floor is less flat than --floor-flatness-m {flatness_m:g}",
                         where="--lowest-wand")
    centres = np.array([P[i].mean(axis=0) for i in places])
    _, _, sc = fit_plane(centres)
    if sc[1] < _MIN_SPREAD_RATIO * sc[0]:
        raise InputError(f"the {len(places)} places the wand touched the floor lie along one line (RMS spread "
                         f"{sc[0]:.3f} m along it, {sc[1]:.3f} m across): touch the floor in places off that line",
                         where="--lowest-wand")
    below = int(np.sum(h < -band_sigma * sig))
    tilt = math.degrees(math.acos(np.clip(float(up @ up0), -1.0, 1.0)))
    if tilt > max_tilt_deg:
        raise InputError(f"the floor found is {tilt:.1f}° from the cameras' up (at most {max_tilt_deg:g}°)",
                         where="--lowest-wand")
    cam = calibration.reference_camera if axis_camera is None else str(axis_camera)
    if cam not in calibration.cameras:
        raise InputError(f"camera {cam!r} is not in the calibration", where="--axis-camera")
    T_calib_cam = calibration.cameras[cam].T_world_camera
    x_dir, what = axis_from_camera(T_calib_cam, up)
    T = frame_from_floor(up, c - led_height_m * up, T_calib_cam[:3, 3], x_dir)
    notes = []
    if below:
        notes.append(f"{below} LED position(s) lie more than {band_sigma:g} σ below the floor found")
    return WorldFrame(T, "lowest_wand",
                      f"z up from the floor under the wand's lowest positions (up: the cameras' side), origin below "
                      f"camera {cam}, x along its {what} on the floor",
                      {"floor_positions": n_sup, "positions": len(P), "floor_rms_m": float(s[2]),
                       "floor_rms_sigma": rms_sigma, "places": len(places),
                       "floor_spread_m": [float(sc[0]), float(sc[1])],
                       "below_floor": below, "tilt_from_cameras_up_deg": tilt, "cameras_up_agreement": agree,
                       "flatness_m": flatness_m, "led_height_m": led_height_m, "axis_camera": cam}, notes)


# --------------------------------------------------------------------------------------------
# Applying a frame
# --------------------------------------------------------------------------------------------
def apply_world_frame(calibration: Calibration, frame: WorldFrame, *, source: str | None = None) -> Calibration:
    """The calibration with every pose and covariance in the frame's world. A calibration already in a chosen
    world keeps one `T_world_calib` from its solve's frame: the two transforms compose."""
    T = np.asarray(frame.T_world_calib, float)
    R = T[:3, :3]
    Rb = np.zeros((6, 6))
    Rb[:3, :3] = Rb[3:, 3:] = R
    cams = {}
    for cid, p in calibration.cameras.items():
        T_new = T @ p.T_world_camera
        cov = None if p.covariance is None else Rb @ np.asarray(p.covariance, float) @ Rb.T
        cams[cid] = CameraPose(T_new[:3, :3], T_new[:3, 3], cov, p.extra)
    prev = calibration.world_frame
    T_total = T if prev is None else T @ np.asarray(prev["T_world_calib"], float)
    block = {"method": frame.method, "description": frame.description,
             "T_world_calib": T_total.tolist(),
             "calib_frame": (prev or {}).get("calib_frame", f"camera {calibration.reference_camera}"),
             "figures": frame.figures}
    if source:
        block["from"] = source
    if frame.notes:
        block["notes"] = list(frame.notes)
    return Calibration(calibration.reference_camera, calibration.wand_length_m, cams, calibration.uncalibrated,
                       calibration.summary, block)


def world_frame_of(path: str | Path) -> dict:
    """The `world_frame` block of a calibration JSON written by `camnet calibrate frame`."""
    from camnet.calib.formats import read_calibration

    cal = read_calibration(path)
    if cal.world_frame is None:
        raise InputError("has no world_frame (write one with `camnet calibrate frame`)", where=str(path))
    return cal.world_frame


def reframe(calibration: Calibration, world_frame: dict, *, source: str) -> Calibration:
    """The calibration (in its reference camera's frame, as a solve or the live network gives it) moved into the
    world of `world_frame` (another calibration's block, set in the frame of the same reference camera)."""
    if calibration.world_frame is not None:
        raise InputError("the calibration is already in a chosen world frame", where=source)
    ref = calibration.reference_camera
    want = world_frame.get("calib_frame", "")
    if want != f"camera {ref}":
        raise InputError(f"the world frame was set in the frame of {want or 'an unknown frame'}, this calibration is "
                         f"in the frame of camera {ref}", where=source)
    p = calibration.cameras.get(ref)
    if p is None or np.abs(p.T_world_camera - np.eye(4)).max() > 1e-6:
        raise InputError(f"camera {ref}'s pose is not the identity: the calibration is not in its frame",
                         where=source)
    frame = WorldFrame(np.asarray(world_frame["T_world_calib"], float), str(world_frame.get("method", "")),
                       str(world_frame.get("description", "")), dict(world_frame.get("figures", {})),
                       list(world_frame.get("notes", [])))
    return apply_world_frame(calibration, frame, source=source)


# --------------------------------------------------------------------------------------------
# Files (`camnet calibrate frame`)
# --------------------------------------------------------------------------------------------
def run_frame(calibration: str | Path, output: str | Path, *, intrinsics: str | Path | None = None,
              wand_on_floor: list[Path] | None = None, origin: Path | None = None, x_point: Path | None = None,
              plane_point: Path | None = None, lowest_wand: Path | None = None, led_height_m: float = 0.0,
              tolerance_m: float = 0.02, axis_camera: str | None = None, sync_tolerance_s: float = 1e-3,
              place_frames: int = 5, flatness_m: float = 0.003) -> str:
    """Read the calibration and the frame's observations, set the frame by the one method given, write the
    calibration JSON in it; returns the report."""
    from camnet.calib.formats import read_observations, write_calibration
    from camnet.export import calibration_from_files

    marks = (origin, x_point, plane_point)
    given = [bool(wand_on_floor), any(m is not None for m in marks), lowest_wand is not None]
    if sum(given) != 1:
        raise InputError("give exactly one way to set the frame: --wand-on-floor FILE (two or more), --origin, "
                         "--x-point and --plane-point, or --lowest-wand FILE", where="calibrate frame")
    if led_height_m < 0 or tolerance_m <= 0 or flatness_m < 0:
        raise InputError(f"--led-height-m and --floor-flatness-m must be ≥ 0 and --tolerance-m > 0, found "
                         f"{led_height_m:g}, {flatness_m:g} and {tolerance_m:g}", where="calibrate frame")
    cal, intr = calibration_from_files(calibration, intrinsics)
    missing = [c for c in sorted_ids(cal.cameras) if c not in intr]
    if len(missing) == len(cal.cameras):
        raise InputError("no intrinsics for the calibration's cameras: give --intrinsics", where=str(calibration))
    lines: list[str] = []
    if wand_on_floor:
        placements = []
        for path in wand_on_floor:
            obs = read_observations(path)
            a = triangulate_static(obs, intr, cal, 1, source=str(path))
            b = triangulate_static(obs, intr, cal, 2, source=str(path))
            placements.append((a.position, b.position))
            lines.append(f"{path}: LEDs from {a.sightings} and {b.sightings} sightings of {len(a.cameras)} and "
                         f"{len(b.cameras)} cameras, RMS {a.rms_px:.2f} and {b.rms_px:.2f} px, "
                         f"{np.linalg.norm(b.position - a.position):.4f} m apart")
        frame = frame_from_wand_on_floor(placements, cal, led_height_m=led_height_m, tolerance_m=tolerance_m)
        src = ", ".join(str(p) for p in wand_on_floor)
    elif lowest_wand is None:
        if any(m is None for m in marks):
            raise InputError("marked points need all three of --origin, --x-point and --plane-point",
                             where="calibrate frame")
        pts = []
        for name, path in zip(("origin", "x point", "plane point"), marks, strict=True):
            p = triangulate_static(read_observations(path), intr, cal, 1, source=str(path))
            pts.append(p.position)
            lines.append(f"{name} ({path}): {p.sightings} sightings of {len(p.cameras)} cameras, RMS "
                         f"{p.rms_px:.2f} px, {p.rejected} rejected")
        frame = frame_from_marked_points(*pts, cal, led_height_m=led_height_m)
        src = ", ".join(str(p) for p in marks)
    else:
        from camnet.calib.solve import SolveOptions, fit_wand

        fit = fit_wand(read_observations(lowest_wand), intr, cal, SolveOptions(sync_tolerance_s=sync_tolerance_s),
                       source=str(lowest_wand))
        frame = frame_from_lowest_wand(fit.led_world_m, led_covariances(fit, cal, intr), cal,
                                       flatness_m=flatness_m, place_frames=place_frames, led_height_m=led_height_m,
                                       axis_camera=axis_camera)
        src = str(lowest_wand)
    out = apply_world_frame(cal, frame, source=src)
    write_calibration(output, out)
    R = frame.T_world_calib[:3, :3]
    rot_deg = math.degrees(math.acos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0)))
    figs = ", ".join(f"{k} {_fmt(v)}" for k, v in frame.figures.items())
    lines += [f"world frame ({frame.method}): {frame.description}", f"  {figs}",
              f"  T_world_calib: rotation {rot_deg:.3f}°, translation "
              f"{np.array2string(frame.T_world_calib[:3, 3], precision=4)} m"]
    lines += [f"note: {n}" for n in frame.notes]
    lines.append(f"{len(out.cameras)} camera(s) written in the world frame: {output}")
    return "\n".join(lines)


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)
