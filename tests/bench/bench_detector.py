"""Benchmark: wand detector time per frame vs one cv2.cvtColor BGR→HSV pass over the same frame.

Single-threaded (cv2.setNumThreads(1)). Frames are mock:// renders of room12 camera 0 (clutter, six bright
lights, noise) resampled to 640×480, 1280×720 and 1920×1080, consecutive in time so ROI mode can track.
Each round visits every frame in order and times, back to back on that frame: the HSV pass (preallocated
output), the full-frame detector (roi off) and the ROI detector (roi on, tracking across the round).
Medians over all frames and rounds; the ratio is median(detector) / median(HSV) from the same run.

    .venv/bin/python tests/bench/bench_detector.py [--frames 40] [--rounds 15]

Goal (issue 5): full-frame ≤ 2.5×, ROI ≤ 0.5×.

    .venv/bin/python tests/bench/bench_detector.py --accuracy [--frames 300]

prints instead the accuracy figures against the mock's truth for every 1280×720 camera of room12 (seed 1):
centroid error median / p95, detection rate over frames with both LEDs visible, apart and clear of other
lights' glare (LedTruth.clear), and wrong
detections (an accepted blob > 2 px from the truth, or reported while hidden), with clutter and lamps, and
again with static lights of the LEDs' own colours and 10 % occlusion.
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np
from camnet.drivers.camera import open_camera

from camnet.vision.detector import DetectorConfig, WandDetector


def accuracy(frames: int) -> None:
    from camnet.world.scenarios import build_scenario

    sc = build_scenario("room12", 1)
    cams = [c for c in sc.camera_ids if (sc.intrinsics[c].width, sc.intrinsics[c].height) == (1280, 720)]
    print(f"room12 seed 1, 1280×720 cameras {cams}, {frames} frames each from t0=5 s")
    for label, extra in (("clutter + 12 lamps", "&lights=12"),
                         ("+ 2 same-colour lights, 20 lamps, 10 % occlusion",
                          "&lights=20&same_colour_lights=2&occlusion=0.1")):
        errors, eligible, found, wrong, n, visible = [], 0, 0, 0, 0, 0
        for c in cams:
            det = WandDetector(DetectorConfig())
            with open_camera(f"mock://wand?scenario=room12&camera={c}&seed=1&t0=5&frames={frames}{extra}") as cam:
                for f in cam:
                    n += 1
                    d = det.detect(f.image)
                    t = f.truth
                    bad = False
                    for i, uv in enumerate((d.uv1, d.uv2)):
                        if uv is None:
                            continue
                        if not t.visible[i]:
                            bad = True
                            continue
                        e = float(np.linalg.norm(uv - t.uv[i]))
                        errors.append(e)
                        bad |= e > 2.0
                    wrong += bad
                    if t.visible.all() and t.separation_px > 4 * float(t.radius_px.max()) + 6:
                        visible += 1
                        if t.clear.all():
                            eligible += 1
                            found += d.status == "both"
        e = np.array(errors)
        print(f"  {label}: frames {n}; centroid error median {np.median(e):.4f} px, p95 "
              f"{np.percentile(e, 95):.4f} px, max {e.max():.3f} px; both found {found}/{eligible} = "
              f"{found / eligible:.2%} (of {visible} frames with both visible and apart, {visible - eligible} "
              f"had an LED in another light's glare); wrong detections {wrong}/{n} = {wrong / n:.3%}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--extra", default="", help="extra mock:// options, e.g. '&lights=20&same_colour_lights=2'")
    ap.add_argument("--accuracy", action="store_true", help="print accuracy figures instead of timings")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    if args.accuracy:
        accuracy(args.frames)
        return
    print(f"cv2 {cv2.__version__}, threads {cv2.getNumThreads()}, frames {args.frames}, rounds {args.rounds}")
    print(f"{'resolution':>11} {'HSV ms':>8} {'full ms':>8} {'full/HSV':>9} {'ROI ms':>8} {'ROI/HSV':>8} "
          f"{'ROI share':>9} {'found':>6}")
    for w, h in ((640, 480), (1280, 720), (1920, 1080)):
        url = f"mock://wand?scenario=room12&camera=0&seed=1&t0=10&width={w}&height={h}{args.extra}"
        with open_camera(url) as cam:
            frames = [cam.read().image for _ in range(args.frames)]
        hsv = np.empty_like(frames[0])
        full = WandDetector(DetectorConfig(roi=False))
        roi = WandDetector(DetectorConfig(roi=True))
        t_hsv, t_full, t_roi = [], [], []
        roi_mode = 0
        found = 0
        for _ in range(args.rounds):
            roi.reset()
            for img in frames:
                a = time.perf_counter()
                cv2.cvtColor(img, cv2.COLOR_BGR2HSV, dst=hsv)
                b = time.perf_counter()
                d_full = full.detect(img)
                c = time.perf_counter()
                d_roi = roi.detect(img)
                e = time.perf_counter()
                t_hsv.append(b - a)
                t_full.append(c - b)
                t_roi.append(e - c)
                roi_mode += d_roi.mode == "roi"
                found += d_full.status == "both"
        n = len(t_hsv)
        m_hsv, m_full, m_roi = (float(np.median(x)) * 1e3 for x in (t_hsv, t_full, t_roi))
        print(f"{w:>5}×{h:<5} {m_hsv:8.3f} {m_full:8.3f} {m_full / m_hsv:8.2f}× {m_roi:8.3f} {m_roi / m_hsv:7.2f}× "
              f"{roi_mode / n:8.0%} {found / n:6.0%}")


if __name__ == "__main__":
    main()
