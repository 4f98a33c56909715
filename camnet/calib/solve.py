"""The central wand solve: every camera's pose in one metric frame, with covariances.

1. frames from timestamps (rows within `sync_tolerance_s` are one frame);
2. a maximum spanning tree of cameras by shared two-LED frames, grown from the reference (Prim), each edge's
   relative pose from `twoview.estimate_pair` (5-point RANSAC, cheirality, wand-length scale, two-view
   adjustment); an edge whose pair fails is skipped and the next best taken. Given a previous calibration
   (`initial`), the cameras whose previous pose agrees with the observations start there, scaled to the wand
   length, and the tree grows from all of them;
3. the initial wand positions by N-view triangulation;
4. a sparse bundle adjustment over all poses and wand positions (wand length exact, Huber loss), then
   outlier rejection (leverage-standardised residuals beyond the 99.9 % χ²(2) gate) and re-solve until stable;
5. per-camera 6×6 covariances from the normal matrix; reprojection RMS, outliers and the wand score.

See docs/calibrate.md for the choices and what each reported figure means.
"""

from __future__ import annotations

import heapq
import logging
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from camnet.calib.bundle import INTRINSIC_SLOTS, BAResult, BAState, WandBundleAdjuster, WandObservations, rms_px
from camnet.calib.formats import (
    Calibration,
    CameraPose,
    Observations,
    group_frames,
    read_intrinsics_marked,
    read_observations,
    sorted_ids,
    write_calibration,
    write_intrinsics,
)
from camnet.calib.twoview import OUTLIER_CHI2_2DOF, PairFailure, estimate_pair
from camnet.errors import CalibrationError, InputError
from camnet.geometry import resection, se3
from camnet.geometry.camera import PinholeCamera
from camnet.geometry.triangulation import triangulate_dlt

log = logging.getLogger(__name__)


# frames (both LEDs seen with at least one other camera) a camera needs for each intrinsic it estimates
MIN_INTRINSICS_FRAMES = {"focal": 30, "principal_point": 100, "k1": 100}


@dataclass
class SolveOptions:
    sync_tolerance_s: float = 1e-3
    min_shared_frames: int = 8  # two-LED frames a pair must share to be an edge of the camera graph
    reference: str | None = None  # default: lowest ID of the largest linkable group
    sigma_px: float | None = None  # pixel noise; None = estimated from the residuals
    max_pair_frames: int = 150  # frames per pairwise initialisation (spread over time; the BA refines)
    outlier_rounds: int = 5
    progress: bool = False
    seed: int = 0
    # a previous pose whose median reprojection residual (its LEDs triangulated by the other previous poses),
    # as an angle (atan(px / fx)), exceeds this does not seed the solve: the camera is initialised from its pairs. The
    # adjustment converges from much further (from 20° off on room12); the gate only keeps out cameras that moved
    initial_gate_deg: float = 5.0
    # camera id -> the intrinsics the adjustment estimates for it (of bundle.INTRINSIC_SLOTS: "focal",
    # "principal_point", "k1"), from the given values as the start; docs/calibrate.md "Unknown intrinsics"
    estimate: dict[str, tuple[str, ...]] = field(default_factory=dict)
    # frames in which a camera with estimated intrinsics sees both LEDs together with another camera, per slot
    min_intrinsics_frames: dict[str, int] = field(default_factory=lambda: dict(MIN_INTRINSICS_FRAMES))
    # an estimated focal length whose σ (from the covariance) exceeds this fraction of it is not determined
    max_focal_sigma_rel: float = 0.01
    # a camera whose intrinsics the data do not determine: False refuses the solve (InputError), True leaves the
    # camera out as uncalibrated with the reason
    leave_out_undetermined: bool = False
    # a camera whose focal length is estimated joins the tree at the focal length that fits its pair best
    # (`_focal_search`); False: at its start (docs/calibrate.md says what that costs from ±20 %)
    focal_search: bool = True
    # free-running cameras (docs/calibrate.md): "auto" estimates each camera's clock offset when the timestamps do
    # not group into shared frames (fewer than half of the rows share a frame with another camera), "estimate"
    # always, "shared" never (the timestamps are one clock)
    clock_offsets: str = "auto"
    # camera id -> its clock offset (s, stamp − the reference's clock) when known: resampled with these, not
    # estimated
    clock_offsets_s: dict[str, float] | None = None
    max_clock_offset_s: float = 1.0  # the largest |offset difference| of two cameras the pair search considers
    resample_rate_hz: float | None = None  # the common instants' rate; None: the lowest camera rate
    max_gap_periods: float = 2.5  # a track is interpolated between frames at most this many periods apart
    clock_tol_s: float = 5e-5  # offsets moving less than this in a round end the refinement
    clock_rounds: int = 8  # most solves of the refinement
    max_clock_sigma_s: float = 2e-3  # an offset with a larger σ is not determined
    min_clock_sightings: int = 60  # LED sightings (inliers) an offset is refined on, at least


@dataclass
class CameraReport:
    observations_used: int = 0  # LED sightings that are inliers of the final solve
    outliers_rejected: int = 0
    reprojection_rms_px: float = math.nan  # per coordinate, inliers
    frames_seen: int = 0
    # with estimated intrinsics: the start, the estimate, its σ, and the frames / other cameras that determine it
    intrinsics: dict | None = None


@dataclass
class SolveResult:
    calibration: Calibration
    per_camera: dict[str, CameraReport]
    wand_score_pct: float
    sigma_px: float
    residual_rms_px: float  # per coordinate over all inliers
    frames_used: int
    outliers_rejected: int
    time_s: float
    ba: BAResult | None = None
    notes: list[str] = field(default_factory=list)
    # per input row and LED (n, 2): 0 not seen, 1 inlier, 2 rejected as an outlier, 3 not used (its camera is
    # uncalibrated or its frame lacks a second view of an LED)
    led_status: np.ndarray | None = None
    # index maps for tests / reuse
    camera_index: dict[str, int] = field(default_factory=dict)
    # the calibrated cameras' intrinsics: as given, or as estimated (SolveOptions.estimate)
    intrinsics: dict[str, PinholeCamera] = field(default_factory=dict)
    # the fitted wand of each frame the adjustment used: its time (s, the timestamps' clock) and LED 1, LED 2 in the
    # reference camera's frame (m)
    wand_times_s: np.ndarray | None = None
    wand_led_world_m: np.ndarray | None = None
    # free-running cameras: camera id -> {"offset_s", "sigma_offset_s", "rate_hz", "sightings", "estimated"}
    clocks: dict[str, dict] | None = None


class _Progress:
    """A rich progress display on stderr when asked for; nothing otherwise."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self._p = None
        self._task = None

    def __enter__(self):
        if self.enabled:
            from rich.console import Console
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

            self._p = Progress(TextColumn("{task.description}"), BarColumn(),
                               TextColumn("{task.completed}/{task.total}"), TimeElapsedColumn(),
                               console=Console(stderr=True), transient=False)
            self._p.__enter__()
        return self

    def stage(self, description: str, total: int) -> None:
        if self._p is not None:
            self._task = self._p.add_task(description, total=total)

    def advance(self, n: int = 1) -> None:
        if self._p is not None and self._task is not None:
            self._p.advance(self._task, n)

    def __exit__(self, *exc):
        if self._p is not None:
            self._p.__exit__(*exc)
        return False


# --------------------------------------------------------------------------------------------
def _validate(obs: Observations, intrinsics: dict[str, PinholeCamera], wand_length_m: float,
              source: str) -> None:
    if not (isinstance(wand_length_m, (int, float)) and math.isfinite(wand_length_m) and wand_length_m > 0):
        raise InputError(f"the wand length must be a number > 0 (metres), got {wand_length_m!r}",
                         where="--wand-length")
    missing = [c for c in obs.camera_ids if c not in intrinsics]
    if missing:
        first = missing[0]
        line = None
        if obs.line is not None:
            line = int(obs.line[np.flatnonzero(obs.camera_id == first)[0]])
        where = f"{source}:{line}" if line else source
        raise InputError(f"camera(s) {', '.join(missing)} have observations but no entry in the intrinsics "
                         f"(cameras there: {', '.join(sorted_ids(intrinsics))})", where=where)


def solve(obs: Observations, intrinsics: dict[str, PinholeCamera], wand_length_m: float,
          options: SolveOptions | None = None, *, source: str = "observations", initial: Calibration | None = None,
          initial_source: str = "--initial") -> SolveResult:
    """The network's poses from the observations. `initial`: a previous calibration (any world frame and unit;
    cameras matched by id) whose poses, where they agree with the observations, replace the pairwise
    initialisation; `initial_source` names it in errors and notes. Free-running cameras (SolveOptions
    .clock_offsets, docs/calibrate.md): their clock offsets estimated (or taken as given) and their tracks resampled
    at common instants."""
    opts = options or SolveOptions()
    why = _free_running(obs, opts)
    if why is None:
        return _solve_shared(obs, intrinsics, wand_length_m, opts, source=source, initial=initial,
                             initial_source=initial_source)
    from camnet.calib.free_running import solve_free_running

    return solve_free_running(obs, intrinsics, wand_length_m, opts, why, source=source, initial=initial,
                              initial_source=initial_source)


def _free_running(obs: Observations, opts: SolveOptions) -> str | None:
    """Why the rows are solved as free-running cameras, or None for one shared clock."""
    if opts.clock_offsets not in ("auto", "estimate", "shared"):
        raise InputError(f"must be 'auto', 'estimate' or 'shared', found {opts.clock_offsets!r}",
                         where="clock_offsets")
    if opts.clock_offsets_s is not None:
        return "clock offsets given"
    if opts.clock_offsets == "estimate":
        return "clock offsets asked to be estimated"
    if opts.clock_offsets == "shared" or len(obs) == 0:
        return None
    coincide = _coinciding_rows(obs, opts.sync_tolerance_s)
    if coincide is None or coincide >= 0.5:
        return None
    return (f"the timestamps do not group into shared frames: of the rows of two cameras taken within a frame "
            f"period of each other, a median {100 * coincide:.0f} % per pair agree within --sync-tolerance-s="
            f"{opts.sync_tolerance_s:g}")


def _coinciding_rows(obs: Observations, tolerance_s: float, min_rows: int = 20) -> float | None:
    """Over the pairs of cameras, the median share of one camera's rows that have a row of the other within
    `tolerance_s`, among those with a row of the other within its frame period (the pairs with `min_rows` of
    these; of the two directions the larger, so a 30 Hz camera on a 60 Hz one's clock counts as shared). One
    clock gives ≈ 1; free-running clocks ≈ 2 · tolerance / period. None: no pair has the rows to tell."""
    stamps = {}
    for cid in obs.camera_ids:
        t = np.sort(obs.timestamp[obs.camera_id == cid])
        d = np.diff(t)
        d = d[d > tolerance_s]
        if len(d):
            stamps[cid] = (t, float(np.percentile(d, 10)))
    cids = list(stamps)

    def share(a, b):
        ta, (tb, period_b) = stamps[a][0], stamps[b]
        i = np.clip(np.searchsorted(tb, ta), 1, len(tb) - 1)
        gap = np.minimum(np.abs(ta - tb[i - 1]), np.abs(tb[i] - ta))
        near = gap < period_b
        return (float(np.mean(gap[near] <= tolerance_s)) if near.sum() >= min_rows else None)

    shares = []
    for k, a in enumerate(cids):
        for b in cids[k + 1:]:
            v = [x for x in (share(a, b), share(b, a)) if x is not None]
            if v:
                shares.append(max(v))
    return float(np.median(shares)) if shares else None


def _solve_shared(obs: Observations, intrinsics: dict[str, PinholeCamera], wand_length_m: float,
                  opts: SolveOptions, *, source: str, initial: Calibration | None, initial_source: str
                  ) -> SolveResult:
    """The solve of rows on one shared clock (`solve`)."""
    t_start = time.perf_counter()
    _validate(obs, intrinsics, wand_length_m, source)
    ids, cams, frame, cam_of_row, uv, xy = _sightings(obs, intrinsics, opts, source)
    start_cams = list(cams)  # the tree's focal search (estimated focal lengths) updates `cams` and `xy`
    C, F = uv.shape[:2]
    both = np.isfinite(uv).all(axis=(2, 3))  # (C, F)
    shared = both.astype(np.int32) @ both.T.astype(np.int32)
    np.fill_diagonal(shared, 0)

    uncalibrated: dict[str, str] = {}
    estimate = _estimated_intrinsics(ids, opts)
    if estimate:
        shared = _check_determined(ids, estimate, uv, xy, both, shared, opts, uncalibrated)
    notes: list[str] = []
    seed = {} if initial is None else _previous_poses(ids, cams, uv, xy, initial, wand_length_m, opts, notes,
                                                       initial_source)
    with _Progress(opts.progress) as prog:
        T_world_cam, ref, root, pair_failures = _initial_network(ids, cams, uv, xy, both, shared, wand_length_m,
                                                                 opts, prog, uncalibrated, seed, estimate)
        _resect_remaining(ids, cams, uv, xy, T_world_cam, uncalibrated, notes)
        if len(T_world_cam) < 2:
            reasons = "; ".join(f"{cid}: {r}" for cid, r in uncalibrated.items())
            raise CalibrationError(f"no two cameras could be linked ({reasons})")
        ref = _frame_camera(ids, ref, T_world_cam, uncalibrated, notes, opts)
        result, inlier, frames_used, cam_list, frame_list = _bundle(
            ids, cams, uv, xy, T_world_cam, root, ref, wand_length_m, opts, prog, estimate=estimate)
    cams = list(cams)
    for li, c in enumerate(cam_list):
        cams[c] = result.cameras[li]
    intrinsics_report = _intrinsics_report(ids, estimate, start_cams, cams, cam_list, result, both, opts)
    # --- outputs ---------------------------------------------------------------------------------
    per_camera: dict[str, CameraReport] = {cid: CameraReport() for cid in ids}
    for c in range(C):
        per_camera[ids[c]].frames_seen = int(np.isfinite(uv[c, :, :, 0]).any(axis=1).sum())
    sig = result.sigma_px
    o_all = inlier["obs"]
    e = inlier["residuals"]
    keep = inlier["mask"]
    for li, c in enumerate(cam_list):
        sel = o_all.cam == li
        rep = per_camera[ids[c]]
        rep.observations_used = int(np.sum(sel & keep))
        rep.outliers_rejected = int(np.sum(sel & ~keep))
        if rep.observations_used:
            rep.reprojection_rms_px = rms_px(e[sel & keep])
    cameras_out: dict[str, CameraPose] = {}
    for li, c in enumerate(cam_list):
        T_cam_world = result.state.T_cam_world[li]
        T_world_cam = se3.inverse(T_cam_world)
        cov_left = se3.inverse_cov(T_cam_world, result.cam_cov[li])
        cov = se3.cov_left_to_center_rot(T_world_cam, cov_left)
        rep = per_camera[ids[c]]
        extra = {"observations_used": rep.observations_used, "outliers_rejected": rep.outliers_rejected,
                 "reprojection_rms_px": round(rep.reprojection_rms_px, 4),
                 "sigma_position_m": float(np.sqrt(max(np.trace(cov[:3, :3]), 0.0))),
                 "sigma_rotation_deg": float(np.degrees(np.sqrt(max(np.trace(cov[3:, 3:]), 0.0))))}
        if ids[c] in intrinsics_report:
            rep.intrinsics = intrinsics_report[ids[c]]
            extra["intrinsics_estimated"] = rep.intrinsics
        cameras_out[ids[c]] = CameraPose(T_world_cam[:3, :3], T_world_cam[:3, 3], cov, extra)
    for c in range(C):
        if ids[c] not in cameras_out and ids[c] not in uncalibrated:
            uncalibrated[ids[c]] = ("all its observations were rejected or its frames could not be "
                                    "triangulated")
    wand_score = _wand_score(cams, cam_list, result.state, o_all, keep, frame_list, wand_length_m)
    rms_all = rms_px(e[keep])
    for cid, reason in pair_failures.items():
        notes.append(f"pair {cid}: {reason}")
    summary = {
        "wand_score_pct": round(wand_score, 4),
        "sigma_px": round(sig, 4),
        "residual_rms_px": round(rms_all, 4),
        "frames_used": int(frames_used),
        "outliers_rejected": int(np.sum(~keep)),
        "observations_used": int(np.sum(keep)),
        "bundle_iterations": int(result.iterations),
        "solve_time_s": round(time.perf_counter() - t_start, 2),
    }
    calib = Calibration(ids[ref], float(wand_length_m), cameras_out, uncalibrated or None, summary)
    led_status = np.where(np.isfinite(np.stack([obs.uv1[:, 0], obs.uv2[:, 0]], axis=1)), 3, 0)
    row_of = -np.ones((C, F), dtype=np.int64)
    row_of[cam_of_row, frame] = np.arange(len(obs))
    rows = row_of[np.asarray(cam_list)[o_all.cam], frame_list[o_all.frame]]
    led_status[rows, o_all.led] = np.where(keep, 1, np.where(inlier["gated"], 3, 2))
    frame_time = np.empty(F)
    frame_time[frame] = obs.timestamp
    used = np.unique(o_all.frame[keep])
    half = 0.5 * wand_length_m * result.state.u[used]
    return SolveResult(calib, per_camera, wand_score, sig, rms_all, frames_used, int(np.sum(~keep)),
                       time.perf_counter() - t_start, ba=result, notes=notes,
                       camera_index={cid: i for i, cid in enumerate(ids)}, led_status=led_status,
                       intrinsics={ids[c]: cams[c] for c in cam_list}, wand_times_s=frame_time[frame_list[used]],
                       wand_led_world_m=np.stack([result.state.m[used] + half, result.state.m[used] - half], axis=1))


@dataclass
class WandFit:
    """A calibration checked against observations: each frame's wand fitted with every pose held where the
    calibration puts it (the solve's own adjustment and outlier gate), and the residual of every LED sighting."""

    camera_ids: list[str]  # the calibrated cameras that have observations; `camera` indexes this list
    camera: np.ndarray  # (n,) per LED sighting
    residual_px: np.ndarray  # (n, 2) reprojected minus observed, distorted pixels
    inlier: np.ndarray  # (n,) bool: kept by the outlier gate, in a frame with two inlier views of each LED
    led_world_m: np.ndarray  # (frames, 2, 3) the fitted LED 1 and LED 2 positions, world frame
    sigma_px: float  # the pixel noise the fit estimated
    missing: list[str] = field(default_factory=list)  # calibrated cameras without observations
    frame: np.ndarray | None = None  # (n,) per LED sighting: its frame, the first index of `led_world_m`
    led: np.ndarray | None = None  # (n,) per LED sighting: 0 = LED 1, 1 = LED 2

    def per_camera(self) -> dict[str, dict]:
        """camera id -> inliers, outliers, `rms_px` (per coordinate, as `reprojection_rms_px` in the file) and
        `median_px` (median length of the inliers' residual vectors)."""
        out = {}
        for i, cid in enumerate(self.camera_ids):
            sel = self.camera == i
            e = self.residual_px[sel & self.inlier]
            out[cid] = {"inliers": len(e), "outliers": int(np.sum(sel & ~self.inlier)),
                        "rms_px": rms_px(e) if len(e) else math.nan,
                        "median_px": float(np.median(np.linalg.norm(e, axis=1))) if len(e) else math.nan}
        return out


def fit_wand(obs: Observations, intrinsics: dict[str, PinholeCamera], calibration: Calibration,
             options: SolveOptions | None = None, *, source: str = "observations") -> WandFit:
    """Fit each frame's wand to the observations with the calibration's poses held, gate outliers as the solve
    does, and return every sighting's residual and the wand's LED positions in the world frame. On the
    observations a calibration was solved from, the per-camera RMS agrees with its `reprojection_rms_px`."""
    opts = options or SolveOptions()
    _validate(obs, intrinsics, calibration.wand_length_m, source)
    ids, cams, _, _, uv, xy = _sightings(obs, intrinsics, opts, source)
    T_world_cam = {ids.index(cid): pose.T_world_camera for cid, pose in calibration.cameras.items() if cid in ids}
    if len(T_world_cam) < 2:
        raise InputError(f"at most one camera of the calibration ({', '.join(sorted_ids(calibration.cameras))}) "
                         f"has observations (cameras there: {', '.join(ids)}); the wand needs two views",
                         where=source)
    first = min(T_world_cam)
    with _Progress(False) as prog:
        result, inlier, _, cam_list, _ = _bundle(ids, cams, uv, xy, T_world_cam, first, first,
                                                 calibration.wand_length_m, opts, prog, poses_fixed=True)
    o = inlier["obs"]
    half = 0.5 * calibration.wand_length_m * result.state.u
    led_world_m = np.stack([result.state.m + half, result.state.m - half], axis=1)
    return WandFit([ids[c] for c in cam_list], o.cam, inlier["residuals"], inlier["mask"], led_world_m,
                   float(result.sigma_px), sorted_ids(c for c in calibration.cameras if c not in ids), o.frame, o.led)


def _sightings(obs: Observations, intrinsics: dict[str, PinholeCamera], opts: SolveOptions, source: str):
    """The observations as a (camera, frame, LED, uv) grid: distorted pixels `uv` and undistorted normalised
    coordinates `xy`, NaN where not seen; with the sorted camera ids, their models, each row's frame and camera."""
    ids = obs.camera_ids
    C = len(ids)
    cindex = {cid: i for i, cid in enumerate(ids)}
    cams = [intrinsics[cid] for cid in ids]
    frame = group_frames(obs.timestamp, opts.sync_tolerance_s)
    F = int(frame.max()) + 1
    cam_of_row = np.array([cindex[c] for c in obs.camera_id])
    # one row per camera per frame
    key = cam_of_row.astype(np.int64) * F + frame
    uniq, counts = np.unique(key, return_counts=True)
    if np.any(counts > 1):
        dup_key = uniq[np.flatnonzero(counts > 1)[0]]
        rows = np.flatnonzero(key == dup_key)[:2]
        lines = [int(obs.line[r]) for r in rows] if obs.line is not None else list(rows)
        t0, t1 = obs.timestamp[rows[0]], obs.timestamp[rows[1]]
        raise InputError(f"camera {obs.camera_id[rows[0]]} has two rows in one frame (lines {lines[0]} and "
                         f"{lines[1]}): timestamps {t0:.6f} and {t1:.6f} are within "
                         f"--sync-tolerance-s={opts.sync_tolerance_s}", where=source)
    uv = np.full((C, F, 2, 2), np.nan)
    uv[cam_of_row, frame, 0] = obs.uv1
    uv[cam_of_row, frame, 1] = obs.uv2
    xy = np.full_like(uv, np.nan)
    for c in range(C):
        seen = np.isfinite(uv[c, :, :, 0])
        xy[c][seen] = cams[c].undistort_pixels(uv[c][seen])
    return ids, cams, frame, cam_of_row, uv, xy


def _spread(frames: np.ndarray, k: int) -> np.ndarray:
    if len(frames) <= k:
        return frames
    return frames[np.linspace(0, len(frames) - 1, k).round().astype(int)]


def _initial_network(ids, cams, uv, xy, both, shared, wand_length_m, opts, prog, uncalibrated, seed=None,
                     estimate=None):
    """Prim's maximum spanning tree by shared frames from the best-linked camera, estimating each edge when
    used; with `seed` (camera index -> T_world_cam from a previous calibration) the tree starts from all the
    seeded cameras of the reference's group. A camera whose focal length is in `estimate` joins at the focal
    length that fits its pair best (`_focal_search`; `cams` and `xy` updated in place). Returns the poses in its
    frame, the reference, the root (the camera the adjustment holds fixed) and the pairs that failed."""
    C = len(ids)
    seed = seed or {}
    adj = shared >= opts.min_shared_frames
    # groups of linkable cameras; seeded cameras are linked to each other through their previous poses
    linked = adj.copy()
    seeded = np.array(sorted(seed), dtype=int)
    if len(seeded) > 1:
        linked[np.ix_(seeded, seeded)] = True
        linked[seeded, seeded] = False
    comp = -np.ones(C, dtype=int)
    for s in range(C):
        if comp[s] >= 0:
            continue
        stack = [s]
        comp[s] = s
        while stack:
            a = stack.pop()
            for b in np.flatnonzero(linked[a]):
                if comp[b] < 0:
                    comp[b] = s
                    stack.append(b)
    if opts.reference is not None:
        if opts.reference not in ids:
            raise InputError(f"reference camera {opts.reference!r} has no observations "
                             f"(cameras: {', '.join(ids)})", where="--reference")
        ref = ids.index(opts.reference)
    else:
        sizes = {g: int(np.sum(comp == g)) for g in set(comp.tolist())}
        best = max(sizes.values())
        # lowest ID among the largest groups (ids are sorted, so the first member)
        ref = min(c for c in range(C) if sizes[comp[c]] == best)
    # the tree grows from the camera best linked in the reference's group, and the adjustment holds it fixed: a
    # reference that shares few frames (cube50-waypoints seed 1: camera 0 in 84 sightings) would enter from one
    # weak pair, and a wrong pose held fixed leaves the whole network consistent but in a wrong frame
    group = np.flatnonzero(comp == comp[ref])
    link_strength = (shared[group][:, group] * adj[group][:, group]).sum(axis=1)
    start = [int(c) for c in group if int(c) in seed]
    if len(start) >= 2:
        root = max(start, key=lambda c: link_strength[int(np.flatnonzero(group == c)[0])])
        # in the root's frame, as the pairwise tree is: the adjustment holds the root and leaves the world there
        T_root_world = se3.inverse(np.asarray(seed[root], dtype=float))
        T_world_cam = {c: T_root_world @ np.asarray(seed[c], dtype=float) for c in start}
    else:
        root = int(group[np.argmax(link_strength)])
        T_world_cam = {root: np.eye(4)}
    rng = np.random.default_rng(opts.seed)
    failures: dict[str, str] = {}
    heap: list[tuple[int, int, int]] = []

    def push(a):
        for b in np.flatnonzero(adj[a]):
            if b not in T_world_cam:
                heapq.heappush(heap, (-int(shared[a, b]), a, int(b)))

    for a in sorted(T_world_cam):
        push(a)
    prog.stage("pairwise poses (spanning tree)", len(group) - len(T_world_cam))
    tried: set[tuple[int, int]] = set()
    searched: set[int] = set(T_world_cam) - {root} if len(T_world_cam) > 1 else set()  # seeded: kept as given
    while heap:
        _, a, b = heapq.heappop(heap)
        if b in T_world_cam or (a, b) in tried:
            continue
        tried.add((a, b))
        frames = _spread(np.flatnonzero(both[a] & both[b]), opts.max_pair_frames)
        search = [c for c in (a, b) if "focal" in (estimate or {}).get(c, ()) and c not in searched]
        if search and opts.focal_search:
            _focal_search(a, b, search, cams, uv, xy, frames, wand_length_m, opts, rng)
            searched.update(search)
        try:
            est = estimate_pair(cams[a], cams[b], uv[a, frames], uv[b, frames], wand_length_m,
                                sigma_px=opts.sigma_px, rng=rng)
        except PairFailure as e:
            failures[f"{ids[a]}-{ids[b]}"] = e.reason
            log.info("pair %s-%s failed: %s", ids[a], ids[b], e.reason)
            continue
        T_world_cam[b] = T_world_cam[a] @ est.T_cam_i_cam_k
        prog.advance()
        push(b)
    for c in range(C):
        if c in T_world_cam or ids[c] in uncalibrated:  # placed, or left out before the tree
            continue
        best_share = int(shared[c].max()) if C > 1 else 0
        if comp[c] != comp[ref]:
            if best_share < opts.min_shared_frames:
                uncalibrated[ids[c]] = (f"shares at most {best_share} frames with both LEDs with any other "
                                        f"camera (need {opts.min_shared_frames})")
            else:
                uncalibrated[ids[c]] = (f"its group of linked cameras does not include the reference camera "
                                        f"{ids[ref]}")
        else:
            reasons = [r for k, r in failures.items() if ids[c] in k.split("-")]
            uncalibrated[ids[c]] = "every pairwise pose with a linked camera failed" + (
                f" ({reasons[0]})" if reasons else "")
    return T_world_cam, ref, root, failures


FOCAL_SEARCH_FRAMES = 30  # frames of a pair the focal search fits (the pair is then estimated on all of its frames)
FOCAL_SEARCH_STEPS = np.geomspace(0.7, 1 / 0.7, 7)  # × the current focal length, ~13 % apart, ±43 %


def _focal_search(a: int, b: int, search: list[int], cams: list, uv, xy, frames, wand_length_m: float,
                  opts: SolveOptions, rng) -> None:
    """The focal lengths of `search` (of the pair a, b) that fit the pair best: the pair's two-view adjustment
    (wand length exact) at each step of FOCAL_SEARCH_STEPS, the lowest reprojection RMS kept, refined by a
    parabola through its neighbours in log f. Both unknown (the tree's first pair): two views fix their focal
    lengths only weakly along a common scale, so the common scale is searched first, then their ratio. Starting
    the network from focal lengths ±20 % off leaves poses 5-30° out, from which the adjustment can lose cameras;
    from the searched ones it does not (docs/calibrate.md). Updates cams and xy of the searched cameras."""
    sub = _spread(frames, FOCAL_SEARCH_FRAMES)

    def scaled(c, k):
        cam = cams[c]
        return replace(cam, fx=cam.fx * k, fy=cam.fy * k)

    def rms(ka: float, kb: float) -> float:
        ca, cb = scaled(a, ka), scaled(b, kb)
        try:
            return estimate_pair(ca, cb, uv[a, sub], uv[b, sub], wand_length_m, sigma_px=opts.sigma_px,
                                 rng=rng).rms_px
        except PairFailure:
            return math.inf

    def line(direction) -> float:
        ks = FOCAL_SEARCH_STEPS
        r = np.array([rms(*direction(k)) for k in ks])
        if not np.isfinite(r).any():
            return 1.0
        i = int(np.argmin(r))
        if 0 < i < len(ks) - 1 and np.isfinite(r[i - 1 : i + 2]).all():
            x = np.log(ks[i - 1 : i + 2])
            y = r[i - 1 : i + 2]
            den = y[0] - 2 * y[1] + y[2]
            if den > 0:
                return float(np.exp(x[1] + 0.5 * (x[1] - x[0]) * (y[0] - y[2]) / den))
        return float(ks[i])

    if len(search) == 2:
        k = line(lambda k: (k, k))
        cams[a], cams[b] = scaled(a, k), scaled(b, k)
        k = line(lambda k: (k, 1.0 / k))
        cams[a], cams[b] = scaled(a, k), scaled(b, 1.0 / k)
    elif search == [a]:
        cams[a] = scaled(a, line(lambda k: (k, 1.0)))
    else:
        cams[b] = scaled(b, line(lambda k: (1.0, k)))
    for c in search:
        seen = np.isfinite(uv[c, :, :, 0])
        xy[c][seen] = cams[c].undistort_pixels(uv[c][seen])


INITIAL_MAX_FRAMES = 300  # frames checked against a previous calibration (spread over time)
INITIAL_MIN_SIGHTINGS = 8  # LED sightings a previous pose is checked on; fewer: not used as a starting point
INITIAL_MIN_CAMERAS = 3  # each checked against two others: two cameras alone agree with almost any data
INITIAL_MAX_WAND_SPREAD = 0.1  # std/mean of the wand length the previous poses triangulate


def _previous_poses(ids, cams, uv, xy, previous: Calibration, wand_length_m: float, opts: SolveOptions,
                    notes: list[str], source: str) -> dict[int, np.ndarray]:
    """The previous calibration's poses (camera index -> T_world_cam, scaled to the wand length) that agree with
    the observations: each camera's LED sightings against the LEDs triangulated by the other previous poses
    (leave one out, so a moved camera cannot vouch for itself), median residual within `initial_gate_deg`. The
    worst camera beyond the gate is dropped and the rest checked again; fewer than INITIAL_MIN_CAMERAS left, or
    a wand whose triangulated length varies by more than INITIAL_MAX_WAND_SPREAD: no starting point."""
    if not (isinstance(opts.initial_gate_deg, (int, float)) and opts.initial_gate_deg > 0):
        raise InputError(f"must be > 0 degrees, found {opts.initial_gate_deg!r}", where="--initial-gate-deg")
    gate_rad = math.radians(opts.initial_gate_deg)
    covered = [c for c, cid in enumerate(ids) if cid in previous.cameras]
    if not covered:
        raise InputError(f"none of its cameras ({', '.join(sorted_ids(previous.cameras))}) has observations "
                         f"(cameras observed: {', '.join(ids)}); cameras are matched by id (anipose: name)",
                         where=source)
    absent = [cid for cid in sorted_ids(previous.cameras) if cid not in ids]
    if absent:
        notes.append(f"initial: camera(s) {', '.join(absent)} of {source} have no observations")
    if len(covered) < INITIAL_MIN_CAMERAS:
        notes.append(f"initial: only camera(s) {', '.join(ids[c] for c in covered)} of {source} have observations, "
                     f"a starting point needs {INITIAL_MIN_CAMERAS}: normal initialisation")
        return {}
    # a similarity that centres the previous cameras and gives them unit RMS spread: the DLT below loses digits
    # when the translations dwarf the rotations (a file in millimetres), and residuals do not change under it
    centres = np.stack([np.asarray(previous.cameras[ids[c]].t_world_camera, dtype=float) for c in covered])
    centroid = centres.mean(axis=0)
    spread = float(np.sqrt(np.mean(np.sum((centres - centroid) ** 2, axis=1)))) or 1.0
    T_world_cam = {}
    for c in covered:
        T = np.asarray(previous.cameras[ids[c]].T_world_camera, dtype=float).copy()
        T[:3, 3] = (T[:3, 3] - centroid) / spread
        T_world_cam[c] = T
    frames = _spread(np.flatnonzero((np.isfinite(uv[covered, :, :, 0]).sum(axis=0) >= 2).any(axis=1)),
                     INITIAL_MAX_FRAMES)
    kept = list(covered)
    dropped: dict[int, float] = {}
    median_px: dict[int, float] = {}
    while len(kept) >= INITIAL_MIN_CAMERAS:
        median_px = {c: _leave_one_out_median_px(c, kept, T_world_cam, cams, uv, xy, frames) for c in kept}
        over = {c: m for c, m in median_px.items() if not math.atan(m / cams[c].fx) <= gate_rad}  # NaN: too few
        if not over:
            break
        worst = max(over, key=lambda c: math.inf if math.isnan(over[c]) else over[c] / cams[c].fx)
        dropped[worst] = over[worst]
        kept.remove(worst)

    def why(c: int) -> str:
        m = dropped[c]
        if math.isnan(m):
            return f"{ids[c]} (fewer than {INITIAL_MIN_SIGHTINGS} sightings to check)"
        if math.isinf(m):
            return f"{ids[c]} (most LEDs it saw lie behind it)"
        return f"{ids[c]} (median {m:.1f} px, {math.degrees(math.atan(m / cams[c].fx)):.1f}°)"

    if len(kept) < INITIAL_MIN_CAMERAS:
        notes.append(f"initial: the poses of {source} disagree with the observations (median reprojection beyond "
                     f"{opts.initial_gate_deg:g}°: {', '.join(why(c) for c in sorted(dropped))}): normal "
                     "initialisation")
        return {}
    X = _triangulate_batch(np.stack([se3.inverse(T_world_cam[c]) for c in kept]), xy[kept][:, frames])
    length = np.linalg.norm(X[:, 0] - X[:, 1], axis=1)
    length = length[np.isfinite(length)]
    if len(length) == 0 or not np.median(length) > 0:
        notes.append(f"initial: no frame has both LEDs triangulated by the poses of {source} (the scale cannot be "
                     "set): normal initialisation")
        return {}
    wand_spread = float(np.std(length) / np.mean(length))
    if wand_spread > INITIAL_MAX_WAND_SPREAD:
        notes.append(f"initial: the poses of {source} triangulate the wand with a length spread of "
                     f"{100 * wand_spread:.0f} % (std/mean, limit {100 * INITIAL_MAX_WAND_SPREAD:.0f} %): normal "
                     "initialisation")
        return {}
    scale = wand_length_m / float(np.median(length))  # another unit (anipose: the board's) or a drifted scale
    for c in kept:
        T_world_cam[c][:3, 3] *= scale
    worst_px = max(median_px[c] for c in kept)
    worst_deg = max(math.degrees(math.atan(median_px[c] / cams[c].fx)) for c in kept)
    notes.append(f"initial: {len(kept)} camera(s) start from {source} (median reprojection ≤ {worst_px:.1f} px, "
                 f"{worst_deg:.2f}°; lengths scaled ×{scale / spread:.6g} to the wand)")
    if dropped:
        notes.append(f"initial: the pose in {source} of camera(s) {', '.join(why(c) for c in sorted(dropped))} "
                     f"disagrees with the observations (gate {opts.initial_gate_deg:g}°): initialised from the "
                     "pairs")
    return {c: T_world_cam[c] for c in kept}


def _leave_one_out_median_px(c: int, kept: list[int], T_world_cam: dict, cams, uv, xy, frames) -> float:
    """Median distance (px) between camera c's LED sightings and the LEDs the other kept cameras triangulate,
    projected by c's pose; NaN with too few sightings."""
    others = [k for k in kept if k != c]
    X = _triangulate_batch(np.stack([se3.inverse(T_world_cam[k]) for k in others]), xy[others][:, frames])
    T_c_world = se3.inverse(T_world_cam[c])
    p_cam = X @ T_c_world[:3, :3].T + T_c_world[:3, 3]  # (F, 2, 3)
    seen = np.isfinite(uv[c, frames, :, 0]) & np.isfinite(p_cam[..., 0])
    if int(seen.sum()) < INITIAL_MIN_SIGHTINGS:
        return math.nan
    p = p_cam[seen]
    err = np.full(len(p), np.inf)  # an LED behind the camera (or projecting to no finite pixel): as far off as it gets
    front = p[:, 2] > 1e-9
    with np.errstate(over="ignore", invalid="ignore"):  # the distortion polynomial far outside the image
        err[front] = np.linalg.norm(cams[c].project(p[front]) - uv[c, frames][seen][front], axis=1)
    err[~np.isfinite(err)] = np.inf
    return float(np.median(err))


def _triangulate_batch(T_cams_world: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Every LED of every frame at once by N-view DLT: xy (n_views, F, 2, 2) normalised coordinates, NaN where not
    seen. Returns (F, 2, 3), NaN where fewer than two views see the LED (an unseen view contributes zero rows)."""
    P = T_cams_world[:, :3, :]  # (n, 3, 4)
    seen = np.isfinite(xy[..., 0])  # (n, F, 2)
    x = np.where(seen, xy[..., 0], 0.0)[..., None]
    y = np.where(seen, xy[..., 1], 0.0)[..., None]
    rows_x = x * P[:, None, None, 2] - P[:, None, None, 0]  # (n, F, 2, 4)
    rows_y = y * P[:, None, None, 2] - P[:, None, None, 1]
    A = np.concatenate([rows_x, rows_y], axis=0) * np.concatenate([seen, seen], axis=0)[..., None]
    norm = np.linalg.norm(A, axis=-1, keepdims=True)
    A = np.divide(A, norm, out=np.zeros_like(A), where=norm > 0)  # row-normalised for conditioning
    _, _, Vt = np.linalg.svd(np.moveaxis(A, 0, 2), full_matrices=False)  # of (F, 2, 2n, 4)
    Xh = Vt[..., -1, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        X = Xh[..., :3] / Xh[..., 3:4]
    X[seen.sum(axis=0) < 2] = np.nan
    return X


def _resect_remaining(ids, cams, uv, xy, T_world_cam, uncalibrated, notes, min_points: int = 6) -> None:
    """Cameras left out of the tree (too few two-LED frames shared with any one camera) may still see LEDs
    that the linked cameras triangulate: place them by PnP (RANSAC) on those points."""
    todo = [ids.index(cid) for cid in list(uncalibrated) if np.isfinite(uv[ids.index(cid), :, :, 0]).any()]
    if not todo:
        return
    cam_list = sorted(T_world_cam)
    T_cam_world = np.stack([se3.inverse(T_world_cam[c]) for c in cam_list])
    F = uv.shape[1]
    X = _triangulate_frames(cam_list, T_cam_world, xy, np.arange(F))  # (F, 2, 3)
    for c in todo:
        seen = np.isfinite(xy[c, :, :, 0]) & np.isfinite(X[..., 0])
        f_idx, led = np.nonzero(seen)
        if len(f_idx) < min_points:
            uncalibrated[ids[c]] += (f"; only {len(f_idx)} of its LED sightings are triangulated by the "
                                     f"linked cameras (resection needs {min_points})")
            continue
        obj = X[f_idx, led].astype(np.float64)
        img = xy[c, f_idx, led].astype(np.float64)
        found = resection.resect(obj, img, 2.0 / cams[c].fx, min_points, iterations=500)
        if found is None:
            uncalibrated[ids[c]] += f"; resection from {len(f_idx)} triangulated LED sightings failed"
            continue
        T, inl = found
        n_inl = int(inl.sum())
        T_world_cam[c] = se3.inverse(T)
        notes.append(f"camera {ids[c]} placed by resection from {n_inl} of {len(f_idx)} triangulated LED "
                     f"sightings ({uncalibrated.pop(ids[c])})")


def _frame_camera(ids, ref: int, T_world_cam: dict, uncalibrated: dict, notes: list[str], opts) -> int:
    """The camera whose frame the result is in: the reference, or (it is not placed and none was asked for)
    the lowest placed ID."""
    if ref in T_world_cam:
        return ref
    why = uncalibrated.get(ids[ref], "not placed")
    if opts.reference is not None:
        raise CalibrationError(f"reference camera {ids[ref]} could not be calibrated ({why}); choose another "
                               f"with --reference")
    new = min(T_world_cam)
    notes.append(f"camera {ids[ref]} could not be calibrated ({why}): the result is in camera {ids[new]}'s frame")
    return new


def _triangulate_frames(cam_list, T_cam_world, xy, frame_list):
    """(F, 2, 3) LED positions by N-view DLT; NaN where an LED is seen by fewer than two cameras."""
    Fn = len(frame_list)
    X = np.full((Fn, 2, 3), np.nan)
    sub = xy[cam_list][:, frame_list]  # (Cl, Fn, 2, 2)
    seen = np.isfinite(sub[..., 0])  # (Cl, Fn, 2)
    for f in range(Fn):
        for led in range(2):
            cs = np.flatnonzero(seen[:, f, led])
            if len(cs) < 2:
                continue
            X[f, led] = triangulate_dlt(T_cam_world[cs], sub[cs, f, led])
    return X


_NAMES = {"focal": "focal length", "principal_point": "principal point", "k1": "radial distortion k1"}


def _estimated_intrinsics(ids, opts: SolveOptions) -> dict[int, tuple[str, ...]]:
    """Camera index -> the intrinsics it is to estimate (`opts.estimate`, cameras with observations). The data
    determine them (`_undetermined`) when each such camera sees both LEDs together with another camera in at least
    `min_intrinsics_frames` frames per parameter, and is linked (≥ `min_shared_frames` two-LED frames) to two other
    cameras or to one whose focal length is known (two views of a wand leave both focal lengths trading against
    depth when their axes meet, as aimed cameras' do)."""
    out: dict[int, tuple[str, ...]] = {}
    for cid, params in (opts.estimate or {}).items():
        bad = [p for p in params if p not in INTRINSIC_SLOTS]
        if bad:
            raise InputError(f"camera {cid}: cannot estimate {', '.join(map(repr, bad))} (known: "
                             f"{', '.join(INTRINSIC_SLOTS)})", where="estimate")
        if cid in ids and params:
            out[ids.index(cid)] = tuple(p for p in INTRINSIC_SLOTS if p in params)
    if not out:
        return out
    return out


def _undetermined(ids, estimate: dict[int, tuple[str, ...]], both: np.ndarray, shared: np.ndarray,
                  opts: SolveOptions) -> dict[int, str]:
    """Camera index -> why the wand does not determine the intrinsics it is to estimate (the rule in
    `_estimated_intrinsics`); empty when all are determined."""
    C = len(ids)
    out: dict[int, str] = {}
    for c, params in estimate.items():
        others = np.ones(C, dtype=bool)
        others[c] = False
        n = int(np.sum(both[c] & both[others].any(axis=0)))
        short = [(p, int(opts.min_intrinsics_frames.get(p, MIN_INTRINSICS_FRAMES[p]))) for p in params]
        short = [(p, need) for p, need in short if n < need]
        if short:
            p, need = max(short, key=lambda x: x[1])
            out[c] = (f"its {_NAMES[p]} is to be estimated from the wand, which needs the camera in at least {need} "
                      f"frames with both LEDs seen by it and another camera; it has {n}. Give its {_NAMES[p]}, or "
                      "record the wand longer in its view")
            continue
        partners = [int(k) for k in np.flatnonzero(shared[c] >= opts.min_shared_frames)]
        known = [k for k in partners if "focal" not in estimate.get(k, ())]
        if len(partners) >= 2 or known:
            continue
        if not partners:
            out[c] = (f"its intrinsics are to be estimated, but it shares at most "
                      f"{int(shared[c].max()) if C > 1 else 0} two-LED frames with any camera (needs "
                      f"{opts.min_shared_frames} with two cameras, or with one whose focal length is known)")
            continue
        k = partners[0]
        out[c] = (f"its intrinsics are to be estimated, but it is linked only to camera {ids[k]}, whose focal "
                  f"length is estimated too; two views of the wand do not fix both focal lengths. Give one of "
                  f"their focal lengths, or a third camera sharing at least {opts.min_shared_frames} two-LED frames "
                  f"with camera {ids[c]}")
    return out


def _check_determined(ids, estimate, uv, xy, both, shared, opts: SolveOptions, uncalibrated: dict[str, str]):
    """Refuse (InputError) the cameras whose intrinsics the data do not determine, or with
    `leave_out_undetermined` take them out of the solve as uncalibrated, until the rest are determined."""
    while True:
        bad = _undetermined(ids, estimate, both, shared, opts)
        if not bad:
            return shared
        if not opts.leave_out_undetermined:
            raise InputError("; ".join(f"camera {ids[c]}: {why}" for c, why in sorted(bad.items())),
                             where="intrinsics")
        for c, why in bad.items():
            uncalibrated[ids[c]] = f"left out: {why}"
            estimate.pop(c)
            uv[c] = np.nan
            xy[c] = np.nan
            both[c] = False
        shared = both.astype(np.int32) @ both.T.astype(np.int32)
        np.fill_diagonal(shared, 0)


def _intrinsics_report(ids, estimate, start_cams, cams, cam_list, result: BAResult, both: np.ndarray,
                       opts: SolveOptions) -> dict[str, dict]:
    """Per camera with estimated intrinsics: the start, the estimate and its σ (the covariance's marginal), and
    the frames and cameras it comes from. Raises CalibrationError for a focal length the data leave undetermined
    (σ beyond `max_focal_sigma_rel` of it)."""
    out: dict[str, dict] = {}
    weak = []
    C = len(ids)
    for li, c in enumerate(cam_list):
        if c not in estimate:
            continue
        cam, cam0 = cams[c], start_cams[c]
        sd = np.sqrt(np.maximum(np.diag(result.intr_cov[li]), 0.0))
        others = np.ones(C, dtype=bool)
        others[c] = False
        partners = sorted({int(k) for k in cam_list if k != c} & set(np.flatnonzero(
            (both[c][None, :] & both).sum(axis=1) >= opts.min_shared_frames).tolist()))
        rep = {"estimated": list(estimate[c]),
               "start": {"fx": cam0.fx, "fy": cam0.fy, "cx": cam0.cx, "cy": cam0.cy, "k1": cam0.dist[0]},
               "frames": int(np.sum(both[c] & both[others].any(axis=0))), "cameras_linked": len(partners)}
        if "focal" in estimate[c]:
            rep.update(fx_px=cam.fx, fy_px=cam.fy, sigma_fx_px=float(sd[0]))
            if not sd[0] <= opts.max_focal_sigma_rel * cam.fx:
                weak.append(f"{ids[c]} (f {cam.fx:.1f} ± {sd[0]:.1f} px, {100 * sd[0] / cam.fx:.2f} %)")
        if "principal_point" in estimate[c]:
            rep.update(cx_px=cam.cx, cy_px=cam.cy, sigma_cx_px=float(sd[1]), sigma_cy_px=float(sd[2]))
        if "k1" in estimate[c]:
            rep.update(k1=cam.dist[0], sigma_k1=float(sd[3]))
        out[ids[c]] = rep
    if weak:
        raise CalibrationError(f"the wand does not determine the focal length of camera(s) {', '.join(weak)}: "
                               f"σ beyond {100 * opts.max_focal_sigma_rel:g} % of it. Give their focal lengths, or "
                               "wave the wand over more of their view and at more depths")
    return out


def _bundle(ids, cams, uv, xy, T_world_cam, gauge, ref, wand_length_m, opts, prog, poses_fixed: bool = False,
            estimate: dict[int, tuple[str, ...]] | None = None):
    """The adjustment with camera `gauge` held fixed, rounds of outlier rejection, then the solution moved into
    camera `ref`'s frame and its covariance computed there (the optimum does not depend on the fixed camera; the
    covariance is of each pose relative to the reference). With `poses_fixed` every pose is held and only the
    wand of each frame is fitted (`fit_wand`). `estimate`: camera index -> intrinsics the adjustment estimates
    (each round starts from the last round's values); `result.cameras` are the cameras at the solution."""
    cam_list = sorted(T_world_cam)  # camera indices taking part
    li_of = {c: i for i, c in enumerate(cam_list)}
    free_intr = {li_of[c]: v for c, v in (estimate or {}).items() if c in li_of}
    T_cam_world = np.stack([se3.inverse(T_world_cam[c]) for c in cam_list])
    sub_uv = uv[cam_list]  # (Cl, F, 2, 2)
    seen = np.isfinite(sub_uv[..., 0])
    views = seen.sum(axis=0)  # (F, 2)
    frame_list = np.flatnonzero((views >= 2).all(axis=1))
    if len(frame_list) == 0:
        raise CalibrationError("no frame has both LEDs seen by two or more linked cameras")
    X = _triangulate_frames(cam_list, T_cam_world, xy, frame_list)
    m = 0.5 * (X[:, 0] + X[:, 1])
    d = X[:, 0] - X[:, 1]
    u = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    # all LED sightings of the participating cameras in those frames
    cl, fl, led = np.nonzero(seen[:, frame_list])
    obs_all = WandObservations(cl, fl, led, sub_uv[:, frame_list][cl, fl, led])
    cams_l = [cams[c] for c in cam_list]
    fixed = set(range(len(cam_list))) if poses_fixed else {li_of[gauge]}
    keep = np.ones(len(obs_all), dtype=bool)
    state = BAState(T_cam_world, m, u)
    result = None
    prog.stage("bundle adjustment (rounds of outlier rejection)", opts.outlier_rounds)
    for _round in range(opts.outlier_rounds):
        # frames where both LEDs keep ≥ 2 inlier views
        inl_views = np.zeros((len(frame_list), 2), dtype=int)
        np.add.at(inl_views, (obs_all.frame[keep], obs_all.led[keep]), 1)
        good_frames = (inl_views >= 2).all(axis=1)
        use = keep & good_frames[obs_all.frame]
        fmap = -np.ones(len(frame_list), dtype=int)
        fmap[good_frames] = np.arange(int(good_frames.sum()))
        o = WandObservations(obs_all.cam[use], fmap[obs_all.frame[use]], obs_all.led[use], obs_all.uv[use])
        adj = WandBundleAdjuster(cams_l, o, int(good_frames.sum()), wand_length_m, fixed, free_intr)
        st = BAState(state.T_cam_world, state.m[good_frames], state.u[good_frames])
        result = adj.solve(st, sigma_px=opts.sigma_px, compute_covariance=False)
        cams_l = adj.cameras_of(result.state)
        state.T_cam_world = result.state.T_cam_world
        state.m[good_frames] = result.state.m
        state.u[good_frames] = result.state.u
        sig = result.sigma_px
        # judge every sighting: leverage-standardised for the fitted ones, plain for the rest
        r2 = np.empty(len(obs_all))
        r2[use] = adj.standardized_r2(result.state, sig)
        rest = ~use
        if rest.any():
            full = WandBundleAdjuster(cams_l, obs_all.subset(rest), len(frame_list), wand_length_m, fixed)
            e_rest = full.residuals(state)[np.argsort(full.order)]
            r2[rest] = np.sum(e_rest**2, axis=1) / sig**2
        r2[~good_frames[obs_all.frame]] = np.inf  # frames that lost their support stay out
        new_keep = r2 < OUTLIER_CHI2_2DOF
        prog.advance()
        changed = int(np.sum(new_keep != keep))
        keep = new_keep
        # stop when the inlier set is stable; a handful of borderline points flipping (≤ 0.02 %) does not
        # move the solution measurably and would otherwise cost another full adjustment
        if changed <= max(2, int(2e-4 * len(keep))):
            break
    if not poses_fixed and fixed != {li_of[ref]}:
        state = _in_frame_of(state, li_of[ref])
        fixed = {li_of[ref]}
        adj = WandBundleAdjuster(cams_l, o, int(good_frames.sum()), wand_length_m, fixed, free_intr)
        result = adj.solve(BAState(state.T_cam_world, state.m[good_frames], state.u[good_frames]),
                           sigma_px=opts.sigma_px, compute_covariance=False)  # at the optimum: to evaluate it
        cams_l = adj.cameras_of(result.state)
        state.T_cam_world = result.state.T_cam_world
        state.m[good_frames] = result.state.m
        state.u[good_frames] = result.state.u
    # final covariance (and residuals for every sighting) on the last inlier set
    adj.covariance(result, sigma_px=opts.sigma_px)
    full = WandBundleAdjuster(cams_l, obs_all, len(frame_list), wand_length_m, fixed)
    e_all = full.residuals(state)[np.argsort(full.order)]
    keep_final = keep & good_frames[obs_all.frame]
    inlier = {"obs": obs_all, "residuals": e_all, "mask": keep_final, "gated": keep}
    # the covariance's camera order is cam_list; expose the solved state on the result
    result.state = BAState(state.T_cam_world, state.m, state.u)
    result.cameras = cams_l
    return result, inlier, int(good_frames.sum()), cam_list, frame_list


def _in_frame_of(state: BAState, li: int) -> BAState:
    """The same solution with camera li's frame as the world."""
    T_li_world = state.T_cam_world[li].copy()
    T_world_li = se3.inverse(T_li_world)
    R = T_li_world[:3, :3]
    return BAState(state.T_cam_world @ T_world_li, state.m @ R.T + T_li_world[:3, 3], state.u @ R.T)


def _wand_score(cams, cam_list, state, obs_all, keep, frame_list, wand_length_m) -> float:
    """std/mean (%) of the wand length triangulated freely (no length constraint) from the inliers."""
    Fn = len(frame_list)
    xy = np.full((len(cam_list), Fn, 2, 2), np.nan)
    o = obs_all.subset(keep)
    for li in range(len(cam_list)):
        sel = o.cam == li
        if sel.any():
            xy[li, o.frame[sel], o.led[sel]] = cams[cam_list[li]].undistort_pixels(o.uv[sel])
    X = _triangulate_frames(list(range(len(cam_list))), state.T_cam_world, xy, np.arange(Fn))
    L = np.linalg.norm(X[:, 0] - X[:, 1], axis=1)
    L = L[np.isfinite(L)]
    if len(L) < 2:
        return math.nan
    return float(100.0 * np.std(L) / np.mean(L))


# --------------------------------------------------------------------------------------------
def format_report(res: SolveResult) -> str:
    cal = res.calibration
    lines = [f"reference camera {cal.reference_camera}; {len(cal.cameras)} calibrated, "
             f"{len(cal.uncalibrated or {})} uncalibrated; wand length {cal.wand_length_m} m",
             f"{'camera':>8} {'used':>7} {'outliers':>8} {'rms px':>7} {'σ pos mm':>9} {'σ rot deg':>9}"]
    for cid in sorted_ids(res.per_camera):
        if cid in cal.cameras:
            r = res.per_camera[cid]
            ex = cal.cameras[cid].extra or {}
            lines.append(f"{cid:>8} {r.observations_used:7d} {r.outliers_rejected:8d} "
                         f"{r.reprojection_rms_px:7.3f} {1000 * ex.get('sigma_position_m', 0):9.2f} "
                         f"{ex.get('sigma_rotation_deg', 0):9.4f}")
    for cid, reason in (cal.uncalibrated or {}).items():
        lines.append(f"{cid:>8} uncalibrated: {reason}")
    lines.append(f"wand score {res.wand_score_pct:.3f} % (std/mean of the freely triangulated wand length); "
                 f"σ̂ {res.sigma_px:.3f} px; residual RMS {res.residual_rms_px:.3f} px; "
                 f"{res.frames_used} frames; {res.outliers_rejected} outliers rejected; {res.time_s:.1f} s")
    est = {cid: r.intrinsics for cid, r in res.per_camera.items() if r.intrinsics}
    if est:
        lines.append("estimated intrinsics (± 1σ, marginal over poses and wands; from frames with both LEDs seen "
                     "by the camera and another, and the cameras linked to it):")
    for cid in sorted_ids(est):
        r = est[cid]
        parts = []
        if "fx_px" in r:
            parts.append(f"f {r['fx_px']:.2f} ± {r['sigma_fx_px']:.2f} px (start {r['start']['fx']:.1f})")
        if "cx_px" in r:
            parts.append(f"cx, cy {r['cx_px']:.1f} ± {r['sigma_cx_px']:.1f}, {r['cy_px']:.1f} ± "
                         f"{r['sigma_cy_px']:.1f} px")
        if "k1" in r:
            parts.append(f"k1 {r['k1']:.4f} ± {r['sigma_k1']:.4f} (start {r['start']['k1']:.4f})")
        lines.append(f"{cid:>8} {'; '.join(parts)}; {r['frames']} frames, {r['cameras_linked']} cameras linked")
    if res.clocks:
        given = not any(v["estimated"] for v in res.clocks.values())
        lines.append("clock offsets (stamp − the reference camera's clock" + (", given" if given else
                     "; ± 1σ, marginal over the camera's pose, the wand held") + "):")
        for cid in sorted_ids(res.clocks):
            v = res.clocks[cid]
            sd = "" if v["sigma_offset_s"] is None else f" ± {1e3 * v['sigma_offset_s']:.3f}"
            n = "" if v["sightings"] is None else f", {v['sightings']} sightings"
            lines.append(f"{cid:>8} {1e3 * v['offset_s']:10.3f}{sd} ms at {v['rate_hz']:.2f} Hz{n}")
    lines += [f"note: {n}" for n in res.notes]
    return "\n".join(lines)


def run_solve(observations: str | Path, intrinsics: str | Path | None, wand_length_m: float, output: str | Path,
              options: SolveOptions | None = None, initial: str | Path | None = None, *,
              estimate_focal: bool = False, estimate_with_focal: tuple[str, ...] = ()) -> str:
    """`camnet calibrate solve`. `initial`: a previous calibration of any format camnet reads (its poses start the
    solve; its intrinsics serve the cameras `intrinsics` does not list, or all of them without `intrinsics`).
    The cameras whose intrinsics entry has "estimate" (or "fov_deg"), and all with `estimate_focal`, get those
    intrinsics estimated, `estimate_with_focal` ("principal_point", "k1") too for each whose focal length is;
    then the intrinsics at the solution are written beside the output (`<stem>.intrinsics.json`)."""
    if not (math.isfinite(wand_length_m) and wand_length_m > 0):
        raise InputError(f"the wand length must be > 0 metres, got {wand_length_m}", where="--wand-length")
    obs = read_observations(observations)
    given, marks = ({}, {}) if intrinsics is None else read_intrinsics_marked(intrinsics)
    previous = None
    if initial is not None:
        from camnet.calib.interop import read_any_calibration

        previous = read_any_calibration(initial)
    intr = {**(previous.intrinsics if previous else {}), **given}
    if not intr:
        raise InputError("give the cameras' intrinsics (an intrinsics JSON)"
                         + (f"; {initial} carries none" if initial is not None else ""), where="--intrinsics")
    estimate = {}
    for cid in intr:
        wanted = set(marks.get(cid, ())) | ({"focal"} if estimate_focal else set())
        if "focal" in wanted:
            wanted |= set(estimate_with_focal)
        if wanted:
            estimate[cid] = tuple(p for p in INTRINSIC_SLOTS if p in wanted)
    opts = replace(options or SolveOptions(), estimate={**(options.estimate if options else {}), **estimate})
    res = solve(obs, intr, wand_length_m, opts, source=str(observations),
                initial=None if previous is None else previous.calibration, initial_source=str(initial))
    taken = [cid for cid in obs.camera_ids if cid not in given]
    if previous is not None and taken:
        res.notes.append(f"initial: intrinsics of camera(s) {', '.join(taken)} from {initial}")
    write_calibration(output, res.calibration)
    wrote = f"\nwrote {output}"
    if opts.estimate:
        out = Path(output)
        intr_path = out.with_name(out.stem + ".intrinsics.json")
        write_intrinsics(intr_path, {**intr, **res.intrinsics})
        wrote += f" and {intr_path} (the intrinsics at the solution)"
    return format_report(res) + wrote
