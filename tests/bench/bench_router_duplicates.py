"""Benchmark: do Zenoh routers deliver a sample more than once, and when? `--nodes` router sessions in one process on
127.0.0.1 (free ports, multicast scouting off, as the daemons open theirs), opened in a random order 0.1–0.6 s apart
(as daemon processes come up), linked as `--topology`: ``mesh`` (each to every lower id, as
`LocalNetwork(topology="mesh")` links them), ``star`` (each to a hub router opened first, as `LocalNetwork` links
them by default), ``chain`` (each to the previous id). Every node subscribes to every other's key from its start and
each publishes `--rate` samples/s (a u32 sequence in the attachment), from the first router's opening to
`--stable-s` after the last one's. Per run: the samples delivered more than once (a (receiver, key, sequence) seen
before) and the seconds after the last router opened in which they came.

    .venv/bin/python tests/bench/bench_router_duplicates.py --runs 5 --topology mesh
"""

from __future__ import annotations

import argparse
import collections
import random
import threading
import time

from camnet.cli_daemon import free_ports
from camnet.transport.zenoh_transport import open_session, zenoh_config


def run_once(nodes: int, topology: str, seed: int, rate_hz: float, stable_s: float) -> dict:
    rng = random.Random(seed)
    ports = free_ports(nodes + 1)
    ep = [f"tcp/127.0.0.1:{p}" for p in ports]  # ep[nodes]: the star's hub
    order = list(range(nodes))
    rng.shuffle(order)
    lock = threading.Lock()
    seen: collections.Counter = collections.Counter()
    dup_times: list[float] = []
    pubs: dict[int, object] = {}
    sessions = []
    t0 = time.monotonic()

    def on_sample(i: int):
        def f(s) -> None:
            k = (i, str(s.key_expr), s.attachment.to_bytes())
            with lock:
                seen[k] += 1
                if seen[k] > 1:
                    dup_times.append(time.monotonic() - t0)
        return f

    stop = threading.Event()

    def publish() -> None:
        seq = 0
        while not stop.is_set():
            for p in list(pubs.values()):
                p.put(b"x" * 20, attachment=seq.to_bytes(4, "little"))
            seq += 1
            time.sleep(1.0 / rate_hz)

    try:
        if topology == "star":
            sessions.append(open_session(zenoh_config(mode="router", listen=[ep[nodes]])))
        t_pub = threading.Thread(target=publish)
        t_pub.start()
        try:
            for i in order:
                links = {"mesh": ep[:i], "star": [ep[nodes]], "chain": ep[i - 1:i]}[topology]
                s = open_session(zenoh_config(mode="router", listen=[ep[i]], connect=links or None, lease_ms=3000))
                sessions.append(s)
                for j in range(nodes):
                    if j != i:
                        s.declare_subscriber(f"bench/{j}/m", on_sample(i))
                pubs[i] = s.declare_publisher(f"bench/{i}/m")
                time.sleep(rng.uniform(0.1, 0.6))
            t_last = time.monotonic() - t0
            time.sleep(stable_s)
        finally:
            stop.set()
            t_pub.join()
        time.sleep(0.5)
    finally:
        for s in sessions:
            s.close()
    after = [t - t_last for t in dup_times]
    return {"seed": seed, "order": order, "delivered": sum(seen.values()), "distinct": len(seen),
            "duplicates": len(dup_times), "first_s": min(after, default=None), "last_s": max(after, default=None)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--nodes", type=int, default=6)
    ap.add_argument("--topology", choices=("mesh", "star", "chain"), default="mesh")
    ap.add_argument("--rate", type=float, default=50.0, help="samples/s each node publishes")
    ap.add_argument("--stable-s", type=float, default=4.0, help="publish this long after the last router opened")
    args = ap.parse_args()
    total = 0
    for r in range(args.runs):
        res = run_once(args.nodes, args.topology, r, args.rate, args.stable_s)
        total += res["duplicates"]
        when = ("" if res["first_s"] is None
                else f", from {res['first_s']:+.2f} s to {res['last_s']:+.2f} s after the last router opened")
        print(f"run {r} ({args.topology}, opened in the order {res['order']}): {res['duplicates']} duplicates of "
              f"{res['distinct']} samples{when}", flush=True)
    print(f"{args.topology}: {total} duplicates over {args.runs} runs")


if __name__ == "__main__":
    main()
