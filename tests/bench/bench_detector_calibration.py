"""Benchmark: the calibration from the detector's observations on the physical mock against the solve on exact ones.

    .venv/bin/python tests/bench/bench_detector_calibration.py [--scenario room12] [--seeds 1] [--held-out 2,3]
        [--modes wand,lit] [--clips 10] [--clip-frames 10] [--cameras 0,3,6] [--baseline main]

Per scenario seed and condition, every camera of the scenario renders the same frames through
`mock://wand?render=physical` at its own resolution, in a room with lamps, a screen and a window and the hard
distractors of tests/bench/bench_detector_honest.py (two indicators of the wand's own colours, six equipment
indicators, half of them blinking, two glints, an exit sign); `wand`: the 1 ms wand-capture exposure, `lit`: a
normally exposed lit room. The frames are `--clips` clips of `--clip-frames` consecutive frames at the scenario's
rate, spread evenly over its duration (rendering is the cost: ~0.2 s per 1080p frame). Each camera's frames go
through one WandDetector in order and an ObservationRecorder (the path of `camnet capture` and the daemon) into an
observations CSV; `camnet calibrate solve` (run_solve) calibrates from it. The same frames' exact observations —
the true projections of every visible LED plus the scenario's pixel noise (`noise.sigma_px`), dropped where the
scenario drops them — are solved the same way.

Printed per seed and condition: LED reports of the detector, wrong reports (farther than 2 px from the LED's truth
or of an LED not visible) and their share, the share of visible LEDs reported; per solve the cameras calibrated and
translation / rotation RMSE against the ground truth in the reference camera's frame (no fit) and after a rigid
fit; `ratio t` / `ratio r` = the detector's translation / rotation RMSE (no fit) over the exact solve's (the
issue's goal: ≤ 1.2), `/same` its translation RMSE over that of `exact@det` (the exact observations of only the
LED-frames the detector reported correctly: > 1 is what its centroids and wrong reports cost, `exact@det` over
`exact` what its misses cost); `med px` / `p95 px` the error of its correct reports. `--baseline REF` also runs
camnet/vision/detector.py at git REF on the same frames. Tuning seeds (`--seeds`) and held-out seeds
(`--held-out`) are printed and pooled separately.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from camnet.drivers.camera import open_camera

from camnet.calib.formats import (
    Calibration,
    CameraPose,
    Observations,
    read_calibration,
    write_intrinsics,
    write_observations,
)
from camnet.calib.score import score
from camnet.calib.solve import SolveOptions, run_solve
from camnet.vision.colours import parse_colour
from camnet.vision.commands import WRONG_PX
from camnet.vision.detector import DetectorConfig, WandDetector
from camnet.vision.records import ObservationRecorder

ROOM = "&lights=4&screens=1&windows=1"
HARD = "&same_colour_lights=2&indicators=6&glints=2&exit_signs=1"
MODES = {"wand": "&exposure=1000", "lit": "&lighting=lit"}


@dataclass
class DetectorRun:
    """One detector's observations of a scenario's frames and its reports scored against the mock's truth."""

    obs: Observations
    reports: int = 0
    wrong: int = 0
    found: int = 0  # reports within WRONG_PX of a visible LED
    errors_px: list[float] = field(default_factory=list)  # their distances to the truth
    ms_per_frame: float = 0.0


@dataclass
class Clips:
    """A scenario's rendered frames: per camera the frame indices, images' detections and exact observations."""

    scenario: object
    exact: dict[str, Observations]  # "exact", "exact@NAME" (render_and_detect)
    visible: int  # LED-frames where the LED is visible (in the image, not occluded)
    runs: dict[str, DetectorRun] = field(default_factory=dict)


def frame_indices(duration_s: float, rate_hz: float, clips: int, clip_frames: int) -> list[int]:
    """`clips` runs of `clip_frames` consecutive frame indices, spread evenly over the scenario's duration."""
    n_total = int(duration_s * rate_hz)
    starts = np.linspace(0, max(n_total - clip_frames, 0), clips).astype(int)
    return sorted({int(s) + j for s in starts for j in range(clip_frames)})


def _observations(cam: list, t: list, a: list, b: list) -> Observations:
    keep = ~(np.isnan(np.array(a).reshape(-1, 2)[:, 0]) & np.isnan(np.array(b).reshape(-1, 2)[:, 0]))
    return Observations(np.array(cam, dtype=object)[keep], np.array(t, float)[keep],
                        np.array(a, float).reshape(-1, 2)[keep], np.array(b, float).reshape(-1, 2)[keep])


def render_and_detect(scenario: str, seed: int, mode: str, leds: tuple[str, str], frames: list[int],
                      detectors: dict[str, tuple[type, type]], cameras: list[str] | None = None) -> Clips:
    """Render `frames` of every camera, run each detector on them in order, collect the exact observations:
    `exact` (true projections + the scenario's noise) and, per detector, `exact@NAME` (the same, only on the
    LED-frames that detector reported correctly: what its misses alone cost)."""
    from camnet.world.scenarios import build_scenario

    sc = build_scenario(scenario, seed)
    rng = np.random.default_rng([seed, 77])
    min_sep = sc.config.realism.min_separation_px
    recs = {name: ObservationRecorder() for name in detectors}
    runs = {name: DetectorRun(Observations(np.zeros(0, object), np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2))))
            for name in detectors}
    cols: dict[str, tuple[list, list, list, list]] = {}

    def add(key: str, cid: str, t_s: float, uv: np.ndarray) -> None:
        c = cols.setdefault(key, ([], [], [], []))
        c[0].append(cid)
        c[1].append(t_s)
        c[2].append(uv[0])
        c[3].append(uv[1])

    visible = 0
    nan2 = np.full((2, 2), np.nan)
    for cid in cameras or sc.camera_ids:
        url = (f"mock://wand?scenario={scenario}&camera={cid}&seed={seed}&render=physical&led1={leds[0]}"
               f"&led2={leds[1]}{ROOM}{HARD}{MODES[mode]}")
        dets = {name: det_cls(cfg_cls(led1=parse_colour(leds[0]), led2=parse_colour(leds[1])))
                for name, (cfg_cls, det_cls) in detectors.items()}
        with open_camera(url) as cam:
            cam_model = sc.intrinsics[cid]
            for k in frames:
                image, truth = cam.render(k)
                t_s = cam.time_of(k)
                visible += int(truth.visible.sum())
                # exact: the true projections plus the scenario's noise, kept as Scenario.observations keeps them
                vis = truth.visible.copy()
                if vis.all() and truth.separation_px < min_sep:
                    vis[:] = False
                true_uv = np.where(vis[:, None], truth.uv, np.nan)
                noisy = true_uv + rng.normal(0.0, sc.config.sigma_px, (2, 2))
                for i in range(2):
                    if vis[i] and not cam_model.in_image(noisy[i:i + 1])[0]:
                        noisy[i] = np.nan
                add("exact", cid, t_s, noisy)
                for name, det in dets.items():
                    a = time.perf_counter()
                    d = det.detect(image)
                    runs[name].ms_per_frame += (time.perf_counter() - a) * 1e3
                    recs[name].add(cid, t_s, d)
                    ok_uv = nan2.copy()
                    for i, uv in enumerate((d.uv1, d.uv2)):
                        if uv is None:
                            continue
                        runs[name].reports += 1
                        ok = bool(truth.visible[i]) and float(np.linalg.norm(uv - truth.uv[i])) <= WRONG_PX
                        runs[name].found += ok
                        runs[name].wrong += not ok
                        if ok:
                            ok_uv[i] = noisy[i]
                            runs[name].errors_px.append(float(np.linalg.norm(uv - truth.uv[i])))
                    add(f"exact@{name}", cid, t_s, ok_uv)
    n_frames = len(frames) * len(cameras or sc.camera_ids)
    for name, r in runs.items():
        r.obs = recs[name].observations()
        r.ms_per_frame /= max(n_frames, 1)
    return Clips(sc, {key: _observations(*c) for key, c in cols.items()}, visible, runs)


def solve_and_score(sc, obs: Observations, workdir: Path, label: str, cameras: list[str] | None = None) -> dict:
    """`camnet calibrate solve` on `obs` (written as a CSV) with the true intrinsics; scored against the truth."""
    csv = workdir / f"{label}.csv"
    write_observations(csv, obs)
    intr = workdir / "intrinsics.json"
    if not intr.exists():
        write_intrinsics(intr, {c: sc.intrinsics[c] for c in cameras or sc.camera_ids})
    out = workdir / f"{label}.calib.json"
    run_solve(csv, intr, sc.wand_length_m, out, SolveOptions(progress=False, seed=0))
    est = read_calibration(out)
    ids = cameras or sc.camera_ids
    truth = Calibration(ids[0], sc.wand_length_m, {c: CameraPose(sc.T_world_cam[c][:3, :3], sc.T_world_cam[c][:3, 3])
                                                   for c in ids})
    s = score(truth, est)
    return {"cameras": len(est.cameras), "of": len(ids), "t_mm": 1e3 * s["translation_rmse_m"],
            "r_deg": s["rotation_rmse_deg"], "ft_mm": 1e3 * s["fitted_translation_rmse_m"],
            "fr_deg": s["fitted_rotation_rmse_deg"]}


def run_case(scenario: str, seed: int, mode: str, leds: tuple[str, str], frames: list[int],
             detectors: dict[str, tuple[type, type]], cameras: list[str] | None = None) -> list[dict]:
    """One seed and condition: a row per exact observation set and per detector (its ratio to `exact`)."""
    clips = render_and_detect(scenario, seed, mode, leds, frames, detectors, cameras)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        out = []
        for key, obs in clips.exact.items():
            out.append({"source": key, "rows": len(obs), **solve_and_score(clips.scenario, obs, work,
                                                                          key.replace("@", "_"), cameras)})
        ex = out[0]
        for name, r in clips.runs.items():
            s = solve_and_score(clips.scenario, r.obs, work, name, cameras)
            ex_det = next(o for o in out if o["source"] == f"exact@{name}")
            e = np.array(r.errors_px or [np.nan])
            out.append({"source": name, "rows": len(r.obs), "reports": r.reports, "wrong": r.wrong,
                        "found": r.found / max(clips.visible, 1), "ms": r.ms_per_frame, **s,
                        "ratio_t": s["t_mm"] / max(ex["t_mm"], 1e-9),
                        "ratio_r": s["r_deg"] / max(ex["r_deg"], 1e-12),
                        "ratio_same_t": s["t_mm"] / max(ex_det["t_mm"], 1e-9),
                        "med_px": float(np.median(e)), "p95_px": float(np.percentile(e, 95))})
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="room12")
    ap.add_argument("--seeds", default="1", help="tuning seeds, comma-separated")
    ap.add_argument("--held-out", default="2,3", help="held-out seeds, comma-separated ('' for none)")
    ap.add_argument("--modes", default="wand,lit")
    ap.add_argument("--leds", default="red,green")
    ap.add_argument("--clips", type=int, default=10)
    ap.add_argument("--clip-frames", type=int, default=10)
    ap.add_argument("--cameras", default=None, help="only these cameras, comma-separated (default: all)")
    ap.add_argument("--baseline", default=None, help="also run the detector at this git ref, e.g. main")
    a = ap.parse_args()
    cv2.setNumThreads(1)
    detectors: dict[str, tuple[type, type]] = {"det": (DetectorConfig, WandDetector)}
    if a.baseline:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from bench_detector_honest import load_detector_at

        m = load_detector_at(a.baseline)
        detectors = {"ref": (m.DetectorConfig, m.WandDetector), **detectors}
    leds = tuple(a.leds.split(","))
    cameras = a.cameras.split(",") if a.cameras else None
    from camnet.world.scenarios import build_scenario

    cfg = build_scenario(a.scenario, 1).config
    frames = frame_indices(cfg.duration_s, cfg.rate_hz, a.clips, a.clip_frames)
    print(f"{a.scenario}: {len(frames)} frames per camera ({a.clips} clips of {a.clip_frames} at {cfg.rate_hz:g} Hz), "
          f"LEDs {leds[0]}+{leds[1]}")
    print(f"{'set':<8} {'seed':>4} {'mode':<5} {'source':<10} {'rows':>5} {'reports':>7} {'wrong':>7} {'found':>6} "
          f"{'cams':>5} {'t mm':>7} {'r deg':>7} {'fit t mm':>8} {'fit r':>7} {'ratio t':>7} {'ratio r':>7}")
    t_start = time.perf_counter()
    pooled: dict[tuple[str, str], list[dict]] = {}
    sets = [("tuning", a.seeds), ("held-out", a.held_out)]
    for set_name, seeds in sets:
        for seed in [int(s) for s in seeds.split(",") if s.strip()]:
            for mode in a.modes.split(","):
                for r in run_case(a.scenario, seed, mode, leds, frames, detectors, cameras):
                    pooled.setdefault((set_name, r["source"]), []).append(r)
                    wrong = (f"{r['wrong']:3d} {r['wrong'] / max(r['reports'], 1):4.1%}" if "wrong" in r
                             else "")
                    found = f"{r['found']:6.1%}" if "found" in r else ""
                    ratio = (f"{r['ratio_t']:7.2f} {r['ratio_r']:7.2f} {r['ratio_same_t']:6.2f} {r['med_px']:6.3f} "
                             f"{r['p95_px']:6.3f}" if "ratio_t" in r
                             else "")
                    print(f"{set_name:<8} {seed:4d} {mode:<5} {r['source']:<10} {r['rows']:5d} "
                          f"{r.get('reports', ''):>7} {wrong:>7} {found:>6} {r['cameras']:2d}/{r['of']:<2d} "
                          f"{r['t_mm']:7.2f} {r['r_deg']:7.4f} {r['ft_mm']:8.2f} {r['fr_deg']:7.4f} {ratio}",
                          flush=True)
    for (set_name, source), rs in pooled.items():
        if "wrong" not in rs[0]:
            continue
        rep, wrong = sum(r["reports"] for r in rs), sum(r["wrong"] for r in rs)
        print(f"{set_name} {source}: wrong {wrong}/{rep} ({wrong / max(rep, 1):.2%}), "
              f"ratio t median {statistics.median(r['ratio_t'] for r in rs):.2f} max "
              f"{max(r['ratio_t'] for r in rs):.2f}, ratio r median {statistics.median(r['ratio_r'] for r in rs):.2f} "
              f"max {max(r['ratio_r'] for r in rs):.2f}, all cameras in "
              f"{sum(r['cameras'] == r['of'] for r in rs)}/{len(rs)}")
    print(f"total {time.perf_counter() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
