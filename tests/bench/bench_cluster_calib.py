"""Cluster-based calibration against peer-to-peer and distributed offline on the same trajectory and radio,
measured in the same process: accuracy, cameras calibrated, bits received (data / protocol), memory per node,
and two wands against one (time to calibrate). Prints figures and ratios; not a pass/fail test.

    .venv/bin/python tests/bench/bench_cluster_calib.py --scenario cube50 --duration-s 600
    .venv/bin/python tests/bench/bench_cluster_calib.py --scenario tiny8 --duration-s 120 --range-m 6

Two wands: the scenario with `wand.count = 2` (same cameras, same first wand) against itself with one wand.
"""

from __future__ import annotations

import argparse
import math
import time

from camnet.sim.network import RunOptions, dataset_from_scenario, run_network
from camnet.transport.memory import load_radio_config


def first_time(res, n: int) -> float:
    return next((r["t_s"] for r in res.timeline if r["cameras_calibrated"] >= n), math.inf)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="cube50")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration-s", type=float, default=None, help="override the wand duration (s)")
    ap.add_argument("--range-m", type=float, default=None, help="radio range (default configs/radio.toml)")
    ap.add_argument("--approaches", default="p2p,offline,cluster,cluster-faithful")
    ap.add_argument("--two-wands", action="store_true", help="also run the cluster approach with two wands")
    args = ap.parse_args()

    over = {} if args.duration_s is None else {"wand.duration_s": args.duration_s}
    radio = load_radio_config().with_overrides(range_m=args.range_m)
    ds = dataset_from_scenario(args.scenario, args.seed, over)
    res = {}
    for a in args.approaches.split(","):
        t0 = time.perf_counter()
        res[a] = run_network(ds, RunOptions(approach=a, radio=radio, seed=args.seed))
        print(f"{a:17s} ran in {time.perf_counter() - t0:6.1f} s wall")
    print(f"\n{'approach':17s} {'calib':>6s} {'t RMSE mm':>9s} {'R RMSE deg':>10s} {'bits recv':>11s} "
          f"{'of which protocol':>17s} {'max mem KiB':>11s}")
    for a, r in res.items():
        s = r.summary
        t_mm = 1000 * s.get("translation_rmse_m", math.nan)
        print(f"{a:17s} {s['cameras_calibrated']:>3d}/{s['cameras']:<2d} {t_mm:9.1f} "
              f"{s.get('rotation_rmse_deg', math.nan):10.3f} {s['bits_received']:11d} "
              f"{s['bits_received_protocol']:17d} {s['max_peak_memory_bytes'] / 1024:11.1f}")
    if "p2p" in res:
        p = res["p2p"].summary
        for a in ("cluster", "cluster-faithful"):
            if a not in res:
                continue
            c = res[a].summary
            print(f"{a}: translation RMSE / p2p = {c['translation_rmse_m'] / p['translation_rmse_m']:.2f} "
                  f"(target ≤ 1.3), rotation RMSE / p2p = {c['rotation_rmse_deg'] / p['rotation_rmse_deg']:.2f} "
                  f"(≤ 1.3), bits received / p2p = {c['bits_received'] / p['bits_received']:.3f} (≤ 0.40)")
    if "offline" in res:
        o = res["offline"].summary
        for a in ("cluster", "cluster-faithful"):
            if a in res:
                ratio = res[a].summary["max_peak_memory_bytes"] / o["max_peak_memory_bytes"]
                print(f"{a}: max memory per node / distributed offline = {ratio:.3f} (target ≤ 0.5)")
    if args.two_wands:
        one = res.get("cluster") or run_network(ds, RunOptions(approach="cluster", radio=radio, seed=args.seed))
        ds2 = dataset_from_scenario(args.scenario, args.seed, {**over, "wand.count": 2})
        two = run_network(ds2, RunOptions(approach="cluster", radio=radio, seed=args.seed))
        n1 = one.summary["cameras_calibrated"]
        print(f"\ntwo wands: {two.summary['cameras_calibrated']} cameras calibrated (one wand: {n1}); "
              f"t RMSE {1000 * two.summary['translation_rmse_m']:.1f} mm")
        for frac in (0.5, 0.8, 0.9, 1.0):
            n = max(2, math.ceil(frac * n1))
            t1, t2 = first_time(one, n), first_time(two, n)
            print(f"  time to {n:2d} cameras: one wand {t1:6.0f} s, two wands {t2:6.0f} s, ratio {t2 / t1:.2f}")


if __name__ == "__main__":
    main()
