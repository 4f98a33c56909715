"""Benchmark: an online run against the exact optimum of the frames its nodes own when it ends.

Runs p2p or cluster on a scenario (the nodes in this process), then takes every node's owned frames as its factor
solve holds them at the end (`FactorSolve.owned_frames`: p2p's census, a cluster head's collected frames) and
solves them jointly with one bundle adjustment (the central solve's engine, camera 0 fixed, from the truth; the
same as bench_one_hop_optimum.py). Both are scored the same way: in the run's reference camera's frame, over the
cameras it calibrated. The ratio says how close the online factor solve comes to what its own information allows;
the optimum against p2p's says how much information the approach's ownership keeps.

    .venv/bin/python tests/bench/bench_owned_at_end.py --scenario cube50 --seed 0 --approach cluster
    .venv/bin/python tests/bench/bench_owned_at_end.py --approach cluster --node-param factors.epoch_s=30
"""

from __future__ import annotations

import argparse
import time

from bench_one_hop_optimum import optimum

from camnet.calib.formats import Calibration, CameraPose
from camnet.calib.score import score
from camnet.cli_sim import _node_params, _radio
from camnet.node.online import OnlineNode
from camnet.sim.network import RunOptions, dataset_from_scenario, run_network
from camnet.world.scenarios import build_scenario


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="cube50")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--approach", default="cluster", choices=("p2p", "cluster"))
    ap.add_argument("--range-m", type=float, help="radio range (default: configs/radio.toml)")
    ap.add_argument("--node-param", action="append", default=[], help="KEY=VALUE, as in camnet sim run")
    a = ap.parse_args()
    t0 = time.perf_counter()
    ds = dataset_from_scenario(a.scenario, a.seed)
    opts = RunOptions(approach=a.approach, radio=_radio(None, a.range_m, None, None, None),
                      node=_node_params(a.node_param, [a.approach]), seed=a.seed)
    r = run_network(ds, opts)
    s = r.score
    rx = r.summary["bits_received"] / 1e6
    print(f"{a.scenario} seed {a.seed} {a.approach} {' '.join(a.node_param)}: {r.summary['cameras_calibrated']}/"
          f"{len(r.ids)} calibrated, {1e3 * s['translation_rmse_m']:.2f} mm / {s['rotation_rmse_deg']:.4f}° "
          f"(fitted {1e3 * s['fitted_translation_rmse_m']:.2f} mm / {s['fitted_rotation_rmse_deg']:.4f}°), "
          f"{rx:.1f} Mbit received ({time.perf_counter() - t0:.0f} s)", flush=True)
    sc = build_scenario(a.scenario, a.seed)
    frames = []
    for _, n in sorted(r.nodes.items()):
        if isinstance(n, OnlineNode) and n.factors is not None:
            frames += n.factors.owned_frames(set(range(len(r.ids))))
    if not frames:
        print("  no node owns frames (the factor solve is off): nothing to compare with")
        return
    _, _, poses = optimum(sc, frames)
    truth = Calibration(sc.camera_ids[0], sc.wand_length_m,
                        {c: CameraPose(T[:3, :3], T[:3, 3]) for c, T in sc.T_world_cam.items()})
    cal = Calibration(s["reference_camera"], sc.wand_length_m,
                      {c: CameraPose(poses[c][:3, :3], poses[c][:3, 3]) for c in s["per_camera"] if c in poses})
    o = score(truth, cal)
    print(f"  owned at the end: {len(frames)} frames, {sum(len(x) for x in frames)} sightings; optimum "
          f"{1e3 * o['translation_rmse_m']:.2f} mm / {o['rotation_rmse_deg']:.4f}° (fitted "
          f"{1e3 * o['fitted_translation_rmse_m']:.2f} mm / {o['fitted_rotation_rmse_deg']:.4f}°); the run is "
          f"{s['translation_rmse_m'] / o['translation_rmse_m']:.2f}x / "
          f"{s['rotation_rmse_deg'] / o['rotation_rmse_deg']:.2f}x it")


if __name__ == "__main__":
    main()
