"""Benchmark: wand detector time per frame vs one cv2.cvtColor BGR→HSV pass over the same frame.

Single-threaded (cv2.setNumThreads(1)). Frames are mock:// renders of room12 camera 0 (clutter, six bright
lights, noise) resampled to 640×480, 1280×720 and 1920×1080, consecutive in time so ROI mode can track.
Each round visits every frame in order and times, back to back on that frame: the HSV pass (preallocated
output), the full-frame detector (roi off) and the ROI detector (roi on, tracking across the round).
Medians over all frames and rounds; the ratio is median(detector) / median(HSV) from the same run.

    .venv/bin/python tests/bench/bench_detector.py [--frames 40] [--rounds 15] [--baseline main]

Goal (issues 5, 22): full-frame ≤ 2.5×, ROI ≤ 0.5×. `--baseline REF` also times (or scores) the detector as it is
at git REF (camnet/vision/detector.py there) on the same frames, interleaved in the same rounds (rows "ref").

    .venv/bin/python tests/bench/bench_detector.py --accuracy [--frames 300] [--baseline main]

prints instead the accuracy figures against the mock's truth for every 1280×720 camera of room12 (seed 1):
centroid error median / p95, detection rate over frames with both LEDs visible, apart and clear of other
lights' glare (LedTruth.clear), and wrong detections (an accepted blob > 2 px from the truth, or reported while
hidden), with clutter and lamps, and again with static lights of the LEDs' own colours and 10 % occlusion.
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np
from bench_detector_honest import load_detector_at
from camnet.drivers.camera import open_camera

from camnet.vision.commands import errors_against_truth
from camnet.vision.detector import DetectorConfig, WandDetector


def accuracy(frames: int, detectors) -> None:
    from camnet.world.scenarios import build_scenario

    sc = build_scenario("room12", 1)
    cams = [c for c in sc.camera_ids if (sc.intrinsics[c].width, sc.intrinsics[c].height) == (1280, 720)]
    print(f"room12 seed 1, 1280×720 cameras {cams}, {frames} frames each from t0=5 s")
    for label, extra in (("clutter + 12 lamps", "&lights=12"),
                         ("+ 2 same-colour lights, 20 lamps, 10 % occlusion",
                          "&lights=20&same_colour_lights=2&occlusion=0.1")):
        clips = []
        for c in cams:
            with open_camera(f"mock://wand?scenario=room12&camera={c}&seed=1&t0=5&frames={frames}{extra}") as cam:
                clips.append([(f.image, f.truth) for f in cam])
        for name, cfg_cls, det_cls in detectors:
            print(f"  {name} {label}: {score_accuracy(clips, cfg_cls, det_cls)}")


def score_accuracy(clips, cfg_cls, det_cls) -> str:
    errors, eligible, found, wrong, n, visible = [], 0, 0, 0, 0, 0
    for clip in clips:
        det = det_cls(cfg_cls())
        for image, t in clip:
            n += 1
            d = det.detect(image)
            errs, bad = errors_against_truth((d.uv1, d.uv2), t)
            errors += errs
            wrong += bad
            if t.visible.all() and t.separation_px > 4 * float(t.radius_px.max()) + 6:
                visible += 1
                if t.clear.all():
                    eligible += 1
                    found += d.status == "both"
    e = np.array(errors)
    return (f"frames {n}; centroid error median {np.median(e):.4f} px, p95 {np.percentile(e, 95):.4f} px, max "
            f"{e.max():.3f} px; both found {found}/{eligible} = {found / eligible:.2%} (of {visible} frames with "
            f"both visible and apart, {visible - eligible} had an LED in another light's glare); wrong detections "
            f"{wrong}/{n} = {wrong / n:.3%}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--extra", default="", help="extra mock:// options, e.g. '&lights=20&same_colour_lights=2'")
    ap.add_argument("--accuracy", action="store_true", help="print accuracy figures instead of timings")
    ap.add_argument("--baseline", default=None, help="also run the detector at this git ref, e.g. main")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    detectors = [("new", DetectorConfig, WandDetector)]
    if args.baseline:
        m = load_detector_at(args.baseline)
        detectors.insert(0, ("ref", m.DetectorConfig, m.WandDetector))
    if args.accuracy:
        accuracy(args.frames, detectors)
        return
    print(f"cv2 {cv2.__version__}, threads {cv2.getNumThreads()}, frames {args.frames}, rounds {args.rounds}")
    print(f"{'resolution':>11} {'det':>4} {'HSV ms':>8} {'full ms':>8} {'full/HSV':>9} {'ROI ms':>8} {'ROI/HSV':>8} "
          f"{'ROI share':>9} {'found':>6}")
    for w, h in ((640, 480), (1280, 720), (1920, 1080)):
        url = f"mock://wand?scenario=room12&camera=0&seed=1&t0=10&width={w}&height={h}{args.extra}"
        with open_camera(url) as cam:
            frames = [cam.read().image for _ in range(args.frames)]
        hsv = np.empty_like(frames[0])
        runs = [(name, det_cls(cfg_cls(roi=False)), det_cls(cfg_cls(roi=True))) for name, cfg_cls, det_cls in detectors]
        t_hsv: list[float] = []
        t_full: dict[str, list[float]] = {name: [] for name, _, _ in runs}
        t_roi: dict[str, list[float]] = {name: [] for name, _, _ in runs}
        roi_mode = dict.fromkeys(t_full, 0)
        found = dict.fromkeys(t_full, 0)
        for _ in range(args.rounds):
            for _, _, roi in runs:
                roi.reset()
            for img in frames:
                a = time.perf_counter()
                cv2.cvtColor(img, cv2.COLOR_BGR2HSV, dst=hsv)
                t_hsv.append(time.perf_counter() - a)
                for name, full, roi in runs:
                    b = time.perf_counter()
                    d_full = full.detect(img)
                    c = time.perf_counter()
                    d_roi = roi.detect(img)
                    e = time.perf_counter()
                    t_full[name].append(c - b)
                    t_roi[name].append(e - c)
                    roi_mode[name] += d_roi.mode == "roi"
                    found[name] += d_full.status == "both"
        n = len(t_hsv)
        m_hsv = float(np.median(t_hsv)) * 1e3
        for name, _, _ in runs:
            m_full, m_roi = (float(np.median(x)) * 1e3 for x in (t_full[name], t_roi[name]))
            print(f"{w:>5}×{h:<5} {name:>4} {m_hsv:8.3f} {m_full:8.3f} {m_full / m_hsv:8.2f}× {m_roi:8.3f} "
                  f"{m_roi / m_hsv:7.2f}× {roi_mode[name] / n:8.0%} {found[name] / n:6.0%}")


if __name__ == "__main__":
    main()
