"""Benchmark: building the shipped scenarios (dominated by the wand trajectory) and rendering observations.

Baseline, measured in the same process: the same kind of trajectory model written the direct way, numpy on (3,)
arrays with so3.exp per 10 ms step (below); the shipped generator's plain-float arithmetic is timed against it.
Run: .venv/bin/python tests/bench/bench_scenario_build.py
"""

from __future__ import annotations

import math
import statistics
import time

import numpy as np

from camnet.geometry import so3
from camnet.world import scenarios


def _baseline_trajectory(cfg, rng):
    dt = 1.0 / scenarios._TRAJ_RATE_HZ
    n = math.ceil(cfg.duration_s * scenarios._TRAJ_RATE_HZ) + 2
    lo, hi = scenarios._wand_box(cfg)
    speed = cfg.wand_speed_mps
    turn_radius = max(0.3, min(1.0, float(np.min(hi - lo)) / 4))
    max_turn = speed / turn_radius * dt
    inner_lo = lo + np.minimum(0.5 * turn_radius, (hi - lo) / 4)
    inner_hi = hi - np.minimum(0.5 * turn_radius, (hi - lo) / 4)
    p = rng.uniform(inner_lo, inner_hi)
    goal = rng.uniform(inner_lo, inner_hi)
    h = goal - p
    h /= np.linalg.norm(h)
    centers = np.empty((n, 3))
    for k in range(n):
        centers[k] = p
        to_goal = goal - p
        dist = np.linalg.norm(to_goal)
        if dist < turn_radius:
            goal = rng.uniform(inner_lo, inner_hi)
            to_goal = goal - p
            dist = np.linalg.norm(to_goal)
        want = to_goal / max(dist, 1e-9)
        ang = math.acos(float(np.clip(np.dot(h, want), -1.0, 1.0)))
        if ang > 1e-9:
            axis = np.cross(h, want)
            if np.linalg.norm(axis) < 1e-9:
                axis = np.cross(h, [0.0, 0.0, 1.0])
            axis /= np.linalg.norm(axis)
            h = so3.exp(axis * min(ang, max_turn)) @ h
        p = np.clip(p + speed * dt * h, lo, hi)
    sigma_w = cfg.wand_turn_rate_rad_s
    w = rng.normal(0, sigma_w, 3)
    R = so3.exp(rng.normal(0, math.pi, 3))
    dirs = np.empty((n, 3))
    for k in range(n):
        dirs[k] = R[:, 0]
        w = w + (-w) * dt + sigma_w * math.sqrt(2 * dt) * rng.normal(0, 1, 3)
        R = so3.exp(w * dt) @ R
    return np.arange(n) * dt, centers, dirs


def _median_s(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    for name in ("cube50", "room12"):
        cfg = scenarios.load_scenario_config(name)
        base = _median_s(lambda cfg=cfg: _baseline_trajectory(cfg, np.random.default_rng([0, 1])), 3)
        new = _median_s(lambda cfg=cfg: scenarios._wand_trajectory(cfg, np.random.default_rng([0, 1])), 3)
        build = _median_s(lambda name=name: scenarios.build_scenario(name, 0), 3)
        sc = scenarios.build_scenario(name, 0)
        obs_s = _median_s(sc.observations, 3)
        print(f"{name}: {cfg.duration_s:.0f} s of wand: trajectory median {new:.3f} s vs baseline "
              f"{base:.3f} s (x{base / new:.1f} faster); build_scenario {build:.3f} s; observations() "
              f"{obs_s:.3f} s ({len(sc.observations()[0])} rows)")


if __name__ == "__main__":
    main()
