"""Plain run_* functions behind `camnet devices|capture|wand check|intrinsics ...` (the CLI only parses)."""

from __future__ import annotations

import json
import math
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from camnet.errors import CalibrationError, InputError

WRONG_PX = 2.0  # a reported LED farther than this from the truth is a wrong report


# ---- devices -------------------------------------------------------------------------------------
def errors_against_truth(uv_pair, truth, wrong_px: float = WRONG_PX) -> tuple[list[float], bool]:
    """A detection's LED positions (uv1, uv2; None where not reported) against a mock frame's truth: the pixel
    errors of the reported LEDs that are visible, and whether the frame holds a wrong report (an LED reported
    where it is not visible, or more than `wrong_px` from where it is)."""
    errors, wrong = [], False
    for i, uv in enumerate(uv_pair):
        if uv is None:
            continue
        if not truth.visible[i]:
            wrong = True
            continue
        e = float(np.linalg.norm(uv - truth.uv[i]))
        errors.append(e)
        wrong |= e > wrong_px
    return errors, wrong


def run_devices(*, depthai: bool = True, as_json: bool = False) -> str:
    from camnet.drivers.camera import detect_devices

    cams, notes = detect_devices(depthai=depthai)
    ports = []
    try:
        from serial.tools import list_ports

        for p in sorted(list_ports.comports(), key=lambda p: p.device):
            name = p.description if p.description and p.description != "n/a" else "serial port (no USB descriptor)"
            ports.append({"device": p.device, "name": name, "hwid": p.hwid if p.hwid != "n/a" else ""})
    except ImportError:
        notes.append("serial ports not searched: pyserial is not installed (pip install pyserial)")
    if as_json:
        return json.dumps({"cameras": [c.__dict__ for c in cams], "serial_ports": ports, "notes": notes}, indent=2)
    lines = ["Cameras:"]
    lines += [f"  {c.url:<32} {c.name}  [{c.details}]" for c in cams] or ["  (none found)"]
    lines.append("Serial ports (PTZ heads, VISCA):")
    lines += [f"  {p['device']:<32} {p['name']}  [{p['hwid']}]" for p in ports] or ["  (none found)"]
    lines += [f"note: {n}" for n in notes]
    return "\n".join(lines)


# ---- shared frame loop ---------------------------------------------------------------------------
@dataclass
class LoopOptions:
    frames: int | None = None
    duration_s: float | None = None


def _frames(cam, opts: LoopOptions):
    start = time.monotonic()
    n = 0
    while True:
        if opts.frames is not None and n >= opts.frames:
            return
        if opts.duration_s is not None and time.monotonic() - start >= opts.duration_s:
            return
        f = cam.read()
        if f is None:
            return
        n += 1
        yield f


def _camera_id(cam, given: str | None) -> str:
    if given:
        return given
    return str(getattr(cam, "camera_id", "0"))


# ---- capture -------------------------------------------------------------------------------------
def run_capture(url: str, record: Path, detector_config, *, camera_id: str | None = None,
                loop: LoopOptions | None = None, wall_clock: bool = False, append: bool = False) -> str:
    from camnet.calib.formats import Observations, read_observations, write_observations
    from camnet.drivers.camera import open_camera
    from camnet.vision.detector import WandDetector
    from camnet.vision.records import ObservationRecorder

    det = WandDetector(detector_config)
    rec = ObservationRecorder()
    counts: Counter = Counter()
    offset_ns = time.time_ns() - time.monotonic_ns() if wall_clock else 0
    t0 = time.monotonic()
    interrupted = False
    with open_camera(url) as cam:
        cid = _camera_id(cam, camera_id)
        try:
            for f in _frames(cam, loop or LoopOptions()):
                d = det.detect(f.image)
                counts[d.status] += 1
                t_ns = f.t_capture_ns + (offset_ns if f.clock == "monotonic" else 0)
                rec.add(cid, t_ns * 1e-9, d)
        except KeyboardInterrupt:
            interrupted = True  # keep what was captured
        dropped = cam.dropped
    obs = rec.observations()
    kept_rows = 0
    if append and Path(record).is_file():  # other cameras' rows stay; this camera's old rows are replaced
        old = read_observations(record)
        keep = np.array([str(c) != cid for c in old.camera_id], dtype=bool)
        kept_rows = int(keep.sum())
        obs = Observations(np.concatenate([old.camera_id[keep], obs.camera_id]),
                           np.concatenate([old.timestamp[keep], obs.timestamp]),
                           np.concatenate([old.uv1[keep], obs.uv1]), np.concatenate([old.uv2[keep], obs.uv2]))
    write_observations(record, obs)
    n = sum(counts.values())
    el = time.monotonic() - t0
    return (f"{'interrupted: ' if interrupted else ''}{n} frames in {el:.1f} s ({n / max(el, 1e-9):.1f} fps), "
            f"{dropped} dropped; both LEDs {counts['both']}, one LED {counts['led1'] + counts['led2']}, "
            f"none {counts['none']}, ambiguous {counts['ambiguous']}; wrote {len(rec)} rows for camera {cid} "
            f"to {record}" + (f" (kept {kept_rows} rows of other cameras)" if append else ""))


# ---- wand check ----------------------------------------------------------------------------------
def run_wand_check(url: str, detector_config, *, loop: LoopOptions | None = None, snapshots: Path | None = None,
                   every: int = 100, max_failure_snapshots: int = 3, as_json: bool = False) -> str:
    from camnet.drivers.camera import open_camera
    from camnet.vision.detector import WandDetector
    from camnet.vision.snapshots import annotate, write_snapshot

    det = WandDetector(detector_config)
    counts: Counter = Counter()
    rejects: Counter = Counter()
    area = ([], [])
    peak = ([], [])
    sat = ([], [])
    clipped = [0, 0]
    stamps = []
    errors = []
    wrong = 0
    truth_frames = 0
    written: list[str] = []
    failures = 0
    t_det = []
    t0 = time.monotonic()
    with open_camera(url) as cam:
        for k, f in enumerate(_frames(cam, loop or LoopOptions())):
            a = time.perf_counter()
            d = det.detect(f.image)
            t_det.append(time.perf_counter() - a)
            counts[d.status] += 1
            stamps.append(f.t_capture_ns)
            for b in d.blobs:
                if b.reject:
                    rejects[b.reject] += 1
            for i, b in enumerate((d.blob1, d.blob2)):
                if b is not None:
                    area[i].append(b.area_px)
                    peak[i].append(b.peak)
                    sat[i].append(b.saturation)
                    clipped[i] += b.saturated_px > 0
            truth = f.truth
            if truth is not None and hasattr(truth, "uv"):
                truth_frames += 1
                errs, bad = errors_against_truth((d.uv1, d.uv2), truth)
                errors += errs
                wrong += bad
            if snapshots is not None:
                fail = d.status in ("none", "ambiguous", "too_bright")
                if k % every == 0 or (fail and failures < max_failure_snapshots):
                    failures += fail
                    name = f"frame{f.seq:06d}_{d.status}.png"
                    tu = truth.uv if truth is not None and hasattr(truth, "uv") else None
                    written.append(str(write_snapshot(snapshots / name, annotate(f.image, d, title=name, truth_uv=tu))))
        dropped = cam.dropped
    el = time.monotonic() - t0
    n = sum(counts.values())
    if n == 0:
        raise InputError("the camera delivered no frames", where=url)
    per = np.diff(np.array(stamps)) * 1e-9 if len(stamps) > 1 else np.array([])
    rep = {
        "frames": n, "dropped": dropped, "elapsed_s": round(el, 3),
        "frame_rate_hz": round(n / max(el, 1e-9), 2),
        "capture_rate_hz": round(1.0 / float(np.median(per)), 2) if len(per) and np.median(per) > 0 else None,
        "detector_ms_median": round(float(np.median(t_det)) * 1e3, 3),
        "detection_rate_both": round(counts["both"] / n, 4),
        "status": dict(counts), "rejected_blobs": dict(rejects),
        "led": [{"frames": len(area[i]),
                 "area_px_median": float(np.median(area[i])) if area[i] else None,
                 "diameter_px_median": (round(2 * math.sqrt(float(np.median(area[i])) / math.pi), 2)
                                        if area[i] else None),
                 "peak_median": float(np.median(peak[i])) if peak[i] else None,
                 "clipped_share": round(clipped[i] / len(area[i]), 3) if area[i] else None,
                 "colour_saturation_median": round(float(np.median(sat[i])), 3) if sat[i] else None}
                for i in range(2)],
        "snapshots": written,
    }
    if truth_frames:
        rep["truth"] = {"frames": truth_frames, "wrong_detections": wrong,
                        "centroid_error_px_median": round(float(np.median(errors)), 4) if errors else None,
                        "centroid_error_px_p95": round(float(np.percentile(errors, 95)), 4) if errors else None}
    if as_json:
        return json.dumps(rep, indent=2)
    lines = [f"{n} frames in {el:.1f} s: {rep['frame_rate_hz']} fps processed"
             + (f", capture clock {rep['capture_rate_hz']} Hz" if rep["capture_rate_hz"] else "")
             + f", {dropped} dropped; detector {rep['detector_ms_median']} ms/frame (median)",
             f"detection: both LEDs {counts['both'] / n:.1%}, LED1 only {counts['led1'] / n:.1%}, "
             f"LED2 only {counts['led2'] / n:.1%}, none {counts['none'] / n:.1%}, "
             f"ambiguous {counts['ambiguous'] / n:.1%}"]
    for i, L in enumerate(rep["led"]):
        if L["frames"]:
            lines.append(f"LED{i + 1}: diameter {L['diameter_px_median']} px (area {L['area_px_median']:.0f}), "
                         f"peak {L['peak_median']:.0f}/255, clipped in {L['clipped_share']:.0%} of frames, "
                         f"colour saturation {L['colour_saturation_median']:.2f}")
        else:
            lines.append(f"LED{i + 1}: never found")
    if rejects:
        lines.append("rejected blobs: " + ", ".join(f"{k} {v}" for k, v in rejects.most_common()))
    if "truth" in rep:
        t = rep["truth"]
        lines.append(f"against the mock's truth: centroid error median {t['centroid_error_px_median']} px, "
                     f"p95 {t['centroid_error_px_p95']} px, wrong detections {wrong}/{truth_frames}")
    if written:
        lines.append(f"snapshots: {len(written)} in {snapshots}")
    hints = []
    for i, L in enumerate(rep["led"]):
        if L["frames"] and L["clipped_share"] and L["clipped_share"] > 0.9 and (L["area_px_median"] or 0) > 150:
            hints.append(f"LED{i + 1} is large and clipped: shorten the exposure for sharper centroids")
    if counts["both"] / n < 0.5 and rejects["saturation"] > n:
        hints.append("many bright blobs without colour: if they are the LEDs, their cores clip to white — set a "
                     "short manual exposure (v4l2:...?exposure=500, depthai://...?exposure=500)")
    if counts["both"] / n < 0.5:
        hints.append("fewer than half the frames have both LEDs: check --led1/--led2 colours, exposure and "
                     "--bright-threshold (see the snapshots)")
    lines += [f"hint: {h}" for h in hints]
    return "\n".join(lines)


# ---- intrinsics ----------------------------------------------------------------------------------
def run_intrinsics_calibrate(url: str, spec, output: Path, *, camera_id: str = "0", views: int = 25,
                             max_frames: int | None = 2000) -> str:
    from camnet.drivers.camera import open_camera
    from camnet.vision.intrinsics import BoardFinder, calibrate_views, collect_views

    finder = BoardFinder(spec)
    with open_camera(url) as cam:
        frames = (f.image for f in _frames(cam, LoopOptions(frames=max_frames)))
        kept, size, seen = collect_views(frames, finder, views_wanted=views)
    if len(kept) < 4:
        raise CalibrationError(f"the {spec.pattern} ({spec.cols}x{spec.rows}) was found in {len(kept)} distinct "
                               f"views of {seen} frames; need ≥ 4 (check --cols/--rows: a chessboard counts inner "
                               f"corners, a ChArUco board counts squares)")
    res = calibrate_views(kept, size)
    _merge_write(output, camera_id, res.camera)
    c = res.camera
    worst = max(res.per_view_rms_px)
    return (f"{len(kept)} views of {seen} frames; RMS reprojection {res.rms_px:.3f} px (worst view {worst:.3f}); "
            f"fx {c.fx:.2f} ± {res.std_fx_px:.2f}, fy {c.fy:.2f}, cx {c.cx:.2f}, cy {c.cy:.2f}, "
            f"dist [{', '.join(f'{d:.4f}' for d in c.dist)}]; wrote camera {camera_id} to {output}")


def run_intrinsics_import(path: Path, output: Path, *, camera_id: str = "0", width: int | None = None,
                          height: int | None = None) -> str:
    from camnet.vision.intrinsics import import_intrinsics

    cam = import_intrinsics(path, width=width, height=height)
    _merge_write(output, camera_id, cam)
    return (f"camera {camera_id}: {cam.width}x{cam.height}, fx {cam.fx:.3f}, fy {cam.fy:.3f}, cx {cam.cx:.3f}, "
            f"cy {cam.cy:.3f}, dist {list(cam.dist)}; wrote {output}")


def _merge_write(output: Path, camera_id: str, cam) -> None:
    from camnet.calib.formats import read_intrinsics, write_intrinsics

    cams = read_intrinsics(output) if Path(output).is_file() else {}
    cams[str(camera_id)] = cam
    write_intrinsics(output, cams)
