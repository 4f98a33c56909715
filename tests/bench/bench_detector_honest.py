"""Benchmark: the wand detector on mock://wand?render=physical (clipped cores, coloured halos, glints, lit rooms).

    .venv/bin/python tests/bench/bench_detector_honest.py [--frames 50] [--baseline main] [--only wand]

Conditions: LED pairs red+green, green+blue, blue+red (each colour twice); 640×480 and 1920×1080 (room12
camera 0 rescaled, the wand at 3–7 m); a room with lamps, a screen and a window, without or with the hard
distractors (two indicator lights of the wand's own colours, six equipment indicators, half of them
blinking, two glints — moving, elongated reflections of the LEDs — and an exit sign); short-exposure wand
capture (`exposure=1000` µs) or a normally exposed lit room (`lighting=lit`, auto exposure ≈ 12 ms). Each
clip is `--frames` consecutive frames at 30 Hz from its own start time; frames are rendered once and given
to each detector in turn (fresh detector per clip, ROI tracking on, as `camnet capture` runs it).

Per condition, pooled over both LEDs and all frames but the first (a detector may spend the first frame
learning the static lights):
- rate: reports within 2 px of the true centre / LED-frames where the LED is visible and clear (in the image,
  not occluded, not in another light's glare: LedTruth.clear — an LED in front of a clipped window is not
  there to find; "glare" counts those LED-frames);
- med / p95: centroid error of those reports, px;
- wrong: reports farther than 2 px from their LED's truth, or of an LED not visible, / all reports;
- swaps: reports within 2 px of the *other* LED's truth;
- amb: frames the detector reported ambiguous (dropped, never guessed).

`--baseline REF` also runs camnet/vision/detector.py as it is at git REF on the same frames (the table's
"ref" rows). Runs in ~3 min on the 2-core machine at the default 50 frames.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
import types
from pathlib import Path

import cv2
import numpy as np
from camnet.drivers.camera import open_camera

from camnet.vision.colours import parse_colour
from camnet.vision.detector import DetectorConfig, WandDetector

PAIRS = (("red", "green"), ("green", "blue"), ("blue", "red"))
SIZES = ((640, 480), (1920, 1080))
ROOM = "&lights=4&screens=1&windows=1"
HARD = "&same_colour_lights=2&indicators=6&glints=2&exit_signs=1"
MODES = (("wand", "&exposure=1000"), ("lit", "&lighting=lit"))


def load_detector_at(ref: str) -> types.ModuleType:
    root = Path(__file__).resolve().parents[2]
    src = subprocess.run(["git", "-C", str(root), "show", f"{ref}:camnet/vision/detector.py"], check=True,
                         capture_output=True, text=True).stdout
    mod = types.ModuleType(f"detector_at_{ref}")
    sys.modules[mod.__name__] = mod  # dataclasses look their module up
    exec(compile(src, f"{ref}:camnet/vision/detector.py", "exec"), mod.__dict__)
    return mod


def score(dets, truths) -> dict:
    errs, found, visible, glare, reports, wrong, swaps, amb = [], 0, 0, 0, 0, 0, 0, 0
    for k, (d, t) in enumerate(zip(dets, truths, strict=True)):
        if k == 0:
            continue
        amb += d.status == "ambiguous"
        for i, uv in enumerate((d.uv1, d.uv2)):
            visible += bool(t.clear[i])
            glare += bool(t.visible[i] and not t.clear[i])
            if uv is None:
                continue
            reports += 1
            if not t.visible[i]:
                wrong += 1
                continue
            e = float(np.linalg.norm(uv - t.uv[i]))
            if e <= 2.0:
                found += t.clear[i]
                errs.append(e)
            else:
                wrong += 1
                j = 1 - i
                swaps += bool(t.visible[j] and np.linalg.norm(uv - t.uv[j]) <= 2.0)
    e = np.array(errs) if errs else np.array([np.nan])
    return {"rate": found / max(visible, 1), "med": float(np.median(e)), "p95": float(np.percentile(e, 95)),
            "wrong": wrong / max(reports, 1), "swaps": swaps, "amb": amb, "visible": visible, "glare": glare,
            "reports": reports}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=50)
    ap.add_argument("--baseline", default=None, help="also run the detector at this git ref, e.g. main")
    ap.add_argument("--only", default=None, help="run only conditions whose label contains this text")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    detectors = [("new", DetectorConfig, WandDetector)]
    if args.baseline:
        m = load_detector_at(args.baseline)
        detectors.insert(0, ("ref", m.DetectorConfig, m.WandDetector))
    print(f"{'condition':<34} {'det':>4} {'vis':>5} {'glare':>5} {'rate':>7} {'med px':>7} {'p95 px':>7} {'wrong':>7} "
          f"{'swaps':>5} {'amb':>4} {'ms':>6}")
    t_start = time.perf_counter()
    totals: dict[str, list] = {}
    for ci, (mode, mode_q) in enumerate(MODES):
        for w, h in SIZES:
            for hard in (False, True):
                for pi, (c1, c2) in enumerate(PAIRS):
                    label = f"{mode} {w}x{h} {'hard' if hard else 'room'} {c1[0]}{c2[0]}"
                    if args.only and args.only not in label:
                        continue
                    t0 = 5.0 + 7.0 * pi + 3.0 * ci + 2.0 * hard
                    url = (f"mock://wand?scenario=room12&camera=0&seed=1&t0={t0}&frames={args.frames}&width={w}"
                           f"&height={h}&render=physical&led1={c1}&led2={c2}{ROOM}{HARD if hard else ''}{mode_q}")
                    with open_camera(url) as cam:
                        frames = [(f.image, f.truth) for f in cam]
                    truths = [t for _, t in frames]
                    for name, cfg_cls, det_cls in detectors:
                        det = det_cls(cfg_cls(led1=parse_colour(c1), led2=parse_colour(c2)))
                        a = time.perf_counter()
                        dets = [det.detect(img) for img, _ in frames]
                        ms = (time.perf_counter() - a) / len(frames) * 1e3
                        r = score(dets, truths)
                        totals.setdefault(name, []).append(r)
                        print(f"{label:<34} {name:>4} {r['visible']:5d} {r['glare']:5d} {r['rate']:7.1%} "
                              f"{r['med']:7.3f} {r['p95']:7.3f} {r['wrong']:7.2%} {r['swaps']:5d} {r['amb']:4d} "
                              f"{ms:6.1f}",
                              flush=True)
    for name, rs in totals.items():
        vis = sum(r["visible"] for r in rs)
        rep = sum(r["reports"] for r in rs)
        print(f"{name}: pooled rate {sum(r['rate'] * r['visible'] for r in rs) / max(vis, 1):.1%}, wrong "
              f"{sum(r['wrong'] * r['reports'] for r in rs) / max(rep, 1):.2%}, swaps {sum(r['swaps'] for r in rs)}, "
              f"worst rate {min(r['rate'] for r in rs):.1%}")
    print(f"total {time.perf_counter() - t_start:.0f} s")


if __name__ == "__main__":
    main()
