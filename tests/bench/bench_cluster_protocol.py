"""Clustering protocol on cube50: maintenance traffic, cluster counts, coverage, and engine speed.

Runs the pure ClusterProtocol of every cube50 camera in the lock-step harness (50 ms steps, 10 Hz
detections held for two steps) on the scenario's own wand trajectory, with a unit-disk radio of
``--range-m`` (configs/radio.toml: 10 m), and prints:

* protocol bits received per second (all nodes), by message type;
* the baseline measured in the same run: the bits a peer-to-peer node set would receive for the same
  detections (every camera that sees both LEDs broadcasts one wand measurement per frame, heard by all
  its neighbours), and the cluster data bits (each member sends one measurement to its head);
* ratios: (cluster protocol + cluster data) / peer-to-peer data, protocol / peer-to-peer data;
* mean clusters and the fraction of seeing cameras that are head or member, handoffs and merges;
* engine throughput: node-steps per second (detections, deliveries through the codec, ticks), against
  heartbeat encode+decode round trips per second as the baseline.

    .venv/bin/python tests/bench/bench_cluster_protocol.py --seconds 60 --loss 0.1
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections import Counter

import numpy as np

from camnet.node.cluster_harness import LockstepNetwork
from camnet.node.cluster_messages import Heartbeat, decode_cluster_message
from camnet.node.clustering import ClusterParams, StateReceived, StateTransferDone, wand_criterion
from camnet.world.scenarios import build_scenario

MEAS_BITS_FALLBACK = 8 * 16  # camnet.wire Measurement: 2-byte header + 14-byte body


def measurement_bits() -> int:
    try:  # the peer-to-peer measurement frame, if camnet.wire is present
        from camnet import wire

        return wire.size_bits(wire.Measurement(1, 0, (1.0, 2.0, 3.0, 4.0), 0))
    except Exception:  # a bench falls back to the documented size
        return MEAS_BITS_FALLBACK


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="cube50")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds of the trajectory")
    ap.add_argument("--range-m", type=float, default=10.0, help="unit-disk radio range")
    ap.add_argument("--loss", type=float, default=0.0, help="per-receiver frame loss")
    ap.add_argument("--repeats", type=int, default=3, help="timing repeats (median quoted)")
    args = ap.parse_args()

    sc = build_scenario(args.scenario, args.seed)
    ids = sc.camera_ids
    num = {cid: i for i, cid in enumerate(ids)}
    centres = np.array([sc.T_world_cam[c][:3, 3] for c in ids])
    d2 = ((centres[:, None, :] - centres[None, :, :]) ** 2).sum(-1)
    neighbours = {i: {j for j in range(len(ids)) if j != i and d2[i, j] <= args.range_m**2}
                  for i in range(len(ids))}
    frames = sc.frame_times_s[sc.frame_times_s < sc.frame_times_s[0] + args.seconds]

    seeing_per_frame = []
    for t in frames:
        p1, p2 = sc.wand_at(t)
        s = {}
        for cid in ids:
            uv, vis = sc.project(cid, np.stack([p1, p2]))
            if vis.all():
                cam = sc.intrinsics[cid]
                s[num[cid]] = wand_criterion(*uv[0], *uv[1], cam.width, cam.height)
        seeing_per_frame.append(s)

    meas_bits = measurement_bits()
    wall = []
    for rep in range(args.repeats):
        net = LockstepNetwork(neighbours, ClusterParams(), loss=args.loss, seed=args.seed + rep, dt_s=0.05)
        cluster_counts, covered, data_bits_cluster, data_bits_p2p = [], [], 0, 0
        t0 = time.perf_counter()
        for s in seeing_per_frame:
            for sub in range(2):  # a 10 Hz detection held over two 50 ms steps
                net.step({0: s})
                if sub == 0:
                    cl = net.clusters(0)
                    cluster_counts.append(len(cl))
                    inside = sum(1 + len(m) for m in cl.values())
                    covered.append(inside / len(s) if s else 1.0)
                    data_bits_cluster += meas_bits * sum(len(m) for m in cl.values())
                    data_bits_p2p += meas_bits * sum(len(neighbours[i]) for i in s)
        wall.append(time.perf_counter() - t0)

    sim_s = len(frames) / sc.config.rate_hz
    rx_bits = sum(r.received_bits for r in net.log)
    sent = Counter()
    for r in net.log:
        sent.update(r.sent)
    outs = [o for r in net.log for outs in r.outputs.values() for o in outs]
    handoffs = sum(isinstance(o, StateReceived) and o.kind == "handoff" for o in outs)
    merges = sum(isinstance(o, StateReceived) and o.kind == "merge" for o in outs)
    unconfirmed = sum(isinstance(o, StateTransferDone) and not o.confirmed for o in outs)
    degree = statistics.mean(len(n) for n in neighbours.values())
    seeing_mean = statistics.mean(len(s) for s in seeing_per_frame)

    hb = Heartbeat(1, 0, 0, 0.5, (2, 3, 4))
    t_enc = time.perf_counter()
    for _ in range(20000):
        decode_cluster_message(hb.encode())
    enc_rate = 20000 / (time.perf_counter() - t_enc)
    steps = len(net.log)
    step_rate = steps / statistics.median(wall)

    print(f"scenario {args.scenario} seed {args.seed}: {len(ids)} cameras, radio {args.range_m} m "
          f"(mean degree {degree:.1f}), loss {args.loss}, {sim_s:.0f} s simulated, "
          f"{seeing_mean:.1f} cameras see the wand per frame on average")
    print(f"protocol frames sent: {dict(sorted(sent.items()))}")
    print(f"protocol bits received: {rx_bits / sim_s:,.0f} bit/s (all nodes)")
    print(f"cluster data bits (members -> head): {data_bits_cluster / sim_s:,.0f} bit/s")
    print(f"baseline p2p data bits received (same detections, {meas_bits}-bit measurement): "
          f"{data_bits_p2p / sim_s:,.0f} bit/s")
    print(f"ratio (cluster protocol + data) / p2p data: {(rx_bits + data_bits_cluster) / data_bits_p2p:.3f}")
    print(f"ratio protocol / p2p data: {rx_bits / data_bits_p2p:.3f}")
    print(f"clusters: mean {statistics.mean(cluster_counts):.2f}, max {max(cluster_counts)}; seeing cameras "
          f"in a cluster: median {statistics.median(covered):.2f}, mean {statistics.mean(covered):.2f}")
    print(f"handoffs delivered {handoffs}, merges delivered {merges}, transfers unconfirmed {unconfirmed}")
    print(f"engine: {step_rate:,.0f} network steps/s of {len(ids)} nodes (median of {args.repeats}; "
          f"{step_rate * len(ids):,.0f} node-steps/s); baseline heartbeat encode+decode "
          f"{enc_rate:,.0f}/s; ratio node-steps / codec round trips {step_rate * len(ids) / enc_rate:.2f}")


if __name__ == "__main__":
    main()
