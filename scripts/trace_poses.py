#!/usr/bin/env python
"""Run an online approach on a scenario and say where its error comes from: each edge and each pose against the
ground truth, the worst poses with the pose-graph candidates their neighbours give (camnet/sim/diagnose.py).

    .venv/bin/python scripts/trace_poses.py --scenario cube200 --duration-s 300
    .venv/bin/python scripts/trace_poses.py --scenario cube50 --node-param factors.enabled=false --worst 5
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from camnet.cli_sim import _node_params, _radio
from camnet.sim.diagnose import diagnose, report
from camnet.sim.network import RunOptions, dataset_from_scenario, run_network


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="cube50")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--approach", default="p2p", choices=("p2p", "cluster"))
    ap.add_argument("--duration-s", type=float, help="override the scenario's wand duration")
    ap.add_argument("--range-m", type=float, help="radio range (default: configs/radio.toml)")
    ap.add_argument("--node-param", action="append", default=[], help="KEY=VALUE, as in camnet sim run")
    ap.add_argument("--worst", type=int, default=10, help="edges and poses listed")
    a = ap.parse_args(argv)
    overrides = {} if a.duration_s is None else {"wand.duration_s": a.duration_s}
    ds = dataset_from_scenario(a.scenario, a.seed, overrides)
    radio = _radio(None, a.range_m, None, None, None)
    opts = RunOptions(approach=a.approach, radio=radio, node=_node_params(a.node_param, [a.approach]), seed=a.seed)
    r = run_network(ds, opts)
    s = r.summary
    print(f"{ds.name} {a.approach}: {s['cameras_calibrated']}/{len(r.ids)} calibrated, "
          f"{1e3 * (s.get('translation_rmse_m') or np.nan):.2f} mm, {s.get('rotation_rmse_deg') or np.nan:.4f}°")
    truth = {i: ds.truth.cameras[c].T_world_camera for i, c in enumerate(r.ids)}
    print(report(diagnose(r.nodes, truth), worst=a.worst))
    return 0


if __name__ == "__main__":
    sys.exit(main())
