"""Benchmark: the cameras' consensus tracker against the centralised Kalman filter on the same pixel measurements
(papers/002's tracking layer), on the paper's three cameras (camnet/world/rooms.py) at fixed wide settings,
a line of neighbours C2 - C1 - C3, one walking target per run, message loss 0 % and 20 %, two walk generators.
Prints the position RMSE of the nodes and of the centralised filter, their ratio (median and worst over seeds),
and the bits each node sends per target per image.

    .venv/bin/python tests/bench/bench_consensus.py [--seeds 16] [--steps 300] [--rounds 10]
"""

from __future__ import annotations

import argparse

import numpy as np

from camnet.sim.track import consensus_against_central
from camnet.tracking.motion import ConstantVelocity
from camnet.tracking.views import PtzSetting
from camnet.world.rooms import ucr3_cameras, wandering_walk, waypoint_walk

NEIGHBOURS = {0: [1, 2], 1: [0], 2: [0]}
SHARE_BITS = 14 * 32  # v (4) and the upper triangle of V (10) as float32


def run(walk, loss: float, seed: int, steps: int, rounds: int, epsilon: float, dt_s: float = 1.0):
    rng = np.random.default_rng(seed)
    truth = walk(rng, steps, dt_s)
    x0 = truth[0] + rng.normal(0.0, 1.0, 4) * [1.0, 1.0, 0.3, 0.3]
    return consensus_against_central(ucr3_cameras(sigma_px=4.0), PtzSetting(0.0, np.radians(-30.0), 600.0),
                                     NEIGHBOURS, truth, x0, np.diag([4.0, 4.0, 1.0, 1.0]),
                                     ConstantVelocity(accel_psd_m2_s3=0.5), rng, rounds, epsilon, loss, dt_s)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=16)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--rounds", type=int, default=10, help="consensus rounds per image")
    ap.add_argument("--epsilon", type=float, default=0.3, help="consensus step (< 1/max degree = 0.5)")
    a = ap.parse_args()
    print(f"3 cameras, line of neighbours, {a.steps} images at 1 image/s, {a.rounds} rounds of ε = {a.epsilon}, "
          f"{a.seeds} seeds; each node sends {a.rounds * SHARE_BITS} bits per target per image")
    for name, walk in (("waypoints", waypoint_walk), ("wandering", wandering_walk)):
        for loss in (0.0, 0.2):
            r = np.array([run(walk, loss, s, a.steps, a.rounds, a.epsilon) for s in range(a.seeds)])
            ratio = r[:, 0] / r[:, 1]
            print(f"{name:9s} loss {loss:3.0%}: nodes {np.median(r[:, 0]):.3f} m, central {np.median(r[:, 1]):.3f} m "
                  f"(medians); ratio median {np.median(ratio):.3f}, worst {ratio.max():.3f}; "
                  f"each camera sees the target in {np.mean(r[:, 2]):.0%} of the images (mean)", flush=True)


if __name__ == "__main__":
    main()
