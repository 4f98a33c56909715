"""The central wand solve for free-running cameras: clock offsets, resampled tracks, the shared-clock solve on them,
and the offsets refined against its poses and wand (`camnet/calib/clocks.py` has the steps; docs/calibrate.md,
"Free-running cameras", the choices and figures)."""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import replace

import numpy as np

from camnet.calib import clocks
from camnet.calib.formats import Calibration, Observations, sorted_ids
from camnet.calib.solve import SolveOptions, SolveResult, _solve_shared, _validate
from camnet.errors import InputError
from camnet.geometry import se3
from camnet.geometry.camera import PinholeCamera

PAIR_MAX_CONTRAST = 0.5  # a pair's offset is taken when its score is below this fraction of the grid's median
# and below this median Sampson distance (px): a pair at its true offset scores ≈ 0.6 σ (0.3 px on cube50, σ 0.5 px);
# short overlaps (a second or two of wand) fit a wrong offset at 3 px and more
PAIR_MAX_SCORE_PX = 2.0


def solve_free_running(obs: Observations, intrinsics: dict[str, PinholeCamera], wand_length_m: float,
                       opts: SolveOptions, why: str, *, source: str, initial: Calibration | None,
                       initial_source: str) -> SolveResult:
    t_start = time.perf_counter()
    _validate(obs, intrinsics, wand_length_m, source)
    if not (isinstance(opts.max_clock_offset_s, (int, float)) and opts.max_clock_offset_s > 0):
        raise InputError(f"must be > 0 s, found {opts.max_clock_offset_s!r}", where="--max-clock-offset-s")
    ids = obs.camera_ids
    tracks = clocks.camera_tracks(obs, intrinsics, ids)
    notes = [f"clocks: {why}"]
    uncalibrated: dict[str, str] = {}
    estimated = opts.clock_offsets_s is None
    if estimated:
        offsets, failed = _coarse_offsets(tracks, ids, opts)
        _undetermined(failed, opts, uncalibrated)
    else:
        missing = [c for c in ids if c not in opts.clock_offsets_s]
        if missing:
            raise InputError(f"no clock offset given for camera(s) {', '.join(missing)}", where="clock offsets")
        offsets = {c: float(opts.clock_offsets_s[c]) for c in ids}
    rate = opts.resample_rate_hz or min(tracks[c].rate_hz for c in offsets)
    if not (math.isfinite(rate) and rate > 0):
        raise InputError(f"the common instants' rate must be > 0 Hz, found {rate}", where="--resample-rate-hz")
    shared_opts = replace(opts, clock_offsets="shared", clock_offsets_s=None)
    res: SolveResult | None = None
    fits: dict[str, clocks.OffsetFit] = {}
    rounds = 0
    start = initial
    while True:
        rounds += 1
        robs = clocks.resample({c: tracks[c] for c in offsets}, offsets, rate, opts.max_gap_periods)
        res = _solve_shared(robs, intrinsics, wand_length_m, shared_opts, source=source, initial=start,
                            initial_source=initial_source if start is initial else "the previous solve")
        if not estimated:
            break
        fits = _refine(res, robs, tracks, offsets, opts)
        bad = {c: (f"its clock offset is not determined: {f.sightings} sightings fit it with σ "
                   f"{1e3 * f.sigma_s:.2f} ms (need ≥ {opts.min_clock_sightings} and σ ≤ "
                   f"{1e3 * opts.max_clock_sigma_s:g} ms); record the wand longer in its view")
               for c, f in fits.items() if f.sightings < opts.min_clock_sightings
               or not f.sigma_s <= opts.max_clock_sigma_s}
        if bad:
            _undetermined(bad, opts, uncalibrated)
            for c in bad:
                offsets.pop(c)
                fits.pop(c)
            start = None
            continue
        # a common shift of every offset fits the data as well (the gauge): each camera was refitted against the
        # others as they were, so the updates' common part (weighted by 1/σ²) is dropped, and the common instants
        # stay on the cameras' mean clock while refining; re-expressed relative to the reference, every camera
        # would jump with the reference's own scatter round after round
        update = {c: fits[c].offset_s - offsets[c] for c in fits}
        w = {c: 1.0 / max(fits[c].sigma_s, 1e-7) ** 2 for c in fits}
        common = sum(w[c] * update[c] for c in fits) / sum(w.values())
        moved = max(abs(update[c] - common) for c in fits)
        offsets = {c: o + update.get(c, common) - common for c, o in offsets.items()}
        if moved < opts.clock_tol_s or rounds >= opts.clock_rounds:
            notes.append(f"clocks: offsets refined in {rounds} solve(s) (last change {1e3 * moved:.3f} ms)")
            break
        start = res.calibration
    res.notes = notes + res.notes
    for c, reason in uncalibrated.items():
        res.calibration.uncalibrated = {**(res.calibration.uncalibrated or {}), c: reason}
    ref = res.calibration.reference_camera
    out = {}
    for c in sorted_ids(res.calibration.cameras):
        f = fits.get(c)
        # relative to the reference: its own offset's σ adds
        sd = None if not f else 0.0 if c == ref else math.hypot(f.sigma_s, fits[ref].sigma_s) if ref in fits \
            else f.sigma_s
        out[c] = {"offset_s": offsets[c] - offsets.get(ref, 0.0), "sigma_offset_s": sd,
                  "rate_hz": tracks[c].rate_hz, "sightings": f.sightings if f else None, "estimated": estimated}
        res.calibration.cameras[c].extra["clock"] = out[c]
    res.clocks = out
    res.calibration.summary = {**(res.calibration.summary or {}), "clock_offsets": "estimated" if estimated
                               else "given", "resample_rate_hz": rate, "clock_rounds": rounds,
                               "solve_time_s": round(time.perf_counter() - t_start, 2)}
    res.time_s = time.perf_counter() - t_start
    res.led_status = None  # its rows are the resampled ones, not the input's
    return res


def _undetermined(bad: dict[str, str], opts: SolveOptions, uncalibrated: dict[str, str]) -> None:
    if not bad:
        return
    if not opts.leave_out_undetermined:
        raise InputError("; ".join(f"camera {c}: {why}" for c, why in sorted(bad.items())), where="clock offsets")
    for c, why in bad.items():
        uncalibrated[c] = f"left out: {why}"


def _coarse_offsets(tracks: dict[str, clocks.Track], ids: list[str], opts: SolveOptions
                    ) -> tuple[dict[str, float], dict[str, str]]:
    """Each camera's offset relative to the best-overlapping camera, chained along a maximum spanning tree of
    the cameras' possible overlap (Prim), each edge's relative offset from `clocks.pair_offset`; an edge whose
    search finds no clear minimum is skipped for the next best. Returns the offsets and the cameras not reached
    with the reason."""
    overlap = clocks.overlap_potential(tracks, ids, opts.max_clock_offset_s)
    C = len(ids)
    strong = overlap >= opts.min_shared_frames
    root = int(np.argmax((overlap * strong).sum(axis=1)))
    offsets = {ids[root]: 0.0}
    heap: list[tuple[float, int, int]] = []
    failures: dict[int, list[str]] = {}

    def push(a: int) -> None:
        for b in np.flatnonzero(strong[a]):
            if ids[b] not in offsets:
                heapq.heappush(heap, (-float(overlap[a, b]), a, int(b)))

    push(root)
    while heap:
        _, a, b = heapq.heappop(heap)
        if ids[b] in offsets:
            continue
        r = clocks.pair_offset(tracks[ids[a]], tracks[ids[b]], opts.max_clock_offset_s,
                               max_gap_periods=opts.max_gap_periods)
        if r is None or not (r.contrast < PAIR_MAX_CONTRAST and r.score_px < PAIR_MAX_SCORE_PX):
            failures.setdefault(b, []).append(
                f"with camera {ids[a]}: " + ("too few correspondences at any offset" if r is None else
                                             f"no offset makes one two-view geometry (best: median Sampson distance "
                                             f"{r.score_px:.2f} px, {r.contrast:.2f} of the median offset's)"))
            continue
        offsets[ids[b]] = offsets[ids[a]] + r.offset_s
        push(b)
    failed = {}
    for c in range(C):
        if ids[c] in offsets:
            continue
        best = int(overlap[c].max()) if C > 1 else 0
        if failures.get(c):
            failed[ids[c]] = ("its clock offset is not determined: the search against each camera it may share "
                              f"the wand with failed ({'; '.join(failures[c][:3])})")
        else:
            failed[ids[c]] = (f"its clock offset is not determined: it sees both LEDs together with another camera "
                              f"in at most {best} tenths of a second at any offset within "
                              f"±{opts.max_clock_offset_s:g} s (need {opts.min_shared_frames}, with a linked camera)")
    return offsets, failed


def _refine(res: SolveResult, robs: Observations, tracks: dict[str, clocks.Track], offsets: dict[str, float],
            opts: SolveOptions) -> dict[str, clocks.OffsetFit]:
    """Each calibrated camera's offset refined with the solve's poses held, against the wand triangulated from the
    other cameras (`clocks.leave_one_out_leds`: the camera's own mis-timed sightings would pull the wand towards
    them and the refinement would recover only part of its error per round)."""
    cids = sorted_ids(res.calibration.cameras)
    times, grid_index = np.unique(robs.timestamp, return_inverse=True)
    xy = np.full((len(cids), len(times), 2, 2), np.nan)
    for i, c in enumerate(cids):
        sel = robs.camera_id == c
        uv = np.stack([robs.uv1[sel], robs.uv2[sel]], axis=1)
        seen = np.isfinite(uv[..., 0])
        xy_c = np.full_like(uv, np.nan)
        xy_c[seen] = res.intrinsics[c].undistort_pixels(uv[seen])
        xy[i, grid_index[sel]] = xy_c
    T_cam_world = np.stack([se3.inverse(res.calibration.cameras[c].T_world_camera) for c in cids])
    AtA = clocks.led_normal_matrices(T_cam_world, xy)
    seen = np.isfinite(xy[..., 0])
    out = {}
    for i, c in enumerate(cids):
        X, views = clocks.leave_one_out_leds(AtA, seen, i)
        out[c] = clocks.refine_offset(tracks[c], res.intrinsics[c], T_cam_world[i], times, X, views, offsets[c],
                                      res.sigma_px)
    return out
