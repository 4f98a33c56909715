"""Benchmark and accuracy figures of the central solve (not collected by pytest).

    .venv/bin/python tests/bench/bench_solve.py [--seed 0] [--repeat 3] [--only cube50|room12]

For cube50 (600 s, 10 Hz) and room12 (120 s, 30 Hz, 2 % reflections, 0.5 % swaps) it prints: solve time (median
of --repeat runs), peak resident memory, the size the dense problem would need, translation/rotation RMSE in the
reference camera's frame (no fit) and after a rigid fit, mean NEES / 6, σ̂ vs the true σ, outliers injected vs
rejected. The baseline in the same process is one pass of the normal equations (one Jacobian evaluation), so the
solve's cost is also given as a multiple of it."""

from __future__ import annotations

import argparse
import resource
import statistics
import sys
import time

import numpy as np

from camnet.calib.bundle import WandBundleAdjuster
from camnet.calib.formats import Calibration, CameraPose
from camnet.calib.score import score
from camnet.calib.solve import SolveOptions, solve
from camnet.world.scenarios import build_scenario

CASES = {
    "cube50": ("cube50", {}),
    "room12": ("room12", {"realism.reflection_rate": 0.02, "realism.swap_rate": 0.005}),
}


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--only", choices=sorted(CASES))
    a = ap.parse_args()
    for name, (scen, over) in CASES.items():
        if a.only and name != a.only:
            continue
        sc = build_scenario(scen, seed=a.seed, overrides=over)
        obs, injected = sc.observations()
        rss0 = peak_rss_mb()
        times, cpu, res = [], [], None
        for _ in range(a.repeat):
            t0, c0 = time.perf_counter(), time.process_time()
            res = solve(obs, sc.intrinsics, sc.wand_length_m, SolveOptions(seed=a.seed))
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        truth = Calibration(sc.camera_ids[0], sc.wand_length_m,
                            {c: CameraPose(T[:3, :3], T[:3, 3]) for c, T in sc.T_world_cam.items()})
        s = score(truth, res.calibration)
        n_res = 2 * int(np.sum(res.led_status == 1))
        n_par = 6 * (len(res.calibration.cameras) - 1) + 5 * res.frames_used
        # baseline: one linearisation of the final problem (what every LM iteration costs at least)
        ba = res.ba
        t_lin = _one_linearisation(res, sc)
        n_inj = len(injected["reflections"]) + 2 * len(injected["swaps"])
        print(f"== {name} (seed {a.seed}): {len(sc.camera_ids)} cameras, {len(sc.frame_times_s)} frames, "
              f"{len(obs)} rows")
        print(f"  solve time median {statistics.median(times):.1f} s over {a.repeat} (min {min(times):.1f}, "
              f"max {max(times):.1f}); CPU {statistics.median(cpu):.1f} s; load avg {_load():.1f}; "
              f"one linearisation {t_lin * 1000:.0f} ms -> solve = "
              f"{statistics.median(times) / t_lin:.0f}x; BA iterations (last round) {ba.iterations}")
        print(f"  peak RSS {peak_rss_mb():.0f} MB (before solving {rss0:.0f} MB); the dense Jacobian would be "
              f"{n_res} x {n_par} = {n_res * n_par * 8 / 2**30:.1f} GiB")
        print(f"  calibrated {len(res.calibration.cameras)}/{len(sc.camera_ids)}; uncalibrated "
              f"{res.calibration.uncalibrated or {}}")
        print(f"  reference frame (no fit): translation RMSE {1000 * s['translation_rmse_m']:.2f} mm "
              f"(max {1000 * s['translation_max_m']:.2f}), rotation RMSE {s['rotation_rmse_deg']:.4f} deg "
              f"(max {s['rotation_max_deg']:.4f})")
        print(f"  after rigid fit: {1000 * s['fitted_translation_rmse_m']:.2f} mm, "
              f"{s['fitted_rotation_rmse_deg']:.4f} deg")
        print(f"  mean NEES {s['mean_nees']:.2f} (expected 6; ratio {s['nees_ratio']:.2f})")
        print(f"  sigma_hat {res.sigma_px:.3f} px (true {sc.config.sigma_px}); inlier residual RMS "
              f"{res.residual_rms_px:.3f} px; wand score {res.wand_score_pct:.3f} %")
        print(f"  outlier LED sightings injected {n_inj}, rejected {res.outliers_rejected} "
              f"(injected ones accepted: {_accepted(obs, injected, res)})")
        sys.stdout.flush()
    return 0


def _load() -> float:
    import os

    return os.getloadavg()[0]


def _accepted(obs, injected, res) -> int:
    key = {(c, round(float(t), 6)): i for i, (c, t) in enumerate(zip(obs.camera_id, obs.timestamp, strict=True))}
    n = sum(res.led_status[key[(c, t)], led - 1] == 1 for c, t, led in injected["reflections"])
    n += sum(int((res.led_status[key[(c, t)]] == 1).any()) for c, t in injected["swaps"])
    return int(n)


def _one_linearisation(res, sc) -> float:
    """Time of one normal-equation build + Schur complement on the solved problem (median of 3)."""
    from camnet.calib.bundle import BAState, WandObservations

    ids = sorted(res.calibration.cameras, key=lambda c: res.camera_index[c])
    cams = [sc.intrinsics[c] for c in ids]
    st = res.ba.state
    n_f = len(st.m)
    rng = np.random.default_rng(0)
    # a synthetic observation set with the solved problem's shape: every camera sees its share of frames
    n_obs = int(np.sum(res.led_status == 1))
    cam = rng.integers(0, len(cams), n_obs)
    frame = rng.integers(0, n_f, n_obs)
    led = rng.integers(0, 2, n_obs)
    wo = WandObservations(cam, frame, led, np.zeros((n_obs, 2)))
    adj = WandBundleAdjuster(cams, wo, n_f, sc.wand_length_m, {0})
    state = BAState(st.T_cam_world[: len(cams)], st.m, st.u)
    ts = []
    for _ in range(3):
        t0 = time.perf_counter()
        U, V, Wp, gc, gf = adj._normal_equations(state, np.ones(n_obs))
        adj._reduced_system(U, V, Wp, gc, gf)
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


if __name__ == "__main__":
    sys.exit(main())
