"""Focal lengths from the wand: the central solve started from focal lengths off by ±E % against the solve
with the true intrinsics, on the same observations (not collected by pytest).

    OMP_NUM_THREADS=1 .venv/bin/python tests/bench/bench_focal_from_wand.py --scenario cube50 --seeds 0-1
    OMP_NUM_THREADS=1 .venv/bin/python tests/bench/bench_focal_from_wand.py --scenario cube50 --seeds 2-5
    OMP_NUM_THREADS=1 .venv/bin/python tests/bench/bench_focal_from_wand.py --scenario room12 --seeds 0-3
    OMP_NUM_THREADS=1 .venv/bin/python tests/bench/bench_focal_from_wand.py --frames-study --scenario tiny8 \
        --seeds 0-3 --durations 6,10,16,24,40
    OMP_NUM_THREADS=1 .venv/bin/python tests/bench/bench_focal_from_wand.py --same-optimum --scenario room12 --seeds 1
    OMP_NUM_THREADS=1 .venv/bin/python tests/bench/bench_focal_from_wand.py --scenario cube50 --seeds 2 \
        --no-focal-search

Every camera's focal length (with `--unknown-fraction F`, a share F of the cameras', the others given their true
intrinsics) starts exactly ±E % off (`camnet.world.scenarios.focal_guesses`: the sign per camera from the seed;
`--error-pct`, default 20) and is estimated (`SolveOptions.estimate`); `--also principal_point,k1` estimates those
too, from the true values. A camera whose focal length the wand does not determine (`leave_out_undetermined`) is
left out of both solves and listed. `--no-focal-search`: the tree at the starting focal lengths
(`SolveOptions.focal_search`). Per seed it prints the focal error (% of the true focal length: median
and max over the calibrated cameras), the translation and rotation RMSE in the reference camera's frame (no fit,
as `camnet calibrate score`) with the true intrinsics and with the estimated ones, and their ratio; the same after a
rigid fit; the ratio the covariances predict (RMS over cameras of σ position, estimated / known); the largest
|error| / σ of a focal length; and the solve times. Then the median and max of each over the seeds.

`--frames-study`: how many frames determine a focal length (and with `--also`, the principal point and k1). The
scenario cut to each of `--durations` (s), every camera estimating from the ±E % start with no frame minimum (a
camera without the links the solve asks for is left out); per
camera the frames it sees both LEDs in with another camera and its σ_f / f. Printed: per bin of frames, the cameras,
the median σ_f / f and |error| / f, and the share with σ_f / f ≤ 0.5 % (and the other parameters' median σ).

`--same-optimum`: whether the solve from ±E % reaches the optimum the data define: the focal lengths estimated from
the ±E % start and from the true values, with σ given (the scenario's) and with σ estimated; per pair of starts the
largest difference over cameras of the centre (mm) and of the focal length (px), and each start's translation RMSE.
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import time

import numpy as np

from camnet.calib.formats import Calibration, CameraPose
from camnet.calib.score import score
from camnet.calib.solve import SolveOptions, solve
from camnet.errors import CamnetError
from camnet.world.scenarios import build_scenario, focal_guesses


def seeds_arg(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b or a) + 1))
    return out


def rms_sigma_position(cal: Calibration) -> float:
    s = np.array([p.extra["sigma_position_m"] for cid, p in cal.cameras.items() if cid != cal.reference_camera])
    return float(np.sqrt(np.mean(s**2)))


def focal_axis_correlation(res, d: int) -> float:
    """Median over the cameras whose pose and focal length are free of |corr(f, ρ_z)|: the focal length against
    the shift of the world along the camera's optical axis (the left perturbation's ρ is in the camera frame),
    from the final adjustment's inverse reduced camera matrix (blocks of d: the pose's 6, then f)."""
    S_inv = res.ba.S_inv
    out = []
    for i in range(S_inv.shape[0] // d):
        blk = S_inv[d * i:d * i + d, d * i:d * i + d]
        if blk[2, 2] == 1.0 and not np.any(blk[2, [0, 1, 3, 4, 5, 6]]):  # pose held (the reference): unit diagonal
            continue
        if blk[6, 6] == 1.0 and not np.any(blk[6, :6]):  # focal length known (held): unit diagonal
            continue
        out.append(abs(blk[2, 6]) / np.sqrt(blk[2, 2] * blk[6, 6]))
    return float(np.median(out))


def run(scenario: str, seed: int, error_rel: float, also: tuple[str, ...], fraction: float = 1.0,
        focal_search: bool = True) -> dict:
    sc = build_scenario(scenario, seed=seed)
    obs, _ = sc.observations()
    truth = Calibration(sc.camera_ids[0], sc.wand_length_m,
                        {c: CameraPose(T[:3, :3], T[:3, 3]) for c, T in sc.T_world_cam.items()})
    n_unknown = round(fraction * len(sc.camera_ids))
    unknown = sorted(np.random.default_rng([seed, 4]).permutation(sc.camera_ids)[:n_unknown].tolist())
    guess = {**sc.intrinsics, **{c: g for c, g in focal_guesses(sc.intrinsics, error_rel, seed).items()
                                 if c in unknown}}
    estimate = {cid: ("focal", *also) for cid in unknown}
    t0 = time.perf_counter()
    est = solve(obs, guess, sc.wand_length_m, SolveOptions(seed=seed, estimate=estimate,
                                                            leave_out_undetermined=True, focal_search=focal_search))
    t_est = time.perf_counter() - t0
    # a camera the wand cannot determine the focal length of is left out of both solves
    left_out = sorted(c for c, why in (est.calibration.uncalibrated or {}).items() if why.startswith("left out"))
    obs_known = obs.subset(~np.isin(obs.camera_id, left_out))
    t0 = time.perf_counter()
    known = solve(obs_known, sc.intrinsics, sc.wand_length_m, SolveOptions(seed=seed))
    t_known = time.perf_counter() - t0
    s_k, s_e = score(truth, known.calibration), score(truth, est.calibration)
    scored = [c for c in est.calibration.cameras if c in estimate]
    f_err = np.array([100 * abs(est.intrinsics[c].fx / sc.intrinsics[c].fx - 1) for c in scored])
    z = [abs(est.intrinsics[c].fx - sc.intrinsics[c].fx) / est.per_camera[c].intrinsics["sigma_fx_px"]
         for c in scored]
    out = {"seed": seed, "cams": f"{len(est.calibration.cameras)}/{len(known.calibration.cameras)}",
           "f_med": float(np.median(f_err)), "f_max": float(f_err.max()), "z_max": float(max(z)),
           "t_k": 1000 * s_k["translation_rmse_m"], "t_e": 1000 * s_e["translation_rmse_m"],
           "r_k": s_k["rotation_rmse_deg"], "r_e": s_e["rotation_rmse_deg"],
           "ft_k": 1000 * s_k["fitted_translation_rmse_m"], "ft_e": 1000 * s_e["fitted_translation_rmse_m"],
           "fr_k": s_k["fitted_rotation_rmse_deg"], "fr_e": s_e["fitted_rotation_rmse_deg"],
           "pred": rms_sigma_position(est.calibration) / rms_sigma_position(known.calibration),
           "time_k": t_known, "time_e": t_est, "left_out": left_out, "corr": focal_axis_correlation(
               est, 7 + 2 * ("principal_point" in also) + ("k1" in also))}
    for c in also:
        if c == "principal_point":
            out["pp_max_px"] = max(float(np.hypot(est.intrinsics[k].cx - sc.intrinsics[k].cx,
                                                  est.intrinsics[k].cy - sc.intrinsics[k].cy))
                                   for k in scored)
        if c == "k1":
            out["k1_max"] = max(abs(est.intrinsics[k].dist[0] - sc.intrinsics[k].dist[0]) for k in scored)
    out["t_ratio"], out["r_ratio"] = out["t_e"] / out["t_k"], out["r_e"] / out["r_k"]
    out["ft_ratio"], out["fr_ratio"] = out["ft_e"] / out["ft_k"], out["fr_e"] / out["fr_k"]
    return out


def frames_study(scenario: str, seeds: list[int], durations: list[float], error_rel: float,
                 also: tuple[str, ...]) -> None:
    bins = [0, 10, 20, 30, 50, 100, 200, 10**9]
    rows = []  # (frames, σ_f/f, |err|/f, σ_cx, σ_k1)
    for seed in seeds:
        for dur in durations:
            sc = build_scenario(scenario, seed=seed, overrides={"wand.duration_s": dur})
            obs, _ = sc.observations()
            estimate = {cid: ("focal", *also) for cid in sc.camera_ids}
            opts = SolveOptions(seed=seed, estimate=estimate, min_intrinsics_frames={k: 0 for k in estimate["0"]},
                                max_focal_sigma_rel=float("inf"), leave_out_undetermined=True)
            try:
                res = solve(obs, focal_guesses(sc.intrinsics, error_rel, seed), sc.wand_length_m, opts)
            except CamnetError as e:  # a cut too short to solve at all is reported and skipped
                print(f"  seed {seed}, {dur:g} s: {type(e).__name__}: {str(e)[:100]}")
                continue
            for cid in res.calibration.cameras:
                r = res.per_camera[cid].intrinsics
                rows.append((r["frames"], r["sigma_fx_px"] / r["fx_px"],
                             abs(r["fx_px"] - sc.intrinsics[cid].fx) / sc.intrinsics[cid].fx,
                             r.get("sigma_cx_px", np.nan), r.get("sigma_k1", np.nan)))
    print(f"== {scenario}, seeds {seeds}, durations {durations} s: focal ± {100 * error_rel:g} % start"
          + (f", with {', '.join(also)}" if also else ""))
    print(f"{'frames':>11} {'cameras':>7} {'σf/f % med':>10} {'|err|/f % med':>13} {'σf/f ≤ 0.5 %':>12}"
          + (f" {'σ cx px med':>11} {'σ k1 med':>9}" if also else ""))
    a = np.array(rows)
    for lo, hi in itertools.pairwise(bins):
        sel = (a[:, 0] >= lo) & (a[:, 0] < hi)
        if not sel.any():
            continue
        b = a[sel]
        label = f"{lo}-{hi - 1}" if hi < 10**9 else f"≥ {lo}"
        print(f"{label:>11} {int(sel.sum()):7d} {100 * np.median(b[:, 1]):10.3f} {100 * np.median(b[:, 2]):13.3f} "
              f"{100 * np.mean(b[:, 1] <= 0.005):11.0f}%"
              + (f" {np.nanmedian(b[:, 3]):11.2f} {np.nanmedian(b[:, 4]):9.4f}" if also else ""))


def same_optimum(scenario: str, seeds: list[int], error_rel: float) -> None:
    for seed in seeds:
        sc = build_scenario(scenario, seed=seed)
        obs, _ = sc.observations()
        truth = Calibration(sc.camera_ids[0], sc.wand_length_m,
                            {c: CameraPose(T[:3, :3], T[:3, 3]) for c, T in sc.T_world_cam.items()})
        estimate = {cid: ("focal",) for cid in sc.camera_ids}
        for sigma in (sc.config.sigma_px, None):
            res = [solve(obs, start, sc.wand_length_m, SolveOptions(seed=seed, estimate=estimate, sigma_px=sigma,
                                                                    leave_out_undetermined=True))
                   for start in (focal_guesses(sc.intrinsics, error_rel, seed), sc.intrinsics)]
            a, b = (r.calibration.cameras for r in res)
            common = [c for c in a if c in b]
            dc = max(np.linalg.norm(a[c].t_world_camera - b[c].t_world_camera) for c in common)
            df = max(abs(res[0].intrinsics[c].fx - res[1].intrinsics[c].fx) for c in common)
            t = [1000 * score(truth, r.calibration)["translation_rmse_m"] for r in res]
            print(f"{scenario} seed {seed}, σ {'given ' + str(sigma) if sigma else 'estimated'}: from ±"
                  f"{100 * error_rel:g} % and from the truth, centres differ by ≤ {1000 * dc:.2e} mm, focal lengths "
                  f"by ≤ {df:.2e} px; translation RMSE {t[0]:.4f} and {t[1]:.4f} mm; σ̂ {res[0].sigma_px:.4f} and "
                  f"{res[1].sigma_px:.4f} px", flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="cube50")
    ap.add_argument("--seeds", type=seeds_arg, default=seeds_arg("2-5"))
    ap.add_argument("--error-pct", type=float, default=20.0)
    ap.add_argument("--also", default="", help="comma-separated: principal_point, k1")
    ap.add_argument("--unknown-fraction", type=float, default=1.0,
                    help="share of the cameras whose focal length is unknown (chosen by default_rng([seed, 4]))")
    ap.add_argument("--frames-study", action="store_true")
    ap.add_argument("--same-optimum", action="store_true")
    ap.add_argument("--no-focal-search", action="store_true")
    ap.add_argument("--durations", default="6,10,16,24,40")
    a = ap.parse_args()
    also = tuple(x for x in a.also.split(",") if x)
    if a.same_optimum:
        same_optimum(a.scenario, a.seeds, a.error_pct / 100)
        return 0
    if a.frames_study:
        frames_study(a.scenario, a.seeds, [float(x) for x in a.durations.split(",")], a.error_pct / 100, also)
        return 0
    which = "every focal length" if a.unknown_fraction >= 1 else f"{100 * a.unknown_fraction:g} % of the focal lengths"
    print(f"== {a.scenario}, seeds {a.seeds}: {which} started ±{a.error_pct:g} % off, estimated"
          + (f" with {', '.join(also)}" if also else ""))
    print(f"{'seed':>4} {'cams':>6} {'f err % med':>11} {'max':>6} {'|e|/σ max':>9} | {'t mm known':>10} {'est':>7} "
          f"{'ratio':>5} | {'R° known':>8} {'est':>7} {'ratio':>5} | {'fit t':>5} {'fit R':>5} | {'σ pred':>6} | "
          f"{'time s':>11} {'corr f,z':>8}  left out" + ("  extra" if also else ""))
    rows = []
    for seed in a.seeds:
        r = run(a.scenario, seed, a.error_pct / 100, also, a.unknown_fraction, not a.no_focal_search)
        rows.append(r)
        extra = "".join(f"  {k} {r[k]:.4g}" for k in ("pp_max_px", "k1_max") if k in r)
        print(f"{seed:4d} {r['cams']:>6} {r['f_med']:11.4f} {r['f_max']:6.3f} {r['z_max']:9.2f} | {r['t_k']:10.3f} "
              f"{r['t_e']:7.3f} {r['t_ratio']:5.2f} | {r['r_k']:8.5f} {r['r_e']:7.5f} {r['r_ratio']:5.2f} | "
              f"{r['ft_ratio']:5.2f} {r['fr_ratio']:5.2f} | {r['pred']:6.2f} | {r['time_k']:5.1f} {r['time_e']:5.1f} "
              f"{r['corr']:8.3f}  {','.join(r['left_out']) or '-'}" + extra, flush=True)
    keys = ["f_med", "f_max", "t_ratio", "r_ratio", "ft_ratio", "fr_ratio", "pred", "corr"]
    print("over seeds: " + "; ".join(f"{k} median {statistics.median(r[k] for r in rows):.3f} max "
                                     f"{max(r[k] for r in rows):.3f}" for k in keys))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
