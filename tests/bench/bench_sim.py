"""Benchmark: the simulated network at scale. cube50, cube200 and cube500 (cube50 scaled at equal camera density)
with the p2p default, on 1 and more worker processes: wall time, steps (wand frames) per second, bits, accuracy,
memory, and the ratios against cube50 and against one worker, measured in the same process. The runs with more
workers must give the same figures but the wall time (the simulator's results do not depend on them).

    .venv/bin/python tests/bench/bench_sim.py --scenarios cube50,cube200,cube500 --workers 1,2 [--duration-s 600]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from camnet.sim.network import RunOptions, dataset_from_scenario, run_network
from camnet.transport.memory import load_radio_config


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenarios", default="cube50,cube200,cube500")
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--approach", default="p2p")
    ap.add_argument("--duration-s", type=float, default=None, help="wand data per run (default: the scenario's)")
    ap.add_argument("--json", type=Path, help="also write the rows here")
    args = ap.parse_args()
    radio = load_radio_config()
    rows = []
    for name in args.scenarios.split(","):
        t = time.perf_counter()
        ds = dataset_from_scenario(name, 0, None if args.duration_s is None else {"wand.duration_s": args.duration_s})
        build_s = time.perf_counter() - t
        for w in (int(x) for x in args.workers.split(",")):
            r = run_network(ds, RunOptions(approach=args.approach, radio=radio, workers=w))
            s = r.summary
            row = {"scenario": name, "cameras": s["cameras"], "workers": w, "wall_s": s["wall_s"],
                   "steps_per_s": s["steps_per_s"], "frames": s["frames"], "events": s["events"],
                   "bits_received": s["bits_received"], "bits_received_per_node": s["bits_received_per_node"],
                   "calibrated": s["cameras_calibrated"], "translation_rmse_m": s.get("translation_rmse_m"),
                   "rotation_rmse_deg": s.get("rotation_rmse_deg"), "max_memory_bytes": s["max_peak_memory_bytes"],
                   "build_s": build_s}
            rows.append(row)
            print(f"{name:8s} {row['cameras']:4d} cameras, {w} worker(s): wall {row['wall_s']:7.1f} s, "
                  f"{row['steps_per_s']:6.1f} steps/s, {row['calibrated']}/{row['cameras']} calibrated, "
                  f"{(row['translation_rmse_m'] or float('nan')) * 1e3:6.2f} mm / "
                  f"{row['rotation_rmse_deg'] or float('nan'):.4f}°, bits received per node "
                  f"{row['bits_received_per_node'] / 1e6:6.2f} Mbit, max memory "
                  f"{row['max_memory_bytes'] / 1024:.0f} KiB",
                  flush=True)
    base = {r["workers"]: r for r in rows if r["scenario"] == rows[0]["scenario"]}
    print(f"\nratios against {rows[0]['scenario']} (same workers, same process) and against 1 worker:")
    for r in rows:
        b = base.get(r["workers"])
        one = next(x for x in rows if x["scenario"] == r["scenario"] and x["workers"] == min(base))
        per_cam = r["wall_s"] / b["wall_s"] * b["cameras"] / r["cameras"]
        print(f"{r['scenario']:8s} x{r['cameras'] / b['cameras']:.0f} cameras, {r['workers']} worker(s): wall "
              f"x{r['wall_s'] / b['wall_s']:.2f} (per camera x{per_cam:.2f}), "
              f"bits received per node x{r['bits_received_per_node'] / b['bits_received_per_node']:.2f}; "
              f"speed-up over 1 worker x{one['wall_s'] / r['wall_s']:.2f}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
