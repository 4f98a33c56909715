"""Benchmark: the tracking cycle's compute against the time the paper's timeline gives it (papers/002, Fig. 2).

The paper's three cameras with five walkers and ten cameras with twenty (rooms ucr3 and hall10), with the nodes'
compute taking simulated time (`TrackOptions.compute_time`: each handler's processor time advances its node's
clock, and the brain's clock ends a turn's search by the image's deadline). Per image: the busiest tracker
brain's compute (its consensus rounds and its turns) and when the image's last turn ended after the capture,
both beside the optimisation interval the turns have (`plan_s`, half of the 1 s period; the turns of an image
run one after another, so the second is the one the deadline bounds); the medians and maxima over the images,
the turns per image, the turns the deadline cut short, and how the targets were tracked. `--no-compute-time`
runs the same with turns that take no simulated time (`max_turns` bounds them), for the tracking they give
unhurried.

    .venv/bin/python tests/bench/bench_track_cycle.py [--steps 40] [--seed 0] [--no-compute-time]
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
    ap.add_argument("--no-compute-time", action="store_true", help="turns take no simulated time")
    a = ap.parse_args()
    for room, targets in CASES:
        opts = TrackOptions(control="cooperative", room=room, targets=targets, steps=a.steps, seed=a.seed,
                            compute_time=not a.no_compute_time)
        t0 = time.perf_counter()
        s = run_tracking(opts).summary
        wall = time.perf_counter() - t0
        ends = ("" if s["turns_end_s_median"] is None else
                f"the image's last turn ended median {s['turns_end_s_median'] * 1e3:.1f} ms, max "
                f"{s['turns_end_s_max'] * 1e3:.1f} ms after the capture "
                f"({s['turns_end_s_max'] / opts.plan_s:.2f}x the {opts.plan_s:.1f} s the turns have), "
                f"{s['counters'].get('turns_cut_at_deadline', 0)} turns cut at the deadline; ")
        print(f"{room}: {targets} targets, {a.steps} images in {wall:.0f} s: busiest node's compute per image "
              f"median {s['compute_s_median'] * 1e3:.0f} ms, max {s['compute_s_max'] * 1e3:.0f} ms; {ends}"
              f"{s['turns_per_image']:.1f} turns per image; RMSE {s['rmse_m']:.2f} m, worst target "
              f"{s['worst_target_rmse_m']:.2f} m, every target tracked in {s['all_tracked_fraction']:.0%} of the "
              f"images", flush=True)


if __name__ == "__main__":
    main()
