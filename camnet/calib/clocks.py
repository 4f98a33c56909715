"""Free-running cameras: each camera's clock offset from the wand tracks, and its track resampled at common times.

A camera stamps its frames on its own clock, `stamp = t + offset_c` (t the reference camera's clock), at its own
rate and phase, so its rows do not group with the other cameras' into frames. The central solve then
(docs/calibrate.md, "Free-running cameras"):

1. **Coarse offsets, pair by pair** (`pair_offset`): for a candidate relative offset δ = offset_b − offset_a, camera
   b's track is interpolated at camera a's stamps + δ; the LEDs of both give point correspondences, an essential
   matrix is fitted to them linearly (8-point on normalised coordinates, projected to singular values (1, 1, 0),
   refitted on its best 70 %) and the median Sampson distance scores δ. Only the true δ makes the correspondences
   one rigid two-view geometry; a grid over ±`max_offset_s` then a finer one around the best, and a parabola.
   Pairs are taken along a maximum spanning tree of the overlap the cameras' wand visibility allows at its best
   lag (`overlap_potential`), so no pose is needed before the offsets are known.
2. **Resampling** (`resample`): every camera's track interpolated linearly, LED by LED, between its two frames
   that bracket each instant of a common grid (the lowest camera rate, on the reference's clock), only where
   those frames are at most `max_gap_periods` frame periods apart; the synchronous solve runs on the result.
3. **Refinement** (`refine_offsets`): with the solve's poses and wand positions held, each camera's offset by
   Gauss–Newton on its reprojection errors; the Jacobian of a sighting is the image velocity of the camera's
   interpolated track. Resample and solve again until the offsets move less than `tol_s`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from camnet.calib.formats import Observations
from camnet.geometry.camera import PinholeCamera


@dataclass
class Track:
    """One camera's rows in stamp order: stamps (s, its own clock), LED pixels (distorted) and normalised
    undistorted coordinates, NaN where an LED was not seen."""

    stamp_s: np.ndarray  # (n,)
    uv: np.ndarray  # (n, 2, 2) [LED, (u, v)]
    xy: np.ndarray  # (n, 2, 2)
    period_s: float  # the shortest common interval between its frames (its frame period)
    focal_px: float = 1.0  # fx: a normalised distance times it is in pixels

    @property
    def rate_hz(self) -> float:
        return 1.0 / self.period_s


def camera_tracks(obs: Observations, intrinsics: dict[str, PinholeCamera], ids: list[str]) -> dict[str, Track]:
    out = {}
    for cid in ids:
        sel = np.flatnonzero(obs.camera_id == cid)
        sel = sel[np.argsort(obs.timestamp[sel], kind="stable")]
        t = obs.timestamp[sel].astype(float)
        uv = np.stack([obs.uv1[sel], obs.uv2[sel]], axis=1).astype(float)
        xy = np.full_like(uv, np.nan)
        seen = np.isfinite(uv[..., 0])
        xy[seen] = intrinsics[cid].undistort_pixels(uv[seen])
        gaps = np.diff(t)
        gaps = gaps[gaps > 0]
        # rows are written only when the wand is seen, so most intervals are one frame period; the smallest
        # common one is the period (a median would be two periods for a camera that misses every other frame)
        period = float(np.percentile(gaps, 10)) if len(gaps) else math.inf
        out[cid] = Track(t, uv, xy, period, float(intrinsics[cid].fx))
    return out


def interpolate(track: Track, values: np.ndarray, query_s: np.ndarray, max_gap_periods: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """`values` (n, 2, 2) of `track` linearly interpolated at stamps `query_s` (q,) and their rate of change per
    second: NaN where the query is not between two of its frames at most `max_gap_periods` periods apart that
    both have the LED (a query on a frame's stamp takes that frame)."""
    t = track.stamp_s
    q = np.asarray(query_s, dtype=float)
    n = len(t)
    out = np.full((len(q), 2, 2), np.nan)
    vel = np.full((len(q), 2, 2), np.nan)
    if n == 0:
        return out, vel
    i1 = np.searchsorted(t, q, side="right")
    i0 = i1 - 1
    ok0 = i0 >= 0
    i0c = np.clip(i0, 0, n - 1)
    exact = ok0 & (t[i0c] == q)
    ok = ok0 & (i1 < n)
    i1c = np.clip(i1, 0, n - 1)
    dt = t[i1c] - t[i0c]
    ok &= dt <= max_gap_periods * track.period_s
    a = np.where(ok, (q - t[i0c]) / np.where(dt > 0, dt, 1.0), 0.0)[:, None, None]
    v0, v1 = values[i0c], values[i1c]
    mix = (1.0 - a) * v0 + a * v1
    slope = (v1 - v0) / np.where(dt > 0, dt, 1.0)[:, None, None]
    out[ok] = mix[ok]
    vel[ok] = slope[ok]
    # a query on a frame's stamp is that frame, whether or not its neighbour is close or has the LED
    out[exact] = v0[exact]
    # its velocity from the segment after it, else the one before
    return out, vel


def overlap_potential(tracks: dict[str, Track], ids: list[str], max_offset_s: float, bin_s: float = 0.1
                      ) -> np.ndarray:
    """(C, C): for each pair, the most bins of `bin_s` in which both cameras see both LEDs at any lag within
    ±`max_offset_s`: the frames they could share, before their offsets are known."""
    starts = [tr.stamp_s[0] for tr in tracks.values() if len(tr.stamp_s)]
    ends = [tr.stamp_s[-1] for tr in tracks.values() if len(tr.stamp_s)]
    t0, t1 = min(starts) - max_offset_s, max(ends) + max_offset_s
    nb = int(math.ceil((t1 - t0) / bin_s)) + 1
    B = np.zeros((len(ids), nb))
    for i, cid in enumerate(ids):
        tr = tracks[cid]
        both = np.isfinite(tr.uv[..., 0]).all(axis=1)
        B[i, ((tr.stamp_s[both] - t0) / bin_s).astype(int)] = 1.0
    lags = int(math.ceil(max_offset_s / bin_s))
    best = np.zeros((len(ids), len(ids)))
    for lag in range(-lags, lags + 1):
        shifted = np.roll(B, lag, axis=1)
        best = np.maximum(best, B @ shifted.T)
    np.fill_diagonal(best, 0.0)
    return np.maximum(best, best.T)


@dataclass
class PairOffset:
    offset_s: float  # offset_b − offset_a
    score_px: float  # median Sampson distance at the offset, in pixels (normalised × √(f_a f_b))
    contrast: float  # that score over the median score of the grid (low: a clear minimum)
    points: int  # correspondences at the offset


def _essential_score(xa: np.ndarray, xb: np.ndarray) -> float:
    """Median Sampson distance of x_bᵀ E x_a = 0 for the essential matrix fitted to (xa, xb) (n, 2): linearly
    (8-point), then twice with each row weighted by its Sampson denominator (the algebraic fit's bias under
    noise), on the best 70 % of the points, each time projected to singular values (1, 1, 0)."""
    ha = np.concatenate([xa, np.ones((len(xa), 1))], axis=1)
    hb = np.concatenate([xb, np.ones((len(xb), 1))], axis=1)
    A = (hb[:, :, None] * ha[:, None, :]).reshape(len(xa), 9)

    def fit(w):
        _, _, Vt = np.linalg.svd(A * w[:, None], full_matrices=False)
        U, _, Wt = np.linalg.svd(Vt[-1].reshape(3, 3))
        return U @ np.diag([1.0, 1.0, 0.0]) @ Wt

    def sampson(E):
        Ea = ha @ E.T
        Eb = hb @ E
        den = Ea[:, 0] ** 2 + Ea[:, 1] ** 2 + Eb[:, 0] ** 2 + Eb[:, 1] ** 2
        return np.abs(np.sum(hb * Ea, axis=1)) / np.sqrt(np.maximum(den, 1e-300)), den

    E = fit(np.ones(len(xa)))
    for _ in range(2):
        d, den = sampson(E)
        w = np.where(d <= np.percentile(d, 70), 1.0 / np.sqrt(np.maximum(den, 1e-300)), 0.0)
        if np.count_nonzero(w) < 8:
            break
        E = fit(w)
    return float(np.median(sampson(E)[0]))


def pair_offset(a: Track, b: Track, max_offset_s: float, *, max_frames: int = 300, max_gap_periods: float = 2.5,
                min_points: int = 100) -> PairOffset | None:
    """The relative offset offset_b − offset_a that makes the two tracks one two-view geometry (module doc,
    step 1); None when fewer than `min_points` correspondences exist at every candidate. A candidate with fewer than
    half of the most correspondences any candidate has is not scored: an essential matrix fitted to few points fits
    them at any offset."""
    both = np.flatnonzero(np.isfinite(a.uv[..., 0]).all(axis=1))
    # a's frames that b may share at some offset: a row of b within ±max_offset_s (then spread over time)
    tb = b.stamp_s[np.isfinite(b.uv[..., 0]).any(axis=1)]
    if len(tb) == 0:
        return None
    lo = np.searchsorted(tb, a.stamp_s[both] - max_offset_s)
    hi = np.searchsorted(tb, a.stamp_s[both] + max_offset_s, side="right")
    both = both[hi > lo]
    if len(both) < min_points // 2:
        return None
    if len(both) > max_frames:
        both = both[np.linspace(0, len(both) - 1, max_frames).round().astype(int)]
    ta, xa = a.stamp_s[both], a.xy[both]

    def score(delta: float) -> tuple[float, int]:
        xb, _ = interpolate(b, b.xy, ta + delta, max_gap_periods)
        ok = np.isfinite(xb[..., 0])  # (k, 2) per LED
        n = int(ok.sum())
        if n < min_points:
            return math.inf, n
        return _essential_score(xa[ok], xb[ok]), n

    # the coarse step: a quarter of the slower camera's period (10 ms at 25 Hz), so the basin (the score grows
    # with the mis-timing) is sampled within 5 ms of its bottom; then steps of a tenth and a hundredth of it
    step = 0.25 * max(a.period_s, b.period_s)
    grid = np.arange(-max_offset_s, max_offset_s + 0.5 * step, step)
    scored = [score(d) for d in grid]
    s = np.array([v for v, _ in scored])
    counts = np.array([n for _, n in scored])
    s[counts < 0.5 * counts.max()] = np.inf
    if not np.isfinite(s).any():
        return None
    finite_median = float(np.median(s[np.isfinite(s)]))
    centre = float(grid[int(np.argmin(s))])
    for fine in (step / 10, step / 100):
        g = centre + fine * np.arange(-10, 11)
        sf = np.array([v if n >= 0.5 * counts.max() else np.inf for v, n in (score(d) for d in g)])
        i = int(np.argmin(sf))
        centre = float(g[i])
        if 0 < i < len(g) - 1 and np.isfinite(sf[i - 1:i + 2]).all():
            den = sf[i - 1] - 2 * sf[i] + sf[i + 1]
            if den > 0:
                centre += 0.5 * fine * (sf[i - 1] - sf[i + 1]) / den
    best, n = score(centre)
    return PairOffset(centre, best * math.sqrt(a.focal_px * b.focal_px),
                      best / finite_median if finite_median > 0 else math.inf, n)


def resample(tracks: dict[str, Track], offsets_s: dict[str, float], rate_hz: float, max_gap_periods: float = 2.5
             ) -> Observations:
    """Every camera's track at the instants k / rate_hz of the reference clock (stamp − offset), interpolated
    (module doc, step 2); a row where at least one LED has a value. Timestamps are the instants."""
    lo = min(tr.stamp_s[0] - offsets_s[c] for c, tr in tracks.items() if c in offsets_s and len(tr.stamp_s))
    hi = max(tr.stamp_s[-1] - offsets_s[c] for c, tr in tracks.items() if c in offsets_s and len(tr.stamp_s))
    k = np.arange(math.floor(lo * rate_hz), math.ceil(hi * rate_hz) + 1)
    grid = k / rate_hz
    cams, ts, a, b = [], [], [], []
    for cid, tr in tracks.items():
        if cid not in offsets_s:
            continue
        uv, _ = interpolate(tr, tr.uv, grid + offsets_s[cid], max_gap_periods)
        keep = np.isfinite(uv[:, :, 0]).any(axis=1)
        cams.append(np.full(int(keep.sum()), cid, dtype=object))
        ts.append(grid[keep])
        a.append(uv[keep, 0])
        b.append(uv[keep, 1])
    return Observations(np.concatenate(cams), np.concatenate(ts), np.concatenate(a),
                        np.concatenate(b)).sorted_by_time()


def led_normal_matrices(T_cam_world: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """(C, F, 2, 4, 4): each camera's term AᵀA of the N-view DLT (row-normalised) of each LED of each frame, zero
    where it does not see it; their sum over the cameras is the DLT's matrix (`leave_one_out_leds`). T_cam_world
    (C, 4, 4); xy (C, F, 2, 2) normalised coordinates, NaN where not seen."""
    P = T_cam_world[:, :3, :]  # (C, 3, 4)
    seen = np.isfinite(xy[..., 0])  # (C, F, 2)
    x = np.nan_to_num(xy)
    rows = np.stack([x[..., 0:1] * P[:, None, None, 2] - P[:, None, None, 0],
                     x[..., 1:2] * P[:, None, None, 2] - P[:, None, None, 1]], axis=3)  # (C, F, 2, 2, 4)
    rows /= np.maximum(np.linalg.norm(rows, axis=4, keepdims=True), 1e-300)
    rows *= seen[..., None, None]
    return np.einsum("cflri,cflrj->cflij", rows, rows)


def leave_one_out_leds(AtA: np.ndarray, seen: np.ndarray, leave_out: int) -> tuple[np.ndarray, np.ndarray]:
    """(F, 2, 3) each LED of each frame triangulated from every camera but `leave_out` (`led_normal_matrices`' AtA,
    `seen` (C, F, 2)), NaN where fewer than two others see it, and (F, 2) how many others do."""
    others = AtA.sum(axis=0) - AtA[leave_out]
    views = seen.sum(axis=0) - seen[leave_out]
    _, vecs = np.linalg.eigh(others)
    h = vecs[..., :, 0]  # (F, 2, 4), the smallest eigenvalue's vector
    X = h[..., :3] / np.where(np.abs(h[..., 3:4]) > 1e-12, h[..., 3:4], np.nan)
    X[views < 2] = np.nan
    return X, views


@dataclass
class OffsetFit:
    offset_s: float
    sigma_s: float  # from the fit's residual σ, marginal over the camera's pose, the wand held
    sightings: int  # inlier sightings it was fitted on


def refine_offset(track: Track, cam: PinholeCamera, T_cam_world: np.ndarray, times_s: np.ndarray,
                  led_world_m: np.ndarray, views: np.ndarray, offset_s: float, sigma_px: float, *,
                  gate_chi2: float = 13.82, rounds: int = 3) -> OffsetFit:
    """A camera's offset against the wand held: its pose and offset fitted together (SciPy's bounded least
    squares) to the reprojection errors of its own frames, the wand's LEDs `led_world_m` (f, 2, 3) at the instants
    `times_s` (reference clock, a grid) interpolated linearly to each frame's time (stamp − offset). The camera's
    own sightings are not interpolated: an interpolated sighting's noise varies with where it falls between two
    frames ((1 − α)² + α² of the pixel variance), and a least-squares offset would drift to where it is lowest
    (2 ms on cube50). The wand's interpolation has that too, at the noise of a triangulation from `views` (f, 2)
    other cameras, so each residual is weighted by 1 / √(1 + ((1 − β)² + β²) / views). The pose is fitted with
    the offset because the solve's pose has absorbed part of the offset's error (held, it would pull the offset
    back). The offset first re-acquired: the lowest median error over ±max(2 periods, 0.1 s); then bounded within a
    third of a frame period of it (the wand is piecewise linear in time). Sightings beyond the χ²(2) gate
    `gate_chi2` of the residuals' σ (`sigma_px` at first) are left out, in `rounds` rounds. σ of the offset: the
    fit's residual σ times √((JᵀJ)⁻¹), marginal over the camera's pose."""
    from scipy.optimize import least_squares

    from camnet.geometry import se3

    T0 = np.asarray(T_cam_world, dtype=float)
    grid_step = float(np.median(np.diff(times_s))) if len(times_s) > 1 else math.inf
    uv = track.uv  # (n, 2, 2)
    seen = np.isfinite(uv[..., 0])

    def wand_at(o):
        """The wand at each of the camera's frames for offset o: (n, 2, 3) and the weights (n, 2)."""
        q = track.stamp_s - o
        i1 = np.clip(np.searchsorted(times_s, q, side="right"), 1, len(times_s) - 1)
        i0 = i1 - 1
        dt = times_s[i1] - times_s[i0]
        b = ((q - times_s[i0]) / np.where(dt > 0, dt, 1.0))[:, None]
        ok = (q >= times_s[0]) & (q <= times_s[-1]) & (dt <= 1.5 * grid_step)
        X = (1.0 - b[..., None]) * led_world_m[i0] + b[..., None] * led_world_m[i1]
        k = np.minimum(views[i0], views[i1])
        w = 1.0 / np.sqrt(1.0 + ((1.0 - b) ** 2 + b**2) / np.maximum(k, 1))
        X[~ok] = np.nan
        return X, w

    def residuals(xi, o):
        X, w = wand_at(o)
        T = se3.exp(xi) @ T0
        pc = X.reshape(-1, 3) @ T[:3, :3].T + T[:3, 3]
        front = pc[:, 2] > 1e-6
        pred = np.full((len(pc), 2), np.nan)
        pred[front] = cam.project(pc[front])
        return (uv - pred.reshape(-1, 2, 2)) * w[..., None]  # (n, 2, 2), NaN where not defined

    o0 = float(offset_s)
    window = max(2.0 * track.period_s, 0.1)
    scan = o0 + np.arange(-window, window + 1e-12, track.period_s / 20)
    med = np.full(len(scan), np.inf)
    for k, o in enumerate(scan):
        d = np.linalg.norm(residuals(np.zeros(6), o), axis=2)
        d = d[np.isfinite(d)]
        if len(d) >= 10:
            med[k] = np.median(d)
    if np.isfinite(med).any():
        o0 = float(scan[int(np.argmin(med))])
    bound = track.period_s / 3
    sigma = float(sigma_px)
    p = np.r_[np.zeros(6), o0]
    use = None
    res = None
    for _ in range(rounds):
        e = residuals(p[:6], p[6])
        ok = seen & np.isfinite(e).all(axis=2)
        ok &= np.where(ok, np.sum(np.nan_to_num(e) ** 2, axis=2), np.inf) < gate_chi2 * sigma**2
        for edge in (-bound, -0.5 * bound, 0.5 * bound, bound):  # defined over the range the offset may take
            ok &= np.isfinite(residuals(p[:6], o0 + edge)).all(axis=2)
        use = ok
        if use.sum() < 4:
            return OffsetFit(float(p[6]), math.inf, int(use.sum()))

        def fun(q, use=use):
            return np.nan_to_num(residuals(q[:6], q[6])[use]).ravel()

        lo = np.r_[np.full(6, -np.inf), o0 - bound]
        hi = np.r_[np.full(6, np.inf), o0 + bound]
        res = least_squares(fun, np.clip(p, lo + 1e-12, hi - 1e-12), bounds=(lo, hi), x_scale=np.full(7, 1e-3),
                            diff_step=np.r_[np.full(6, 1e-7), 1e-4 / max(abs(o0), 1.0)])
        p = res.x
        n = int(use.sum())
        sigma = max(math.sqrt(2 * float(res.cost) / max(2 * n - 7, 1)), 1e-9)
    J = res.jac
    try:
        sd = sigma * math.sqrt(max(np.linalg.inv(J.T @ J)[6, 6], 0.0))
    except np.linalg.LinAlgError:
        sd = math.inf
    return OffsetFit(float(p[6]), sd, int(use.sum()))
