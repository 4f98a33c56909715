"""Benchmark: the people detector (camnet.vision.people, OpenCV's HOG) against the truth of `mock://targets`'
figures: how many of the people wholly in the frame it finds, how many detections are no person, the feet's
error as a share of the person's height (bias and standard deviation, u and v), and its time per frame.

Views: each of the room's three cameras at `--views` instants of a seed's walks, every other view at rest (the
floor's middle, widest) and the others aimed at a walker with up to a quarter of the zoom range. The detector's
defaults were chosen on seed 1; seed 2 checks them.

    .venv/bin/python tests/bench/bench_people.py [--seeds 1,2] [--views 10] [--hit-threshold -0.3]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

import numpy as np
from camnet.drivers.camera import open_camera
from camnet.drivers.camera.mock_targets import HeadReading

from camnet.vision.people import PeopleConfig, PeopleDetector

MATCH_FRACTION = 0.25  # a detection is a person's when its feet are within this share of the person's height


def views(seed: int, count: int):
    """(image, feet (N, 2) with NaN out of view, heights px (N,), wholly in the frame (N,)) per view."""
    rng = np.random.default_rng([seed, 5])
    for cam_i in range(3):
        cam = open_camera(f"mock://targets?camera={cam_i}&targets=5&bodies=true&seed={seed}")
        zoom = cam.profile.zoom
        for k in range(count):
            t_s = float(rng.uniform(5.0, 300.0))
            P = cam.markers_at(t_s)
            aim = P[rng.integers(len(P)), :2]
            pan, tilt = cam.model.look_at(np.r_[aim, 0.9])
            units = float(rng.uniform(zoom.min_units, zoom.min_units + 0.25 * (zoom.max_optical_units
                                                                              - zoom.min_units)))
            head = (HeadReading(math.degrees(pan) + rng.normal(0.0, 5.0), math.degrees(tilt) + rng.normal(0.0, 3.0),
                                units) if k % 2 else cam.head())
            image, truth = cam.render_at(t_s, head)
            yield image, truth.foot_uv, truth.body_height_px, truth.body_in_frame


def score(detector: PeopleDetector, seed: int, count: int) -> dict:
    found = people = wrong = detections = 0
    errors, seconds = [], []
    for image, feet, heights, whole in views(seed, count):
        t0 = time.perf_counter()
        det = detector.detect(image)
        seconds.append(time.perf_counter() - t0)
        seen = ~np.isnan(feet[:, 0])
        for f, h in zip(feet[whole], heights[whole], strict=True):
            people += 1
            if len(det.uv):
                d = np.linalg.norm(det.uv - f, axis=1)
                if d.min() < MATCH_FRACTION * h:
                    found += 1
                    errors.append((det.uv[int(np.argmin(d))] - f) / h)
        for uv in det.uv:
            detections += 1
            d = np.linalg.norm(feet[seen] - uv, axis=1) if seen.any() else np.array([np.inf])
            wrong += not (seen.any() and d.min() < MATCH_FRACTION * heights[seen][int(np.argmin(d))])
    e = np.array(errors).reshape(-1, 2)
    return {"found": found, "people": people, "wrong": wrong, "detections": detections,
            "bias": np.median(e, axis=0) if len(e) else np.full(2, np.nan),
            "sd": e.std(axis=0) if len(e) else np.full(2, np.nan), "s_median": float(np.median(seconds))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="1,2")
    ap.add_argument("--views", type=int, default=10)
    for f in dataclasses.fields(PeopleConfig):
        ap.add_argument(f"--{f.name.replace('_', '-')}", type=type(f.default), default=f.default)
    a = ap.parse_args()
    cfg = PeopleConfig(**{f.name: getattr(a, f.name) for f in dataclasses.fields(PeopleConfig)})
    det = PeopleDetector(cfg)
    print(f"PeopleConfig: {cfg}")
    for seed in (int(s) for s in a.seeds.split(",")):
        r = score(det, seed, a.views)
        print(f"seed {seed}: found {r['found']}/{r['people']} ({r['found'] / max(r['people'], 1):.0%}) of the people "
              f"wholly in the frame; {r['wrong']}/{r['detections']} detections are no person; feet error / height "
              f"bias u {r['bias'][0]:+.3f} v {r['bias'][1]:+.3f}, sd u {r['sd'][0]:.3f} v {r['sd'][1]:.3f}; "
              f"{r['s_median'] * 1e3:.0f} ms per frame (median)", flush=True)


if __name__ == "__main__":
    main()
