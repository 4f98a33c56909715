"""Benchmark: the data each wand path gives an online calibration, for cube50 and the scenarios that differ from
it only in the wand's path or frame rate (same cameras seed for seed).

Per scenario, from its noisy observations; a camera "sees" the wand in a frame when its row has both LEDs, the
observation a two-view fit or a bundle adjustment uses: rows (all, one LED or two); frames seen by ≥ 2 cameras;
mean cameras per frame (over frames seen by ≥ 1); frames shared per pair of radio neighbours (camera centres
within 10 m) that share any: quartiles over those pairs, and how many pairs share any / are neighbours; each
camera's longest stretch without the wand (median and max over cameras, s; a camera that never sees it counts
the whole recording); the fraction of time the wand's centre moves slower than 0.2 m/s (positions at 100 Hz).

Run: .venv/bin/python tests/bench/bench_wand_paths.py [SEED ...]   (default seed 0; ~5 s per scenario)
"""

from __future__ import annotations

import sys
import time

import numpy as np

from camnet.world.scenarios import build_scenario

SCENARIOS = ("cube50", "cube50-dense", "cube50-waypoints", "cube50-sweeps", "cube50-regions")
RADIO_RANGE_M = 10.0
SLOW_MPS = 0.2
SPEED_RATE_HZ = 100.0


def wand_path_stats(name: str, seed: int) -> dict[str, float]:
    sc = build_scenario(name, seed)
    cfg = sc.config
    obs, _ = sc.observations()
    ids = sc.camera_ids
    cam_index = {cid: i for i, cid in enumerate(ids)}
    both = ~np.isnan(obs.uv1[:, 0]) & ~np.isnan(obs.uv2[:, 0])
    cam = np.array([cam_index[c] for c in obs.camera_id[both]])
    frame = np.rint(obs.timestamp[both] * cfg.rate_hz).astype(int)
    seen = np.zeros((len(ids), cfg.frame_count), dtype=bool)  # camera x frame: both LEDs reported
    seen[cam, frame] = True
    per_frame = seen.sum(axis=0)

    shared = seen.astype(np.int32) @ seen.T.astype(np.int32)
    centres_m = np.array([sc.T_world_cam[c][:3, 3] for c in ids])
    dist_m = np.linalg.norm(centres_m[:, None] - centres_m[None], axis=2)
    i, j = np.triu_indices(len(ids), k=1)
    neighbours = dist_m[i, j] <= RADIO_RANGE_M
    pair_frames = shared[i[neighbours], j[neighbours]]
    q25, q50, q75 = np.percentile(pair_frames[pair_frames > 0], [25, 50, 75])

    # longest run of frames without a row: the largest gap between seen frames, the recording's ends included
    padded = np.ones((len(ids), cfg.frame_count + 2), dtype=bool)
    padded[:, 1:-1] = seen
    absence_s = np.array([np.diff(np.flatnonzero(row)).max() - 1 for row in padded]) / cfg.rate_hz

    t_s = np.arange(0.0, cfg.duration_s, 1.0 / SPEED_RATE_HZ)
    P1, P2 = sc.wand_at(t_s)
    centre_m = 0.5 * (P1 + P2)
    speed_mps = np.linalg.norm(np.diff(centre_m, axis=0), axis=1) * SPEED_RATE_HZ
    return {"rows": len(obs), "frames_2": int((per_frame >= 2).sum()), "frames": cfg.frame_count,
            "cams_per_frame": float(per_frame[per_frame > 0].mean()), "pairs": int(neighbours.sum()),
            "pairs_sharing": int((pair_frames > 0).sum()),
            "shared_q25": q25, "shared_med": q50, "shared_q75": q75,
            "absence_med_s": float(np.median(absence_s)), "absence_max_s": float(absence_s.max()),
            "slow_frac": float(np.mean(speed_mps < SLOW_MPS))}


def main() -> None:
    seeds = [int(a) for a in sys.argv[1:]] or [0]
    print(f"{'scenario':17s} {'seed':>4s} {'rows':>7s} {'frames>=2/all':>13s} {'cams/fr':>7s} "
          f"{'shared q25/med/q75 (pairs)':>29s} {'absent med/max s':>16s} {'<0.2m/s':>7s} {'time':>5s}")
    for seed in seeds:
        for name in SCENARIOS:
            t0 = time.perf_counter()
            s = wand_path_stats(name, seed)
            shared = (f"{s['shared_q25']:.0f}/{s['shared_med']:.0f}/{s['shared_q75']:.0f} "
                      f"({s['pairs_sharing']}/{s['pairs']})")
            print(f"{name:17s} {seed:4d} {s['rows']:7d} {s['frames_2']:6d}/{s['frames']:<6d} "
                  f"{s['cams_per_frame']:7.2f} {shared:>29s} "
                  f"{s['absence_med_s']:7.1f}/{s['absence_max_s']:<8.1f} {s['slow_frac']:7.3f} "
                  f"{time.perf_counter() - t0:4.1f}s")


if __name__ == "__main__":
    main()
