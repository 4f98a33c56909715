"""Benchmark: is every message delivered once? `camnet demo`'s network (ring6, six daemon processes, mock cameras,
real Zenoh on 127.0.0.1) run `--runs` times, each until every node is calibrated in camera 0's frame and `--settle-s`
more (as the demo does), then stopped with SIGTERM; the figures come from the state each daemon saves at its exit
(`state_dir/state.json`, `stats`: the transport's counts by key, docs/daemon.md "State").

For node i, over the keys K that i received at least one message on — a neighbour j's broadcast keys
`j/<brain>/<channel>`, j's unicast key to i `i/<brain>/u/j`, j's sighting digests `j/seen`:

* sent_i = Σ_K messages j put on K (j's `messages_sent_by_key[K]`): what the neighbours sent to i on its
  subscriptions (over the whole run, so a key i subscribed to late counts messages it never asked for);
* delivered_i = Σ_K messages i's transport handed on from K after dropping duplicates (i's
  `messages_received_by_key[K]`): what its brains received and its bits, energy and budget count;
* arrived_i = delivered_i + i's `duplicates_dropped`: what Zenoh delivered to i's subscribers.

delivered/sent ≤ 1 says nothing was delivered twice; arrived/delivered − 1 is the topology's duplication (the
share of samples Zenoh delivered again), dropped by the transport. `--topology mesh` links every daemon to every
lower id (cycles) instead of the demo's star.

    .venv/bin/python tests/bench/bench_demo_delivery.py --runs 10 [--topology star|mesh] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from camnet.cli_daemon import TOPOLOGIES, LocalNetwork, wait_for_session
from camnet.status import network_calibrated, query_status


def _wait_calibrated(net: LocalNetwork, timeout_s: float, settle_s: float) -> float | None:
    """Seconds until every node is calibrated in camera 0's frame (None: not within timeout_s), then settle_s more."""
    session = wait_for_session(net, 60.0)
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout_s:
            if network_calibrated(query_status(session, net.network, 2.0), len(net.ids)):
                t_all = time.monotonic() - t0
                time.sleep(settle_s)
                return t_all
            time.sleep(1.0)
        return None
    finally:
        session.close()


def delivery(stats: dict[int, dict]) -> dict[int, dict]:
    """Per node: sent, delivered, arrived (module docstring) and their ratios, from each node's saved stats."""
    out = {}
    for i, st in stats.items():
        sent = delivered = 0
        over = []  # keys on which more was delivered than sent
        for key, n in st["messages_received_by_key"].items():
            parts = key.split("/")
            sender = int(parts[-1]) if len(parts) == 4 and parts[2] == "u" else int(parts[0])
            n_sent = stats.get(sender, {}).get("messages_sent_by_key", {}).get(key, 0)
            sent += n_sent
            delivered += n
            if n > n_sent:
                over.append(key)
        arrived = delivered + st["duplicates_dropped"]
        out[i] = {"sent": sent, "delivered": delivered, "arrived": arrived,
                  "duplicates_dropped": st["duplicates_dropped"], "keys_over": over,
                  "delivered_per_sent": delivered / sent if sent else None,
                  "arrived_per_sent": arrived / sent if sent else None,
                  "arrived_per_delivered": arrived / delivered if delivered else None}
    return out


def run_once(root: Path, run: int, topology: str, timeout_s: float, settle_s: float) -> dict:
    net = LocalNetwork(root / f"run{run}", "ring6", 0, network=f"dd{os.getpid()}r{run}", topology=topology)
    net.prepare()
    try:
        net.start_all()
        t_all = _wait_calibrated(net, timeout_s, settle_s)
    finally:
        codes = net.stop_all(timeout_s=20.0)
    stats = {i: json.loads((net.state_dir(i) / "state.json").read_text())["stats"] for i in net.ids}
    return {"run": run, "topology": topology, "calibrated_s": t_all, "exit_codes": codes, "nodes": delivery(stats)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--topology", choices=TOPOLOGIES, default="star")
    ap.add_argument("--timeout-s", type=float, default=120.0, help="give up waiting for the calibration")
    ap.add_argument("--settle-s", type=float, default=10.0, help="run on after every node is calibrated")
    ap.add_argument("--json", type=Path, help="also write every run's figures here")
    args = ap.parse_args()
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.runs):
            res = run_once(Path(tmp), r, args.topology, args.timeout_s, args.settle_s)
            runs.append(res)
            cal = "not calibrated" if res["calibrated_s"] is None else f"calibrated in {res['calibrated_s']:.0f} s"
            print(f"run {r} ({args.topology}, {cal}): delivered/sent, arrived/delivered per node: "
                  + "; ".join(f"{i}: {n['delivered_per_sent']:.3f}, {n['arrived_per_delivered']:.3f}"
                              for i, n in sorted(res["nodes"].items())), flush=True)
            for i, n in sorted(res["nodes"].items()):
                if n["keys_over"]:
                    print(f"    node {i}: more delivered than sent on {', '.join(n['keys_over'])}")
    ids = sorted(runs[0]["nodes"])
    print(f"\nover {len(runs)} runs ({args.topology}), the max per node:")
    cols = ("delivered_per_sent", "arrived_per_sent", "arrived_per_delivered")
    print("node  delivered/sent  arrived/sent  arrived/delivered  duplicates dropped (max, total)")
    for i in ids:
        m = [max(r["nodes"][i][c] for r in runs) for c in cols]
        dup = [r["nodes"][i]["duplicates_dropped"] for r in runs]
        print(f"{i:4d}  {m[0]:14.3f}  {m[1]:12.3f}  {m[2]:17.3f}  {max(dup):8d} {sum(dup):8d}")
    worst = [max(r["nodes"][i][c] for r in runs for i in ids) for c in cols]
    print(f"max over nodes and runs: delivered/sent {worst[0]:.3f}, arrived/sent {worst[1]:.3f}, "
          f"arrived/delivered {worst[2]:.3f}; runs with duplicates: "
          f"{sum(1 for r in runs if any(n['duplicates_dropped'] for n in r['nodes'].values()))}/{len(runs)}")
    if args.json:
        args.json.write_text(json.dumps(runs, indent=1))


if __name__ == "__main__":
    main()
