"""Benchmark: wand detector time per frame vs one cv2.cvtColor BGR→HSV pass over the same frame.

Single-threaded (cv2.setNumThreads(1)). Frames are mock:// renders of room12 camera 0 (clutter, six bright
lights, noise) resampled to 640×480, 1280×720 and 1920×1080, consecutive in time so ROI mode can track.
Each round visits every frame in order and times, back to back on that frame: the HSV pass (preallocated
output), the full-frame detector (roi off) and the ROI detector (roi on, tracking across the round).
Medians over all frames and rounds; the ratio is median(detector) / median(HSV) from the same run.

    .venv/bin/python tests/bench/bench_detector.py [--frames 40] [--rounds 15]

Goal (issue 5): full-frame ≤ 2.5×, ROI ≤ 0.5×.
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np
from camnet.drivers.camera import open_camera

from camnet.vision.detector import DetectorConfig, WandDetector


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--extra", default="", help="extra mock:// options, e.g. '&lights=20&same_colour_lights=2'")
    args = ap.parse_args()
    cv2.setNumThreads(1)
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
