"""Benchmark of the simulated network: steps (wand frames) per second and bits, for cube50 and the 500-camera
cube500 (cube50 scaled at equal camera density), p2p and centralized, over the same number of steps.

Not collected by pytest. Prints medians over repeats and ratios against cube50 measured in the same process.

    .venv/bin/python tests/bench/bench_sim.py --steps 300 --repeats 3
"""

from __future__ import annotations

import argparse
import statistics
import time

from camnet.sim.network import RunOptions, dataset_from_scenario, run_network
from camnet.transport.memory import load_radio_config


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--scenarios", default="cube50,cube500")
    ap.add_argument("--approaches", default="p2p,centralized")
    args = ap.parse_args()
    radio = load_radio_config()
    duration = args.steps / 10.0 + 1.0
    rows = []
    for name in args.scenarios.split(","):
        t = time.perf_counter()
        ds = dataset_from_scenario(name, 0, {"wand.duration_s": duration})
        build_s = time.perf_counter() - t
        for a in args.approaches.split(","):
            rates, summaries = [], []
            for rep in range(args.repeats):
                r = run_network(ds, RunOptions(approach=a, radio=radio, steps=args.steps, settle_s=5.0, seed=rep))
                rates.append(r.summary["steps_per_s"])
                summaries.append(r.summary)
            s = summaries[0]
            rows.append((name, a, len(ds.camera_ids), statistics.median(rates), s))
            print(f"{name:8s} {a:12s} cameras {len(ds.camera_ids):4d}  steps/s median {statistics.median(rates):8.1f} "
                  f"(n={args.repeats}, min {min(rates):.1f}, max {max(rates):.1f})  bits sent/node "
                  f"{s['bits_sent_per_node']:10.0f}  recv/node {s['bits_received_per_node']:11.0f}  "
                  f"diameter {s['radio']['radio_diameter_hops']} hops  (scenario build {build_s:.1f} s)", flush=True)
    base = {a: (n, rate, s) for name, a, n, rate, s in rows if name == "cube50"}
    print("\nratios against cube50 (same process, same steps):")
    for name, a, n, rate, s in rows:
        if name == "cube50" or a not in base:
            continue
        n0, rate0, s0 = base[a]
        print(f"{name:8s} {a:12s} cameras x{n / n0:.1f}: time per step x{rate0 / rate:.1f}, total bits sent "
              f"x{s['bits_sent'] / s0['bits_sent']:.1f}, received x{s['bits_received'] / s0['bits_received']:.1f}, "
              f"bits sent per node x{s['bits_sent_per_node'] / s0['bits_sent_per_node']:.2f}")


if __name__ == "__main__":
    main()
