"""Benchmark: the tracking cycle's compute against the time the paper's timeline gives it (papers/002, Fig. 2).

Per image the busiest tracker brain's wall time (its consensus rounds and its turns, `camnet sim track`'s
`compute_s`), for the paper's three cameras with five walkers and for ten cameras with twenty (rooms ucr3 and
hall10), beside the optimisation interval the turns have (`plan_s`, half of the 1 s period) in the same process;
the medians and maxima over the images, the turns per image and how the targets were tracked.

    .venv/bin/python tests/bench/bench_track_cycle.py [--steps 40] [--seed 0]
"""

from __future__ import annotations

import argparse
import time

from camnet.sim.track import TrackOptions, run_tracking

CASES = (("ucr3", 5), ("hall10", 20))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    for room, targets in CASES:
        opts = TrackOptions(control="cooperative", room=room, targets=targets, steps=a.steps, seed=a.seed)
        t0 = time.perf_counter()
        s = run_tracking(opts).summary
        wall = time.perf_counter() - t0
        print(f"{room}: {targets} targets, {a.steps} images in {wall:.0f} s: busiest node's compute per image "
              f"median {s['compute_s_median'] * 1e3:.0f} ms, max {s['compute_s_max'] * 1e3:.0f} ms "
              f"({s['compute_s_median'] / opts.plan_s:.2f}x / {s['compute_s_max'] / opts.plan_s:.2f}x the "
              f"{opts.plan_s:.1f} s the turns have), {s['turns_per_image']:.1f} turns per image; RMSE "
              f"{s['rmse_m']:.2f} m, every target tracked in {s['all_tracked_fraction']:.0%} of the images",
              flush=True)


if __name__ == "__main__":
    main()
