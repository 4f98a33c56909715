"""World-frame accuracy against the synthetic floor (not collected by pytest).

    OMP_NUM_THREADS=1 .venv/bin/python tests/bench/bench_world_frame.py [--scenarios cube50,room12] [--seeds 0-5]
        [--duration-s S]

Per scenario and seed: the whole session (the scenario's duration unless --duration-s) plus 8 floor touches
(camnet/sim/floor.py: the wand upright on the floor, 10 frames each) is solved (`camnet calibrate solve`'s
engine); then each method sets the frame from its own captures, rendered through the true cameras with the
scenario's pixel noise, and `floor.frame_errors` measures it against the true frame on the floor z = 0:

* wand_on_floor: 3 placements of 10 frames, the first at the true frame's origin along its +x;
* marked_points: an L-frame with arms of the wand's length, 10 frames per mark;
* lowest_wand: the whole session's fitted LED positions (the truth: below camera 0, x its viewing direction);
* lowest_wand without the touches: the session alone, which has no floor: it must be refused.

Errors: floor tilt (deg), height of the estimated floor over the true one at the floor area's centre (mm),
x axis on the floor (deg), origin (mm); and the calibration's own shape error (camera-centre rigid-fit RMS, mm),
which every frame inherits. The summary gives each method's mean and worst |error| over the seeds."""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from camnet.calib.solve import fit_wand, solve
from camnet.calib.world_frame import (
    apply_world_frame,
    frame_from_lowest_wand,
    frame_from_marked_points,
    frame_from_wand_on_floor,
    led_covariances,
    triangulate_static,
)
from camnet.errors import InputError
from camnet.sim import floor
from camnet.world.scenarios import build_scenario

KEYS = ("floor_tilt_deg", "height_mm", "axis_deg", "origin_mm")


def seeds_arg(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b or a) + 1))
    return out


def run(name: str, seed: int, duration_s: float | None) -> list[tuple[str, dict | str]]:
    sc = build_scenario(name, seed, None if duration_s is None else {"wand.duration_s": duration_s})
    obs, _ = sc.observations()
    rng = np.random.default_rng([seed, 24])
    touch, _ = floor.floor_touch_captures(sc, rng)
    session = floor.concat([obs, touch])
    cal = solve(session, sc.intrinsics, sc.wand_length_m).calibration
    T_fw = floor.true_frame(sc, rng)
    rows: list[tuple[str, dict | str]] = []

    def attempt(label: str, set_frame, T_truth) -> None:
        try:
            rows.append((label, floor.frame_errors(apply_world_frame(cal, set_frame()), sc, T_truth)))
        except InputError as e:
            rows.append((label, "refused: " + str(e).split(": ", 1)[-1][:110]))

    caps, _ = floor.wand_on_floor_captures(sc, T_fw, rng, placements=3)
    attempt("wand_on_floor", lambda: frame_from_wand_on_floor(
        [(triangulate_static(o, sc.intrinsics, cal, 1).position, triangulate_static(o, sc.intrinsics, cal, 2)
          .position) for o in caps], cal), T_fw)
    marks, _ = floor.marked_point_captures(sc, T_fw, rng)
    attempt("marked_points", lambda: frame_from_marked_points(
        *(triangulate_static(o, sc.intrinsics, cal, 1).position for o in marks), cal), T_fw)
    T_cam = floor.camera_frame(sc, cal.reference_camera)
    for label, o in (("lowest_wand", session), ("lowest_wand, no touches", obs)):
        fit = fit_wand(o, sc.intrinsics, cal)
        attempt(label, lambda fit=fit: frame_from_lowest_wand(fit.led_world_m, led_covariances(fit, cal, sc.intrinsics),
                                                               cal), T_cam)
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenarios", default="cube50,room12")
    ap.add_argument("--seeds", default="0-5")
    ap.add_argument("--duration-s", type=float, default=None)
    args = ap.parse_args()
    results: dict[tuple[str, str], list[dict | str]] = {}
    print(f"{'scenario':8} {'seed':>4} {'method':24} {'tilt°':>7} {'height mm':>9} {'axis°':>7} {'origin mm':>9} "
          f"{'calib mm':>8}")
    for name in args.scenarios.split(","):
        for seed in seeds_arg(args.seeds):
            t0 = time.perf_counter()
            for method, r in run(name, seed, args.duration_s):
                results.setdefault((name, method), []).append(r)
                if isinstance(r, str):
                    print(f"{name:8} {seed:4d} {method:24} {r}")
                else:
                    print(f"{name:8} {seed:4d} {method:24} {r['floor_tilt_deg']:7.3f} {r['height_mm']:9.2f} "
                          f"{r['axis_deg']:7.3f} {r['origin_mm']:9.2f} {r['camera_fit_rms_mm']:8.2f}")
            print(f"# {name} seed {seed}: {time.perf_counter() - t0:.1f} s", flush=True)
    print("\nsummary: mean / worst |error| over the seeds")
    for (name, method), rs in results.items():
        ok = [r for r in rs if isinstance(r, dict)]
        head = f"{name:8} {method:24} {len(ok)}/{len(rs)} set"
        if ok:
            cells = [f"{k} {np.mean([abs(r[k]) for r in ok]):.3f} / {np.max([abs(r[k]) for r in ok]):.3f}"
                     for k in KEYS]
            head += ": " + ", ".join(cells)
        print(head)
    return 0


if __name__ == "__main__":
    sys.exit(main())
